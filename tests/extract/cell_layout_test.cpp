// The CUDA extractor's per-thread code (src/extract/mc_blocks.hpp), run here on the host in a
// loop over blocks and threads exactly as the kernels run it (count, block-wide exclusive scan,
// scan over blocks, emit), must give byte for byte the CPU extractor's mesh and statistics. This
// checks the GPU path's indexing and neighbour lookups on every machine, GPU or not; the GPU
// parity tests (tests/gpu) then check the kernels themselves on a GPU.
#include <gtest/gtest.h>

#include <cstring>
#include <random>
#include <vector>

#include "extract/extract_cpu.hpp"
#include "extract/extract_fixtures.hpp"
#include "extract/extract_plan.hpp"
#include "extract/mc_blocks.hpp"

namespace {

using namespace scanforge;
using namespace scanforge::extract_detail;
using namespace sfx;

/// The kernels' passes, one "thread" at a time.
RawSurface emulate_kernels(const ExtractPlan& plan, const ExtractParams& params) {
  const std::size_t nact = plan.active_count();
  const bool normals = params.compute_normals;
  std::vector<float> val(nact * mc::kGS, 0.0f);
  std::vector<std::uint8_t> unobs(nact * mc::kGS, 0);
  gather_samples(plan, 0, nact, normals, val.data(), unobs.data());
  std::vector<std::uint16_t> info(nact * mc::kCells), voff(nact * mc::kCells), toff(nact * mc::kCells);
  std::vector<std::uint64_t> vbase(nact + 1, 0), tbase(nact + 1, 0);
  RawSurface raw;
  for (std::size_t r = 0; r < nact; ++r) {
    int ncell[3];
    plan.cell_extent(r, ncell);
    std::uint32_t offset = 0;
    for (int ci = 0; ci < mc::kCells; ++ci) {
      std::uint16_t inf;
      std::uint32_t counts;
      int amb;
      mc::count_cell_thread(*plan.tables, val.data() + r * mc::kGS, ci, ncell, inf, counts, amb);
      info[r * mc::kCells + ci] = inf;
      voff[r * mc::kCells + ci] = std::uint16_t(offset & 0xFFFFu);
      toff[r * mc::kCells + ci] = std::uint16_t(offset >> 16);
      offset += counts;
      raw.ambiguous_faces += std::size_t(amb);
    }
    vbase[r + 1] = vbase[r] + (offset & 0xFFFFu);
    tbase[r + 1] = tbase[r] + (offset >> 16);
  }
  raw.mesh.positions.resize(vbase[nact]);
  if (normals) raw.mesh.normals.resize(vbase[nact]);
  raw.mesh.triangles.resize(tbase[nact]);
  raw.flags.resize(vbase[nact]);
  const mc::MeshOut out{reinterpret_cast<float*>(raw.mesh.positions.data()),
                        normals ? reinterpret_cast<float*>(raw.mesh.normals.data()) : nullptr, raw.flags.data(),
                        raw.mesh.triangles.empty() ? nullptr : raw.mesh.triangles[0].data()};
  for (std::size_t r = 0; r < nact; ++r) {
    const mc::BlockFrame f = plan.frame(r, val.data() + r * mc::kGS, unobs.data() + r * mc::kGS, normals);
    mc::LayoutResolve res;
    res.active_rank = plan.active_rank.data();
    for (int k = 0; k < 3; ++k) {
      res.ncb[k] = plan.ncb[k];
      res.block[k] = plan.coords[3 * r + k];
    }
    res.rank = std::uint32_t(r);
    res.info = info.data();
    res.voff = voff.data();
    res.vbase = vbase.data();
    for (int ci = 0; ci < mc::kCells; ++ci) {
      const std::size_t idx = r * mc::kCells + ci;
      EXPECT_TRUE(mc::emit_cell_thread(*plan.tables, f, ci, info[idx], voff[idx], toff[idx], vbase[r], tbase[r], out,
                                       res))
          << "block " << r << " cell " << ci << " refers to a vertex no cell created";
    }
  }
  return raw;
}

/// Bitwise equality of two equally long arrays (empty ones included: no memcmp on null).
bool same_bytes(const std::vector<Vec3f>& a, const std::vector<Vec3f>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3f)) == 0);
}

