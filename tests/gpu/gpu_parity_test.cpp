// CPU as the oracle for the GPU: the same 100 frames integrated by both backends must give
// volumes that agree to 1e-5 in tsdf and exactly in weight, and the same volume extracted by
// both must give the same mesh (same counts, same triangles, positions within 1e-6 m).
// Skipped, visibly, on machines without a CUDA build or GPU.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <vector>

#include "common/test_util.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/device.hpp"
#include "scanforge/error.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/simulate.hpp"

using namespace scanforge;
namespace fs = std::filesystem;

namespace {
#define SF_REQUIRE_GPU() \
  if (!cuda_available()) GTEST_SKIP() << "no CUDA backend or GPU on this machine: GPU parity tests skipped"

struct Scene {
  sftest::TempDir dir{"sf-cuda"};
  fs::path capture;
  VolumeGeometry geom;
};

Scene& scene() {
  static Scene s;
  static bool made = false;
  if (!made) {
    s.capture = s.dir / "spot";
    SimulateOptions o;
    o.size_m = 0.2;
    o.frames = 100;
    o.seed = 11;
    SimulateReport r = simulate_capture(read_mesh(sftest::source_dir() / "data/spot.obj"), s.capture, o);
    Box3d b = r.object_box_world;
    const double m = 0.02;
    b.min = b.min - Vec3d{m, m, m};
    b.max = b.max + Vec3d{m, m, m};
    s.geom = geometry_for_box(b, 0.002, std::size_t(1) << 30);
    made = true;
  }
  return s;
}

/// The 100 frames through integrate_async (the CUDA backend sends them in batches of 16, the
/// last one partial) or, with `per_frame`, through integrate() one frame at a time (batches of
/// one), whose update count per frame goes to `updates`.
TsdfVolume integrate_all(Device d, bool per_frame = false, std::vector<std::size_t>* updates = nullptr) {
  Scene& s = scene();
  IntegrationParams ip;
  ip.truncation_m = 0.008;
  auto integ = make_integrator(s.geom, ip, d);
  auto src = open_capture(s.capture);
  Frame f;
  int n = 0;
  std::size_t sum = 0;
  while (src->next(f) && n < 100) {
    if (per_frame) {
      const std::size_t u = integ->integrate(f);
      sum += u;
      if (updates) updates->push_back(u);
    } else {
      integ->integrate_async(f);
    }
    ++n;
  }
  EXPECT_EQ(n, 100);
  if (per_frame) {
    EXPECT_EQ(integ->total_updates(), sum);
  }
  return integ->volume();
}
}  // namespace

TEST(CudaParity, VolumesAgreeAfterTheSame100Frames) {
  SF_REQUIRE_GPU();
  TsdfVolume cpu = integrate_all(Device::cpu);
  TsdfVolume gpu = integrate_all(Device::cuda);
  ASSERT_EQ(cpu.size(), gpu.size());
  std::size_t weight_mismatch = 0, tsdf_mismatch = 0, observed = 0;
  double max_dt = 0;
  for (std::size_t i = 0; i < cpu.size(); ++i) {
    const Voxel a = cpu.data()[i], b = gpu.data()[i];
    if (a.weight != b.weight) ++weight_mismatch;
    double dt = std::fabs(double(a.tsdf) - double(b.tsdf));
    max_dt = std::max(max_dt, dt);
    if (dt > 1e-5) ++tsdf_mismatch;
    observed += a.weight > 0;
  }
  EXPECT_GT(observed, 10000u);
  EXPECT_EQ(weight_mismatch, 0u);
  EXPECT_EQ(tsdf_mismatch, 0u) << "max |dtsdf| = " << max_dt;
  EXPECT_EQ(cpu.touched_blocks(), gpu.touched_blocks());
  EXPECT_EQ(cpu.free_blocks(), gpu.free_blocks());
}

TEST(CudaParity, FrameByFrameGivesTheBatchedVolumeAndTheCpuUpdateCounts) {
  SF_REQUIRE_GPU();
  std::vector<std::size_t> cpu_updates, gpu_updates;
  TsdfVolume cpu = integrate_all(Device::cpu, true, &cpu_updates);
  TsdfVolume one = integrate_all(Device::cuda, true, &gpu_updates);
  TsdfVolume batched = integrate_all(Device::cuda);
  EXPECT_EQ(cpu_updates, gpu_updates);
  ASSERT_EQ(one.size(), batched.size());
  std::size_t differ = 0;
  for (std::size_t i = 0; i < one.size(); ++i)
    differ += one.data()[i].tsdf != batched.data()[i].tsdf || one.data()[i].weight != batched.data()[i].weight;
  EXPECT_EQ(differ, 0u) << "batches of 16 and of 1 must give bitwise the same volume";
  EXPECT_EQ(one.touched_blocks(), batched.touched_blocks());
  EXPECT_EQ(one.free_blocks(), batched.free_blocks());
  std::size_t cpu_differ = 0;
  for (std::size_t i = 0; i < one.size(); ++i) cpu_differ += one.data()[i].weight != cpu.data()[i].weight;
  EXPECT_EQ(cpu_differ, 0u);
}

