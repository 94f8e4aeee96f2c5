// Determinism across thread counts, the generated tables' own facts, and the (printed, not
// asserted) extraction time of a 156^3 sphere-band volume.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <random>
#include <utility>

#include "extract/extract_cpu.hpp"
#include "extract/extract_fixtures.hpp"
#include "extract/mc_tables.hpp"

namespace {

using namespace scanforge;
using namespace sfx;

bool same_bytes(const Mesh& a, const Mesh& b) {
  return a.positions.size() == b.positions.size() && a.triangles.size() == b.triangles.size() &&
         a.normals.size() == b.normals.size() &&
         std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * sizeof(Vec3f)) == 0 &&
         std::memcmp(a.normals.data(), b.normals.data(), a.normals.size() * sizeof(Vec3f)) == 0 &&
         std::memcmp(a.triangles.data(), b.triangles.data(), a.triangles.size() * sizeof(a.triangles[0])) == 0;
}

/// A volume with a bit of everything over many blocks: spheres and a torus, a noisy region,
/// an unobserved hole and an unobserved half-space, surfaces leaving the box.
TsdfVolume busy_volume() {
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(70, 61, 53, h, {-0.07, -0.06, -0.05});
  TsdfVolume vol = sample_sdf(g, 3 * h, [](Vec3d p) {
    double d = sphere_sdf(p, {-0.03, 0.0, 0.0}, 0.03);
    d = std::min(d, torus_sdf(p, {0.03, 0.01, 0.0}, 0.025, 0.008));
    d = std::min(d, sphere_sdf(p, {0.06, -0.05, 0.05}, 0.02));  // leaves the box
    return d;
  });
  std::mt19937 rng(7);
  for (int k = 30; k < 50; ++k)
    for (int j = 5; j < 20; ++j)
      for (int i = 40; i < 65; ++i) vol.at(i, j, k).tsdf = float(int(rng() % 5) - 2) * 0.5f;
  for (int k = 20; k < 30; ++k)
    for (int j = 25; j < 35; ++j)
      for (int i = 10; i < 20; ++i) vol.at(i, j, k).weight = 0.0f;
  for (int k = 0; k < 8; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) vol.at(i, j, k).weight = 0.0f;
  return vol;
}

TEST(ExtractDeterminism, SameBytesForOneTwoAndSixteenThreads) {
  const TsdfVolume vol = busy_volume();
  ExtractParams p;
  p.min_weight = 0.5f;
  p.keep_all = true;
  ExtractResult ref;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    ref = extract_surface_cpu(vol, p);
  }
  const MeshCheckReport rep = check_mesh(ref.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_GT(ref.mesh.triangles.size(), 10000u);
  EXPECT_GT(ref.stats.ambiguous_faces, 0u);
  for (int threads : {2, 16, 1}) {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, std::size_t(threads));
    for (int rep_i = 0; rep_i < 2; ++rep_i) {
      const ExtractResult r = extract_surface_cpu(vol, p);
      EXPECT_TRUE(same_bytes(ref.mesh, r.mesh)) << threads << " threads";
      EXPECT_EQ(r.stats.area_m2, ref.stats.area_m2);
      EXPECT_EQ(r.stats.area_closed_unobserved_m2, ref.stats.area_closed_unobserved_m2);
      EXPECT_EQ(r.stats.area_closed_box_m2, ref.stats.area_closed_box_m2);
      EXPECT_EQ(r.stats.ambiguous_faces, ref.stats.ambiguous_faces);
      EXPECT_EQ(r.stats.cells_visited, ref.stats.cells_visited);
    }
  }
}