void expect_same(const ExtractResult& a, const ExtractResult& b) {
  ASSERT_EQ(a.mesh.positions.size(), b.mesh.positions.size());
  ASSERT_EQ(a.mesh.triangles.size(), b.mesh.triangles.size());
  ASSERT_EQ(a.mesh.normals.size(), b.mesh.normals.size());
  EXPECT_TRUE(same_bytes(a.mesh.positions, b.mesh.positions));
  EXPECT_TRUE(same_bytes(a.mesh.normals, b.mesh.normals));
  EXPECT_TRUE(a.mesh.triangles == b.mesh.triangles);
  EXPECT_EQ(a.stats.cells_visited, b.stats.cells_visited);
  EXPECT_EQ(a.stats.ambiguous_faces, b.stats.ambiguous_faces);
  EXPECT_EQ(a.stats.components_kept, b.stats.components_kept);
  EXPECT_EQ(a.stats.components_dropped, b.stats.components_dropped);
  EXPECT_EQ(a.stats.area_m2, b.stats.area_m2);
  EXPECT_EQ(a.stats.area_closed_box_m2, b.stats.area_closed_box_m2);
  EXPECT_EQ(a.stats.area_closed_unobserved_m2, b.stats.area_closed_unobserved_m2);
}

void check_volume(const TsdfVolume& vol, const ExtractParams& p) {
  const ExtractResult cpu = extract_surface_cpu(vol, p);
  const ExtractPlan plan = plan_extraction(vol, p);
  const ExtractResult emu = finish_extraction(plan, emulate_kernels(plan, p), p);
  expect_same(cpu, emu);
}

/// Surfaces over many blocks, leaving the box on three faces, noise, unobserved holes and
/// blocks seen empty.
TsdfVolume busy(std::uint32_t seed, int nx, int ny, int nz) {
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(nx, ny, nz, h, {-0.001 * nx, -0.001 * ny, -0.001 * nz});
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-0.5, 0.5);
  const Vec3d c1{U(rng) * nx * h, U(rng) * ny * h, U(rng) * nz * h};
  const Vec3d c2{0.001 * nx, 0.001 * ny, 0.0};  // on the +x, +y box faces
  TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) {
    double d = sphere_sdf(p, c1, 0.25 * nx * h);
    d = std::min(d, torus_sdf(p, {0, 0, 0}, 0.3 * ny * h, 0.08 * ny * h));
    d = std::min(d, sphere_sdf(p, c2, 0.2 * nz * h));
    return d;
  });
  for (int n = 0; n < 600; ++n) {
    const int i = int(rng() % nx), j = int(rng() % ny), k = int(rng() % nz);
    vol.at(i, j, k).tsdf = float(int(rng() % 5) - 2) * 0.5f;
  }
  for (int k = nz / 3; k < nz / 2; ++k)
    for (int j = 0; j < ny / 2; ++j)
      for (int i = nx / 4; i < nx / 2; ++i) vol.at(i, j, k).weight = 0.0f;
  for (std::size_t b = 0; b < vol.free_blocks().size(); b += 7) vol.free_blocks()[b] = 1;
  return vol;
}

TEST(CellLayout, KernelPassesGiveTheCpuMeshWithNormals) {
  ExtractParams p;
  p.min_weight = 0.5f;
  check_volume(busy(3, 70, 61, 53), p);
}

TEST(CellLayout, KernelPassesGiveTheCpuMeshWithoutNormalsAndKeepingAll) {
  ExtractParams p;
  p.min_weight = 0.5f;
  p.compute_normals = false;
  p.keep_all = true;
  p.support_face = 2;
  check_volume(busy(5, 41, 72, 33), p);
}

TEST(CellLayout, RandomSmallVolumes) {
  std::mt19937 rng(19);
  int meshes = 0;
  for (int n = 0; n < 200; ++n) {
    const int nx = 1 + int(rng() % 20), ny = 1 + int(rng() % 20), nz = 1 + int(rng() % 20);
    TsdfVolume vol(make_geometry(nx, ny, nz, 0.01));
    for (std::size_t i = 0; i < vol.size(); ++i) vol.data()[i] = Voxel{float(int(rng() % 9) - 4) * 0.25f, float(rng() % 3)};
    vol.mark_all_touched();
    ExtractParams p;
    p.compute_normals = rng() % 2;
    p.keep_all = rng() % 2;
    try {
      check_volume(vol, p);
      ++meshes;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::no_surface) << e.what();
    }
    if (HasFailure()) {
      ADD_FAILURE() << "volume " << n << " (" << nx << "x" << ny << "x" << nz << ")";
      break;
    }
  }
  EXPECT_GT(meshes, 150);
}

}  // namespace
