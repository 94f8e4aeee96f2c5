#pragma once
// Shared helpers of the extraction tests: volumes sampled from analytic signed distance
// functions, an independent (slow, obvious) re-implementation of the unobserved-space policy
// and of the crossed-edge count, and conversions used by the printability checks.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <numbers>
#include <queue>
#include <string>
#include <vector>

#include "extract/extract_cpu.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace sfx {

using namespace scanforge;

inline VolumeGeometry make_geometry(int nx, int ny, int nz, double voxel_m, Vec3d origin_m = {}) {
  VolumeGeometry g;
  g.nx = nx;
  g.ny = ny;
  g.nz = nz;
  g.voxel_size_m = voxel_m;
  g.origin_m = origin_m;
  return g;
}

inline Vec3d voxel_centre(const VolumeGeometry& g, int i, int j, int k) {
  return g.origin_m + Vec3d{i * g.voxel_size_m, j * g.voxel_size_m, k * g.voxel_size_m};
}

/// tsdf = clamp(sdf / mu, -1, 1), weight 1 everywhere, every block touched.
inline TsdfVolume sample_sdf(const VolumeGeometry& g, double mu_m, const std::function<double(Vec3d)>& sdf) {
  TsdfVolume v(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = sdf(voxel_centre(g, i, j, k)) / mu_m;
        v.at(i, j, k) = Voxel{float(std::clamp(d, -1.0, 1.0)), 1.0f};
      }
  v.mark_all_touched();
  return v;
}

inline double sphere_sdf(Vec3d p, Vec3d c, double r) { return norm(p - c) - r; }
inline double box_sdf(Vec3d p, Vec3d lo, Vec3d hi) {
  const Vec3d c = (lo + hi) * 0.5, e = (hi - lo) * 0.5;
  const Vec3d q{std::abs(p.x - c.x) - e.x, std::abs(p.y - c.y) - e.y, std::abs(p.z - c.z) - e.z};
  const Vec3d qp{std::max(q.x, 0.0), std::max(q.y, 0.0), std::max(q.z, 0.0)};
  return norm(qp) + std::min(std::max(q.x, std::max(q.y, q.z)), 0.0);
}
/// Torus around the z axis through c: ring radius R, tube radius r.
inline double torus_sdf(Vec3d p, Vec3d c, double R, double r) {
  const Vec3d q = p - c;
  const double a = std::sqrt(q.x * q.x + q.y * q.y) - R;
  return std::sqrt(a * a + q.z * q.z) - r;
}

inline std::string problems(const MeshCheckReport& r) {
  std::string s;
  for (const auto& p : r.problems) s += p + "; ";
  return s;
}

/// Positions converted to millimetres: multiply by 1000 in double, round to float.
inline Mesh to_millimetres(const Mesh& m) {
  Mesh o = m;
  for (auto& p : o.positions) p = Vec3f{float(double(p.x) * 1000.0), float(double(p.y) * 1000.0), float(double(p.z) * 1000.0)};
  return o;
}

/// Reference filled field over the padded grid ((nx+2)(ny+2)(nz+2), x fastest): untouched
/// blocks as (1, 0), unobserved voxels of seen-empty blocks as observed +1, the policy written
/// the obvious way (breadth-first search per unobserved component, votes counted face
/// by face), then enclosed voids filled (outside voxels that no 6-connected outside path links
/// to the padding become inside). `unobserved` marks unobserved voxels (padded indexing).
struct ReferenceField {
  int px = 0, py = 0, pz = 0;
  std::vector<float> value;
  std::vector<std::uint8_t> unobserved;
  std::size_t idx(int i, int j, int k) const { return std::size_t(i) + std::size_t(px) * (std::size_t(j) + std::size_t(py) * k); }
  bool any_inside = false, any_outside = false;  // over real voxels
};