TEST(ExtractTables, GeneratedTablesAreConsistent) {
  const mc::Tables& t = mc::tables();
  // 256 configurations; 2^(ambiguous faces) resolutions each.
  EXPECT_EQ(t.case_base[0], 0);
  int total = 0;
  for (unsigned c = 0; c < 256; ++c) {
    EXPECT_EQ(t.case_base[c], total);
    total += 1 << t.ambiguous_count[c];
    // Complementary configurations have the same ambiguous faces.
    EXPECT_EQ(t.ambiguous_count[c], t.ambiguous_count[255 - c]);
  }
  EXPECT_EQ(total, mc::kCaseCount);
  EXPECT_EQ(t.ambiguous_count[0], 0);
  EXPECT_EQ(t.ambiguous_count[0x69], 6);  // corners 0, 3, 5, 6: every face is a saddle
  for (unsigned c = 0; c < 256; ++c) {
    for (unsigned b = 0; b < (1u << t.ambiguous_count[c]); ++b) {
      const mc::Case& cs = t.cases[t.case_base[c] + b];
      int crossed = 0;
      for (int e = 0; e < 12; ++e) crossed += mc::edge_crossed(c, e);
      // Every crossed edge is used, no other edge is, and each loop of n vertices gives n - 2
      // triangles (n with a centre vertex).
      bool used[12] = {};
      for (int i = 0; i < cs.triangle_count; ++i)
        for (int j = 0; j < 3; ++j) {
          const int code = cs.triangles[i][j];
          if (code < mc::kCentreCode) {
            EXPECT_TRUE(mc::edge_crossed(c, code)) << c << " " << b;
            used[code] = true;
          } else {
            EXPECT_LT(code - mc::kCentreCode, cs.centre_count);
          }
        }
      int n_used = 0;
      for (bool u : used) n_used += u;
      EXPECT_EQ(n_used, crossed);
      if (c == 0 || c == 255) {
        EXPECT_EQ(cs.triangle_count, 0);
      }
      // Euler characteristic of the case's triangles: each loop is a disk (V - E + F = 1).
      const int V = crossed + cs.centre_count, F = cs.triangle_count;
      // Boundary edges = crossed edges (each loop vertex starts one face segment); interior edges
      // are shared by two triangles: 3F = 2 E_int + E_bd.
      const int E = (3 * F - crossed) / 2 + crossed;
      const int loops = V - E + F;
      EXPECT_GE(loops, crossed ? 1 : 0);
      EXPECT_LE(loops, 4);
    }
  }
  std::printf("[ tables ] %d cases, %d loops, %d with a centre vertex, longest loop %d, at most %d triangles\n",
              mc::kCaseCount, t.loops_total, t.loops_with_centre, t.max_loop_size, t.max_triangles);
}

TEST(ExtractTiming, SphereBand156) {
  // 156^3 voxels, r = 50 voxels. (a) weights only within +-mu of the sphere (as integration
  // leaves a fully observed object), blocks away from the band untouched; (b) the same with
  // every block touched; (c) the sampled SDF observed everywhere (the setting of a plain
  // Marching Cubes benchmark). Printed, not asserted.
  const int n = 156;
  const double h = 0.002, r = 0.1, mu = 3 * h;
  const VolumeGeometry g = make_geometry(n, n, n, h, {-0.155, -0.155, -0.155});
  const Vec3d c{0.0003, 0.0001, -0.0002};
  TsdfVolume band(g);
  auto& touched = band.touched_blocks();
  for (int k = 0; k < n; ++k)
    for (int j = 0; j < n; ++j)
      for (int i = 0; i < n; ++i) {
        const double d = sphere_sdf(voxel_centre(g, i, j, k), c, r);
        if (std::abs(d) <= mu) {
          band.at(i, j, k) = Voxel{float(d / mu), 1.0f};
          touched[std::size_t(i / 8) + std::size_t(g.bx()) * (j / 8 + std::size_t(g.by()) * (k / 8))] = 1;
        }
      }
  TsdfVolume band_all = band;
  band_all.mark_all_touched();
  const TsdfVolume full = sample_sdf(g, mu, [&](Vec3d p) { return sphere_sdf(p, c, r); });
  ExtractParams p;
  p.min_weight = 0.5f;
  const std::pair<const TsdfVolume*, const char*> cases[] = {
      {&band, "band, band blocks touched"}, {&band_all, "band, all blocks touched"}, {&full, "observed everywhere"}};
  for (const auto& [v, name] : cases) {
    double best = 1e9;
    ExtractResult res;
    for (int it = 0; it < 5; ++it) {
      const auto t0 = std::chrono::steady_clock::now();
      res = extract_surface_cpu(*v, p);
      best = std::min(best, std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    }
    const MeshCheckReport rep = check_mesh(res.mesh);
    EXPECT_TRUE(rep.printable) << problems(rep);
    EXPECT_EQ(rep.components, 1u);
    std::printf("[ timing ] 156^3 sphere (%s): %.2f ms best of 5, %zu vertices, %zu triangles\n", name, best,
                res.stats.vertices, res.stats.triangles);
  }
}

}  // namespace