/// Same counts, the same triangles, positions and normals equal (the kernels run the CPU's
/// per-cell code: bitwise equality is expected; the bound is 1e-6 m), same statistics.
void expect_same_extraction(const TsdfVolume& vol, const ExtractParams& p) {
  ExtractResult a = extract_surface(vol, p, Device::cpu);
  ExtractResult b = extract_surface(vol, p, Device::cuda);
  ASSERT_EQ(a.mesh.positions.size(), b.mesh.positions.size());
  ASSERT_EQ(a.mesh.triangles.size(), b.mesh.triangles.size());
  ASSERT_EQ(a.mesh.normals.size(), b.mesh.normals.size());
  EXPECT_TRUE(a.mesh.triangles == b.mesh.triangles);
  double max_d = 0, max_n = 0;
  std::size_t differing = 0;
  for (std::size_t i = 0; i < a.mesh.positions.size(); ++i)
    for (int k = 0; k < 3; ++k) {
      const double d = std::fabs(double(a.mesh.positions[i][k]) - double(b.mesh.positions[i][k]));
      max_d = std::max(max_d, d);
      differing += d != 0;
    }
  for (std::size_t i = 0; i < a.mesh.normals.size(); ++i)
    for (int k = 0; k < 3; ++k)
      max_n = std::max(max_n, std::fabs(double(a.mesh.normals[i][k]) - double(b.mesh.normals[i][k])));
  EXPECT_LE(max_d, 1e-6);
  EXPECT_EQ(differing, 0u) << "coordinates not bitwise equal (max difference " << max_d << " m)";
  EXPECT_EQ(max_n, 0.0);
  EXPECT_TRUE(check_mesh(b.mesh).printable);
  EXPECT_EQ(a.stats.components_kept, b.stats.components_kept);
  EXPECT_EQ(a.stats.ambiguous_faces, b.stats.ambiguous_faces);
  EXPECT_EQ(a.stats.cells_visited, b.stats.cells_visited);
  EXPECT_EQ(a.stats.area_m2, b.stats.area_m2);
  EXPECT_EQ(a.stats.area_closed_unobserved_m2, b.stats.area_closed_unobserved_m2);
  EXPECT_TRUE(a.vertex_evidence == b.vertex_evidence);
  EXPECT_EQ(a.vertex_evidence.size(), p.vertex_evidence ? a.mesh.positions.size() : 0u);
  std::printf("[ parity   ] %zu vertices, %zu triangles: identical\n", b.mesh.positions.size(), b.mesh.triangles.size());
}

TEST(CudaParity, SameMeshFromTheSameVolume) {
  SF_REQUIRE_GPU();
  const TsdfVolume vol = integrate_all(Device::cpu);
  ExtractParams p;
  expect_same_extraction(vol, p);
  p.compute_normals = false;
  p.keep_all = true;
  p.min_weight = 0.0f;
  expect_same_extraction(vol, p);
  p = ExtractParams{};
  p.vertex_evidence = true;
  expect_same_extraction(vol, p);
}

TEST(CudaParity, SameMeshFromTheGpuIntegratedVolume) {
  SF_REQUIRE_GPU();
  const TsdfVolume vol = integrate_all(Device::cuda);
  expect_same_extraction(vol, ExtractParams{});
}

TEST(CudaParity, SameMeshFromAVolumeSpanningManyChunks) {
  SF_REQUIRE_GPU();
  // A 300^3 field of many small spheres: tens of thousands of active blocks, so the host
  // gather and the uploads run in several chunks; unobserved slabs and blocks seen empty.
  VolumeGeometry g;
  g.nx = g.ny = g.nz = 300;
  g.voxel_size_m = 0.002;
  TsdfVolume vol(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double x = std::fmod(i * 0.37, 7.0) - 3.5, y = std::fmod(j * 0.41, 7.0) - 3.5, z = std::fmod(k * 0.29, 7.0) - 3.5;
        const double d = (std::sqrt(x * x + y * y + z * z) - 2.2) / 3.0;
        vol.at(i, j, k) = Voxel{float(std::max(-1.0, std::min(1.0, d))), (i / 37 + k / 23) % 5 == 0 ? 0.0f : 2.0f};
      }
  vol.mark_all_touched();
  for (std::size_t b = 0; b < vol.free_blocks().size(); b += 11) vol.free_blocks()[b] = 1;
  ExtractParams p;
  p.keep_all = true;
  expect_same_extraction(vol, p);
}

TEST(CudaParity, ReportsTheExtractionDevice) {
  SF_REQUIRE_GPU();
  EXPECT_TRUE(cuda_extraction_available());
}

TEST(CudaParity, DeviceSelection) {
  if (cuda_available()) {
    EXPECT_EQ(resolve_device(Device::auto_select), Device::cuda);
  } else {
    EXPECT_EQ(resolve_device(Device::auto_select), Device::cpu);
    EXPECT_THROW(resolve_device(Device::cuda), Error);
  }
  EXPECT_EQ(resolve_device(Device::cpu), Device::cpu);
  // Extraction: on CUDA only when asked for by name.
  EXPECT_EQ(extraction_device(Device::auto_select), Device::cpu);
  EXPECT_EQ(extraction_device(Device::cpu), Device::cpu);
  if (cuda_available()) {
    EXPECT_EQ(extraction_device(Device::cuda), Device::cuda);
  } else {
    EXPECT_THROW(extraction_device(Device::cuda), Error);
  }
}
