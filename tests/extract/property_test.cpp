// Property test of THE GUARANTEE: for many random small volumes (1..12 voxels per axis:
// unions and differences of spheres and boxes, pure noise, quantised values with exact zeros,
// box cuts, unobserved holes and half-spaces, weights straddling min_weight, NaNs, untouched
// blocks with stale memory, blocks marked seen empty, random cleanup parameters), every result is printable per
// check_mesh, still printable after conversion to float millimetres, and agrees with an
// independent re-implementation of the unobserved-space policy and void filling: no_surface
// exactly when the reference field is all inside or all outside, and (keep_all) exactly one
// vertex per crossed edge of the reference field. Seeded and deterministic; a failure prints
// the case seed to reproduce it.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <random>
#include <sstream>

#include "extract/extract_cpu.hpp"
#include "extract/extract_fixtures.hpp"

namespace {

using namespace scanforge;
using namespace sfx;

struct RandomCase {
  TsdfVolume volume;
  ExtractParams params;
  std::string description;
};

RandomCase make_case(std::uint64_t seed, int max_side) {
  std::mt19937_64 rng(seed);
  auto uni = [&](double a, double b) { return std::uniform_real_distribution<double>(a, b)(rng); };
  auto pick = [&](int n) { return int(rng() % std::uint64_t(n)); };
  std::ostringstream desc;
  const int nx = 1 + pick(max_side), ny = 1 + pick(max_side), nz = 1 + pick(max_side);
  const double h = std::exp(uni(std::log(0.0005), std::log(0.008)));
  const VolumeGeometry g = make_geometry(nx, ny, nz, h, {uni(-2, 2), uni(-2, 2), uni(-2, 2)});
  TsdfVolume vol(g);
  desc << "size " << nx << "x" << ny << "x" << nz;
  const int field = pick(4);
  desc << " field " << field;
  // Signed distance in voxels of a random CSG of spheres and boxes.
  struct Prim {
    bool box, subtract;
    double c[3], e[3];
  };
  std::vector<Prim> prims(1 + pick(4));
  for (auto& pr : prims) {
    pr.box = pick(2);
    pr.subtract = &pr != &prims[0] && pick(4) == 0;
    for (int a = 0; a < 3; ++a) {
      const int n = a == 0 ? nx : (a == 1 ? ny : nz);
      pr.c[a] = uni(-2, n + 1);
      pr.e[a] = uni(0.3, 0.6 * n + 1);
    }
  }
  auto csg = [&](double x, double y, double z) {
    double d = 1e9;
    for (const auto& pr : prims) {
      double s;
      const Vec3d p{x - pr.c[0], y - pr.c[1], z - pr.c[2]};
      if (pr.box)
        s = box_sdf(p, {-pr.e[0], -pr.e[1], -pr.e[2]}, {pr.e[0], pr.e[1], pr.e[2]});
      else
        s = norm(p) - pr.e[0];
      d = pr.subtract ? std::max(d, -s) : std::min(d, s);
    }
    return d;
  };
  const double mu = uni(0.7, 3.0);
  const double quant = pick(3) == 0 ? std::vector<double>{0.25, 0.5, 1.0}[pick(3)] : 0.0;
  const double noise_amp = field == 3 ? uni(0.05, 1.0) : 0.0;
  for (int k = 0; k < nz; ++k)
    for (int j = 0; j < ny; ++j)
      for (int i = 0; i < nx; ++i) {
        double t;
        if (field == 1)
          t = uni(-1, 1);
        else if (field == 2)
          t = pick(2) ? 0.5 * (pick(5) - 2) : double(pick(3) - 1);
        else
          t = std::clamp(csg(i, j, k) / mu + noise_amp * uni(-1, 1), -1.0, 1.0);
        if (quant > 0) t = quant * std::round(t / quant);
        vol.at(i, j, k) = Voxel{float(t), 1.0f};
      }
  if (quant > 0) desc << " quantised " << quant;
  // Box cuts: a random box forced to observed inside or outside.
  if (pick(4) == 0) {
    int lo[3], hi[3];
    for (int a = 0; a < 3; ++a) {
      const int n = a == 0 ? nx : (a == 1 ? ny : nz);
      lo[a] = pick(n);
      hi[a] = lo[a] + pick(n - lo[a]) + 1;
    }
    const float v = pick(2) ? 1.0f : -1.0f;
    for (int k = lo[2]; k < hi[2]; ++k)
      for (int j = lo[1]; j < hi[1]; ++j)
        for (int i = lo[0]; i < hi[0]; ++i) vol.at(i, j, k).tsdf = v;
    desc << " cut";
  }
  // Weights and min_weight.
  const float min_weight = std::vector<float>{1.0f, 0.5f, 0.0f, -1.0f, 3.0f}[pick(5)];
  const int wmode = pick(5);
  desc << " min_weight " << min_weight << " weights " << wmode;
  auto random_box = [&](int lo[3], int hi[3]) {
    for (int a = 0; a < 3; ++a) {
      const int n = a == 0 ? nx : (a == 1 ? ny : nz);
      lo[a] = pick(n);
      hi[a] = lo[a] + pick(n - lo[a]) + 1;
    }
  };
  if (wmode == 1) {  // unobserved holes
    for (int b = 1 + pick(3); b > 0; --b) {
      int lo[3], hi[3];
      random_box(lo, hi);
      for (int k = lo[2]; k < hi[2]; ++k)
        for (int j = lo[1]; j < hi[1]; ++j)
          for (int i = lo[0]; i < hi[0]; ++i) vol.at(i, j, k).weight = 0.0f;
    }
  } else if (wmode == 2) {  // weights straddling min_weight
    const float mw = min_weight > 0 ? min_weight : 1.0f;
    const float choices[] = {0.0f, std::nextafter(mw, 0.0f), mw, std::nextafter(mw, 10.0f), 2 * mw};
    for (std::size_t n = 0; n < vol.size(); ++n) vol.data()[n].weight = choices[pick(5)];
  } else if (wmode == 3) {  // a never-seen half-space
    const int axis = pick(3), n = axis == 0 ? nx : (axis == 1 ? ny : nz), cut = pick(n + 1);
    const bool below = pick(2);
    for (int k = 0; k < nz; ++k)
      for (int j = 0; j < ny; ++j)
        for (int i = 0; i < nx; ++i) {
          const int c = axis == 0 ? i : (axis == 1 ? j : k);
          if ((c < cut) == below) vol.at(i, j, k).weight = 0.0f;
        }
  } else if (wmode == 4) {  // speckled observation
    const int percent = pick(100);
    for (std::size_t n = 0; n < vol.size(); ++n)
      if (pick(100) < percent) vol.data()[n].weight = 0.0f;
  }
  if (pick(20) == 0) {
    for (int n = 1 + pick(5); n > 0; --n) vol.data()[pick(int(vol.size()))].tsdf = std::numeric_limits<float>::quiet_NaN();
    desc << " nan";
  }
  // Touched map: usually all; otherwise some blocks untouched (their memory left stale, the
  // extractor must treat them as (1, 0)).
  if (pick(4) == 0) {
    auto& t = vol.touched_blocks();
    for (auto& b : t) b = std::uint8_t(pick(2));
    desc << " untouched-blocks";
  } else {
    vol.mark_all_touched();
  }
  // Blocks seen empty by the (block-level) space carving.
  if (pick(4) == 0) {
    for (auto& b : vol.free_blocks()) b = std::uint8_t(pick(3) == 0);
    desc << " free-blocks";
  }
  ExtractParams p;
  p.min_weight = min_weight;
  p.keep_all = pick(2);
  p.min_component_triangles = std::vector<std::size_t>{0, 10, 100}[pick(3)];
  p.min_component_fraction = std::vector<double>{0.0, 0.05, 0.5}[pick(3)];
  p.support_face = pick(7) - 1;
  p.compute_normals = pick(5) != 0;
  p.vertex_evidence = pick(2) == 0;
  desc << (p.keep_all ? " keep_all" : "") << (p.vertex_evidence ? " evidence" : "");
  return {std::move(vol), p, desc.str()};
}

/// Each edge vertex's evidence against the reference field at the edge's two ends (padded
/// coordinates): the box when an end is padding, unobserved when an end is, inferred when an
/// end holds a clamped value, else measured. Centre vertices only need a valid kind.
std::string check_evidence(const ExtractResult& res, const VolumeGeometry& g, const ReferenceField& ref) {
  if (res.vertex_evidence.size() != res.mesh.positions.size()) return "vertex evidence count != vertex count";
  const int n[3] = {g.nx, g.ny, g.nz};
  for (std::size_t v = 0; v < res.mesh.positions.size(); ++v) {
    const int kind = int(res.vertex_evidence[v]);
    if (kind < 0 || kind > 3) return "vertex " + std::to_string(v) + " has no valid evidence";
    double c[3];
    int on_line = 0, axis = -1;
    int lo[3];
    for (int a = 0; a < 3; ++a) {
      c[a] = (double(res.mesh.positions[v][a]) - g.origin_m[a]) / g.voxel_size_m + 1.0;
      if (std::abs(c[a] - std::round(c[a])) < 2e-3) {
        ++on_line;
        lo[a] = int(std::lround(c[a]));
      } else {
        axis = a;
        lo[a] = int(std::floor(c[a]));
      }
    }
    if (on_line != 2) continue;  // a centre vertex
    int hi[3] = {lo[0], lo[1], lo[2]};
    ++hi[axis];
    const bool pad = lo[axis] == 0 || hi[axis] == n[axis] + 1;
    const std::size_t i0 = ref.idx(lo[0], lo[1], lo[2]), i1 = ref.idx(hi[0], hi[1], hi[2]);
    const bool unobs = ref.unobserved[i0] || ref.unobserved[i1];
    const bool clamped = std::abs(ref.value[i0]) >= 1.0f || std::abs(ref.value[i1]) >= 1.0f;
    const VertexEvidence want = pad       ? VertexEvidence::box
                                : unobs   ? VertexEvidence::unobserved
                                : clamped ? VertexEvidence::inferred
                                          : VertexEvidence::measured;
    if (res.vertex_evidence[v] != want)
      return "vertex " + std::to_string(v) + " has evidence " + std::to_string(kind) + ", the reference field says " +
             std::to_string(int(want));
  }
  return "";
}

/// Runs one case; returns an empty string on success, else what went wrong.
std::string run_case(const RandomCase& rc, bool& threw) {
  const ReferenceField ref = reference_field(rc.volume, rc.params.min_weight);
  const bool expect_none = !ref.any_inside || !ref.any_outside;
  ExtractResult res;
  threw = false;
  try {
    res = extract_surface_cpu(rc.volume, rc.params);
  } catch (const Error& e) {
    threw = true;
    if (e.kind() != ErrorKind::no_surface) return std::string("unexpected error: ") + e.what();
    if (!expect_none) return std::string("no_surface but the reference field has both signs: ") + e.what();
    return "";
  }
  if (expect_none) return "a mesh although the reference field is all inside or all outside";
  const MeshCheckReport rep = check_mesh(res.mesh);
  if (!rep.printable) return "not printable: " + problems(rep);
  const MeshCheckReport mm = check_mesh(to_millimetres(res.mesh));
  if (!mm.printable) return "not printable in millimetres: " + problems(mm);
  if (res.stats.vertices != res.mesh.positions.size() || res.stats.triangles != res.mesh.triangles.size())
    return "stats vertex/triangle counts disagree with the mesh";
  if (std::abs(res.stats.area_m2 - rep.area) > 1e-9 * rep.area) return "stats area disagrees with check_mesh";
  if (res.stats.area_closed_box_m2 > res.stats.area_m2 * (1 + 1e-12) ||
      res.stats.area_base_m2 > res.stats.area_closed_box_m2 ||
      res.stats.area_closed_unobserved_m2 + res.stats.area_inferred_m2 > res.stats.area_m2 * (1 + 1e-12) ||
      res.stats.area_inferred_m2 < 0)
    return "inconsistent area statistics";
  if (rc.params.compute_normals) {
    if (res.mesh.normals.size() != res.mesh.positions.size()) return "missing normals";
    for (const auto& n : res.mesh.normals)
      if (!(std::abs(norm(to_d(n)) - 1.0) < 1e-5)) return "a normal is not unit length";
  } else if (!res.mesh.normals.empty()) {
    return "normals although compute_normals is off";
  }
  if (!rc.params.vertex_evidence && !res.vertex_evidence.empty()) return "vertex evidence nobody asked for";
  if (rc.params.vertex_evidence) {
    const std::string e = check_evidence(res, rc.volume.geometry(), ref);
    if (!e.empty()) return e;
  }
  if (rc.params.keep_all) {
    const VertexPlacement vp = check_vertex_placement(res.mesh, rc.volume.geometry());
    if (!vp.ok) return vp.message;
    if (vp.on_edges != crossed_edges(ref))
      return "edge vertices " + std::to_string(vp.on_edges) + " != crossed edges of the reference field " +
             std::to_string(crossed_edges(ref));
    if (rep.components != res.stats.components_kept) return "component count disagrees with check_mesh";
  }
  return "";
}

void run_many(std::uint64_t base_seed, int count, int max_side, bool expect_some_none) {
  int failures = 0, meshes = 0, none = 0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < count; ++i) {
    const std::uint64_t seed = base_seed + std::uint64_t(i);
    const RandomCase rc = make_case(seed, max_side);
    bool threw = false;
    const std::string err = run_case(rc, threw);
    (threw ? none : meshes) += 1;
    if (!err.empty()) {
      if (++failures <= 10) ADD_FAILURE() << "case seed " << seed << " (" << rc.description << "): " << err;
    }
  }
  const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("[ property ] %d cases (%d meshes, %d no_surface) in %.1f s, %d failures\n", count, meshes, none, s,
              failures);
  EXPECT_EQ(failures, 0);
  EXPECT_GT(meshes, count / 2);
  if (expect_some_none) {
    EXPECT_GT(none, 0);
  }
}

TEST(ExtractProperty, TenThousandRandomSmallVolumesArePrintable) { run_many(1000000, 10000, 12, true); }

TEST(ExtractProperty, RandomVolumesSpanningSeveralBlocksArePrintable) { run_many(5000000, 300, 28, false); }

}  // namespace