inline ReferenceField reference_field(const TsdfVolume& vol, float min_weight) {
  const VolumeGeometry& g = vol.geometry();
  ReferenceField R;
  R.px = g.nx + 2;
  R.py = g.ny + 2;
  R.pz = g.nz + 2;
  R.value.assign(std::size_t(R.px) * R.py * R.pz, 1.0f);
  R.unobserved.assign(R.value.size(), 0);
  const auto& touched = vol.touched_blocks();
  const auto& free = vol.free_blocks();
  const bool all_obs = !(min_weight > 0);
  std::vector<std::uint8_t> obs(g.voxel_count());
  std::vector<float> t(g.voxel_count());
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const std::size_t b = std::size_t(i / 8) + std::size_t(g.bx()) * (j / 8 + std::size_t(g.by()) * (k / 8));
        Voxel v = vol.at(i, j, k);
        if (touched.size() == g.block_count() && !touched[b]) v = Voxel{1.0f, 0.0f};
        const bool seen_empty = free.size() == g.block_count() && free[b];
        const std::size_t n = vol.index(i, j, k);
        obs[n] = !std::isnan(v.tsdf) && (all_obs || v.weight >= min_weight);
        t[n] = std::clamp(v.tsdf, -1.0f, 1.0f);
        if (seen_empty && !obs[n]) {  // seen empty: outside
          obs[n] = 1;
          t[n] = 1.0f;
        }
      }
  std::vector<int> comp(g.voxel_count(), -1);
  const int d6[6][3] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
  int ncomp = 0;
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const std::size_t s = vol.index(i, j, k);
        if (obs[s] || comp[s] >= 0) continue;
        long long in = 0, out = 0;
        std::vector<std::array<int, 3>> members;
        std::queue<std::array<int, 3>> q;
        q.push({i, j, k});
        comp[s] = ncomp;
        while (!q.empty()) {
          auto c = q.front();
          q.pop();
          members.push_back(c);
          for (const auto& d : d6) {
            const int x = c[0] + d[0], y = c[1] + d[1], z = c[2] + d[2];
            if (x < 0 || y < 0 || z < 0 || x >= g.nx || y >= g.ny || z >= g.nz) {
              ++out;
              continue;
            }
            const std::size_t n = vol.index(x, y, z);
            if (obs[n]) {
              (t[n] < 0 ? in : out) += 1;
            } else if (comp[n] < 0) {
              comp[n] = ncomp;
              q.push({x, y, z});
            }
          }
        }
        const float val = in > out ? -1.0f : 1.0f;
        for (const auto& c : members) {
          t[vol.index(c[0], c[1], c[2])] = val;
        }
        ++ncomp;
      }
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const std::size_t n = vol.index(i, j, k);
        R.value[R.idx(i + 1, j + 1, k + 1)] = t[n];
        R.unobserved[R.idx(i + 1, j + 1, k + 1)] = !obs[n];
      }
  // Enclosed voids: outside voxels not 6-connected through outside voxels to the padding
  // become inside.
  {
    std::vector<std::uint8_t> reached(R.value.size(), 0);
    std::queue<std::array<int, 3>> q;
    q.push({0, 0, 0});
    reached[0] = 1;
    while (!q.empty()) {
      auto c = q.front();
      q.pop();
      for (const auto& d : d6) {
        const int x = c[0] + d[0], y = c[1] + d[1], z = c[2] + d[2];
        if (x < 0 || y < 0 || z < 0 || x >= R.px || y >= R.py || z >= R.pz) continue;
        const std::size_t n = R.idx(x, y, z);
        if (reached[n] || R.value[n] < 0) continue;
        reached[n] = 1;
        q.push({x, y, z});
      }
    }
    for (std::size_t n = 0; n < R.value.size(); ++n)
      if (!reached[n] && !(R.value[n] < 0)) R.value[n] = -1.0f;
  }
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) (R.value[R.idx(i + 1, j + 1, k + 1)] < 0 ? R.any_inside : R.any_outside) = true;
  return R;
}

/// Number of padded-grid edges whose ends differ in sign (value < 0 inside).
inline std::size_t crossed_edges(const ReferenceField& R) {
  std::size_t n = 0;
  for (int k = 0; k < R.pz; ++k)
    for (int j = 0; j < R.py; ++j)
      for (int i = 0; i < R.px; ++i) {
        const bool a = R.value[R.idx(i, j, k)] < 0;
        if (i + 1 < R.px && a != (R.value[R.idx(i + 1, j, k)] < 0)) ++n;
        if (j + 1 < R.py && a != (R.value[R.idx(i, j + 1, k)] < 0)) ++n;
        if (k + 1 < R.pz && a != (R.value[R.idx(i, j, k + 1)] < 0)) ++n;
      }
  return n;
}

/// Classifies each vertex by its padded grid coordinates: on a grid edge (two coordinates on
/// grid lines, the third strictly between, at least ~1/64 voxel from both ends) or a cell-centre
/// vertex (no coordinate on a grid line). Returns false with a message for anything else or
/// for two vertices on the same edge.
struct VertexPlacement {
  std::size_t on_edges = 0, centres = 0;
  bool ok = true;
  std::string message;
};
inline VertexPlacement check_vertex_placement(const Mesh& m, const VolumeGeometry& g) {
  VertexPlacement r;
  std::vector<std::array<long long, 4>> keys;
  const double tol = 2e-3;  // voxels; float rounding of metre coordinates is far below this
  for (std::size_t v = 0; v < m.positions.size(); ++v) {
    double c[3];
    int on_line = 0, free_axis = -1;
    long long key[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = (double(m.positions[v][a]) - g.origin_m[a]) / g.voxel_size_m + 1.0;  // padded coordinate
      const double fr = c[a] - std::floor(c[a]);
      if (std::abs(c[a] - std::round(c[a])) < tol) {
        ++on_line;
        key[a] = std::llround(c[a]);
      } else {
        free_axis = a;
        key[a] = (long long)std::floor(c[a]);
        if (fr < 1.0 / 64.0 - tol || fr > 63.0 / 64.0 + tol) {
          r.ok = false;
          r.message = "vertex " + std::to_string(v) + " is closer than 1/64 voxel to a grid point";
          return r;
        }
      }
    }
    if (on_line == 2) {
      ++r.on_edges;
      keys.push_back({free_axis, key[0], key[1], key[2]});
    } else if (on_line == 0) {
      ++r.centres;
    } else {
      r.ok = false;
      r.message = "vertex " + std::to_string(v) + " is neither on a grid edge nor inside a cell";
      return r;
    }
  }
  std::sort(keys.begin(), keys.end());
  if (std::adjacent_find(keys.begin(), keys.end()) != keys.end()) {
    r.ok = false;
    r.message = "two vertices on the same grid edge";
  }
  return r;
}

}  // namespace sfx
