// The TSDF update rule, confidence weighting and the CPU integrator against analytic depth maps.
#include <gtest/gtest.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <vector>

#include "core/tsdf_math.hpp"
#include "scanforge/error.hpp"
#include "integrate/cpu_integrator.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/volume.hpp"

using namespace scanforge;

namespace {
core::IntegrateParamsF params_f(float mu = 0.01f, float cap = 255.0f) {
  core::IntegrateParamsF p{};
  p.trunc_m = mu;
  p.inv_trunc = 1.0f / mu;
  p.max_weight = cap;
  p.min_depth_m = 0.1f;
  p.max_depth_m = 5.0f;
  p.conf_weight[0] = 0.2f;
  p.conf_weight[1] = 0.6f;
  p.conf_weight[2] = 1.0f;
  return p;
}

// A camera at the world origin looking along +z (CV axes), seeing a fronto-parallel plane.
Frame plane_frame(float depth_m, int w = 64, int h = 48, std::uint8_t conf = 2, bool with_conf = true) {
  Frame f;
  f.name = "plane";
  f.width = w;
  f.height = h;
  f.depth_m.assign(std::size_t(w) * h, depth_m);
  if (with_conf) f.confidence.assign(std::size_t(w) * h, conf);
  f.K = {50.0, 50.0, (w - 1) / 2.0, (h - 1) / 2.0, w, h};
  f.T_world_camera = Rigid3d::identity();
  return f;
}

VolumeGeometry small_grid(double vs = 0.005) {
  VolumeGeometry g;
  g.voxel_size_m = vs;
  g.nx = 24;
  g.ny = 24;
  g.nz = 40;
  g.origin_m = {-0.06, -0.06, 0.4};
  return g;
}
}  // namespace

TEST(TsdfUpdate, RunningAverageMatchesPaperFormula) {
  auto p = params_f(0.01f, 255.0f);
  float tsdf = 1.0f, weight = 0.0f;
  // First observation replaces the initial value entirely.
  core::tsdf_update(tsdf, weight, 0.005f, 1.0f, p);
  EXPECT_FLOAT_EQ(tsdf, 0.5f);
  EXPECT_FLOAT_EQ(weight, 1.0f);
  // Second observation with weight 3: (1*0.5 + 3*(-0.2)) / 4.
  core::tsdf_update(tsdf, weight, -0.002f, 3.0f, p);
  EXPECT_NEAR(tsdf, (0.5f - 0.6f) / 4.0f, 1e-6);
  EXPECT_FLOAT_EQ(weight, 4.0f);
  // Clamping to [-1, 1] beyond the truncation band.
  float t2 = 0, w2 = 0;
  core::tsdf_update(t2, w2, 0.5f, 1.0f, p);
  EXPECT_FLOAT_EQ(t2, 1.0f);
  core::tsdf_update(t2, w2, -0.5f, 1.0f, p);
  EXPECT_FLOAT_EQ(t2, 0.0f);
}

TEST(TsdfUpdate, WeightIsCapped) {
  auto p = params_f(0.01f, 10.0f);
  float tsdf = 1.0f, weight = 0.0f;
  for (int i = 0; i < 100; ++i) core::tsdf_update(tsdf, weight, 0.0f, 1.0f, p);
  EXPECT_FLOAT_EQ(weight, 10.0f);
  EXPECT_NEAR(tsdf, 0.0f, 1e-6);
}

TEST(TsdfUpdate, ConfidenceSelectsWeightAndHiddenVoxelsAreSkipped) {
  auto p = params_f(0.01f);
  core::CameraF cam{};
  const float I[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
  std::memcpy(cam.T_cw, I, sizeof I);
  cam.fx = cam.fy = 10;
  cam.cx = cam.cy = 0;
  cam.width = cam.height = 1;
  float depth = 1.0f;
  for (std::uint8_t c = 0; c < 3; ++c) {
    float tsdf = 1.0f, weight = 0.0f;
    ASSERT_TRUE(core::integrate_voxel(tsdf, weight, 0, 0, 0.995f, cam, &depth, &c, p));
    EXPECT_FLOAT_EQ(weight, p.conf_weight[c]);
    EXPECT_NEAR(tsdf, 0.5f, 1e-5);
  }
  // Without a confidence map every pixel counts as high.
  float tsdf = 1.0f, weight = 0.0f;
  ASSERT_TRUE(core::integrate_voxel(tsdf, weight, 0, 0, 0.995f, cam, &depth, nullptr, p));
  EXPECT_FLOAT_EQ(weight, 1.0f);
  // More than mu behind the surface: untouched.
  tsdf = 1.0f, weight = 0.0f;
  EXPECT_FALSE(core::integrate_voxel(tsdf, weight, 0, 0, 1.02f, cam, &depth, nullptr, p));
  EXPECT_EQ(weight, 0.0f);
  // Depth outside the range: ignored.
  float far = 9.0f;
  EXPECT_FALSE(core::integrate_voxel(tsdf, weight, 0, 0, 8.99f, cam, &far, nullptr, p));
  // Invalid depth (0): ignored.
  float zero = 0.0f;
  EXPECT_FALSE(core::integrate_voxel(tsdf, weight, 0, 0, 0.5f, cam, &zero, nullptr, p));
}

TEST(CpuIntegrator, PlaneGivesAnalyticTsdfNearTheSurface) {
  VolumeGeometry g = small_grid();
  IntegrationParams ip;
  ip.truncation_m = 0.02;
  ip.front_trunc = 0;     // the plain TSDF band (the bands around it: OccupiedBandBehindTheSurface)
  ip.behind_weight = 0;
  auto integ = make_cpu_integrator(g, ip);
  const float D = 0.5f;
  Frame f = plane_frame(D);
  for (int i = 0; i < 3; ++i) EXPECT_GT(integ->integrate(f), 0u);
  const TsdfVolume& v = integ->volume();
  int checked = 0;
  for (int z = 0; z < g.nz; ++z) {
    double zc = g.origin_m.z + z * g.voxel_size_m;
    double sdf = D - zc;
    const Voxel& vx = v.at(g.nx / 2, g.ny / 2, z);
    if (sdf < -ip.truncation_m - 1e-6) {
      EXPECT_EQ(vx.weight, 0.0f) << "voxel behind the band must stay unobserved, z=" << zc;
    } else if (std::fabs(sdf) < ip.truncation_m * 0.99) {
      EXPECT_FLOAT_EQ(vx.weight, 3.0f);
      EXPECT_NEAR(vx.tsdf, sdf / ip.truncation_m, 1e-4) << "z=" << zc;
      ++checked;
    }
  }
  EXPECT_GE(checked, 6);
}

TEST(CpuIntegrator, TouchesOnlyBlocksNearTheSurface) {
  VolumeGeometry g = small_grid();
  g.nz = 160;  // 0.8 m deep
  IntegrationParams ip;
  ip.truncation_m = 0.01;
  ip.front_trunc = 0;
  ip.behind_weight = 0;
  auto integ = make_cpu_integrator(g, ip);
  integ->integrate(plane_frame(0.6f));
  const auto& touched = integ->volume().touched_blocks();
  std::size_t n = 0;
  for (auto t : touched) n += t != 0;
  // The plane crosses at most 2 block layers in z; all x/y blocks of those layers.
  EXPECT_GT(n, 0u);
  EXPECT_LE(n, std::size_t(g.bx()) * g.by() * 2);
  // Voxels far in front of the plane were not visited at all.
  EXPECT_EQ(integ->volume().at(12, 12, 10).weight, 0.0f);

  // The default bands (free space front_trunc mu in front, occupied behind_trunc mu behind)
  // widen the segment to (2 + front + behind) mu = 0.1 m: at most that many 4 cm block layers
  // plus one, and still nothing far in front.
  IntegrationParams def;
  def.truncation_m = 0.01;
  auto integ2 = make_cpu_integrator(g, def);
  integ2->integrate(plane_frame(0.6f));
  std::size_t n2 = 0;
  for (auto t : integ2->volume().touched_blocks()) n2 += t != 0;
  const double seg = (2 + def.front_trunc + def.behind_trunc) * def.truncation_m;
  EXPECT_GT(n2, n);
  EXPECT_LE(n2, std::size_t(g.bx()) * g.by() * std::size_t(std::ceil(seg / (8 * g.voxel_size_m)) + 1));
  EXPECT_EQ(integ2->volume().at(12, 12, 10).weight, 0.0f);
}

TEST(CpuIntegrator, SameVolumeForAnyThreadCount) {
  VolumeGeometry g = small_grid();
  IntegrationParams ip;
  ip.truncation_m = 0.015;
  auto run = [&](int threads) {
    tbb::global_control c(tbb::global_control::max_allowed_parallelism, threads);
    auto integ = make_cpu_integrator(g, ip);
    for (int i = 0; i < 5; ++i) {
      Frame f = plane_frame(0.45f + 0.01f * i);
      // A tilted camera for variety.
      double a = 0.05 * i;
      f.T_world_camera.R.m[0][0] = std::cos(a);
      f.T_world_camera.R.m[0][2] = std::sin(a);
      f.T_world_camera.R.m[2][0] = -std::sin(a);
      f.T_world_camera.R.m[2][2] = std::cos(a);
      integ->integrate(f);
    }
    const TsdfVolume& v = integ->volume();
    return std::vector<Voxel>(v.data(), v.data() + v.size());
  };
  auto a = run(1), b = run(2), c = run(16);
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(0, std::memcmp(a.data(), b.data(), a.size() * sizeof(Voxel)));
  EXPECT_EQ(0, std::memcmp(a.data(), c.data(), a.size() * sizeof(Voxel)));
}

TEST(VolumeGeometry, RefusesVolumesOverTheBudgetWithAVoxelSizeThatFits) {
  Box3d box{{0, 0, 0}, {1, 1, 1}};
  try {
    geometry_for_box(box, 0.001, std::size_t(64) << 20);
    FAIL() << "expected limit_exceeded";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::limit_exceeded);
    std::string msg = e.what();
    EXPECT_NE(msg.find("--voxel"), std::string::npos) << msg;
    // The suggested voxel size really fits.
    double suggested = std::stod(msg.substr(msg.find("--voxel ") + 8));
    EXPECT_NO_THROW(geometry_for_box(box, suggested, std::size_t(64) << 20));
  }
  VolumeGeometry g = geometry_for_box(box, 0.01, std::size_t(64) << 20);
  EXPECT_EQ(g.nx, 101);
  EXPECT_NEAR(g.bounds().max.x - g.bounds().min.x, 1.0, 1e-9);
}

TEST(CpuIntegrator, CarvesBlocksSeenEntirelyEmpty) {
  VolumeGeometry g = small_grid();
  g.nx = g.ny = 16;
  g.origin_m = {-0.0375, -0.0375, 0.3};
  g.nz = 80;  // z from 0.3 to 0.695 m
  IntegrationParams ip;
  ip.truncation_m = 0.01;
  ip.carve_min_frames = 1;
  auto integ = make_cpu_integrator(g, ip);
  const float D = 0.55f;
  Frame f = plane_frame(D, 160, 120);
  f.K = {150.0, 150.0, 79.5, 59.5, 160, 120};
  integ->integrate(f);
  const TsdfVolume& v = integ->volume();
  std::size_t n_free = 0;
  for (int bz = 0; bz < g.bz(); ++bz) {
    // Block bz spans voxel centres z0 .. z0 + 7 voxels.
    const double z0 = g.origin_m.z + bz * 8 * g.voxel_size_m, z1 = z0 + 7 * g.voxel_size_m;
    for (int by = 0; by < g.by(); ++by)
      for (int bx = 0; bx < g.bx(); ++bx) {
        const bool is_free = v.free_blocks()[std::size_t(bx) + g.bx() * (by + std::size_t(g.by()) * bz)] != 0;
        if (z1 > D - ip.truncation_m) {
          EXPECT_FALSE(is_free) << "block reaching the surface band, bz=" << bz;
        }
        if (z1 < D - ip.truncation_m - 0.01) {
          EXPECT_TRUE(is_free) << "block well in front of the plane, bz=" << bz;
        }
        n_free += is_free;
      }
  }
  EXPECT_GT(n_free, 0u);
  // Invalid depth never carves.
  auto integ2 = make_cpu_integrator(g, ip);
  Frame bad = f;
  std::fill(bad.depth_m.begin(), bad.depth_m.end(), 0.0f);
  integ2->integrate(bad);
  for (auto b : integ2->volume().free_blocks()) EXPECT_EQ(b, 0);

  // By default one frame is not enough: a block is carved once carve_min_frames frames have
  // seen it empty (a single depth that reads centimetres too far must not carve an object's
  // inside).
  IntegrationParams ip3 = ip;
  ip3.carve_min_frames = 3;
  auto integ3 = make_cpu_integrator(g, ip3);
  for (int k = 0; k < 3; ++k) {
    integ3->integrate(f);
    std::size_t n = 0;
    for (auto b : integ3->volume().free_blocks()) n += b != 0;
    if (k < 2) EXPECT_EQ(n, 0u) << "after " << k + 1 << " frame(s)";
    else EXPECT_EQ(n, n_free);
  }
  EXPECT_EQ(integ3->volume().free_blocks(), v.free_blocks());
}

// The occupied band behind the surface: voxels between mu and (1 + behind_trunc) mu behind a
// measured plane take -1 at behind_weight times the pixel weight; voxels further behind stay
// untouched, and the truncation band itself is unchanged.
namespace {
/// A 16 x 16 x 80 column of 2.5 mm voxels along the optical axis from z = 0.3 m, and settings
/// with a 1 cm truncation and an occupied band of 2 truncations at weight 0.25: for the
/// occupied-band tests on a plane at 0.45 m.
VolumeGeometry band_column() {
  VolumeGeometry g = small_grid();
  g.nx = g.ny = 16;
  g.origin_m = {-0.0375, -0.0375, 0.3};
  g.nz = 80;
  return g;
}
IntegrationParams band_params() {
  IntegrationParams ip;
  ip.truncation_m = 0.01;
  ip.behind_trunc = 2.0;
  ip.behind_weight = 0.25f;
  return ip;
}
}  // namespace

TEST(CpuIntegrator, OccupiedBandBehindTheSurface) {
  const VolumeGeometry g = band_column();
  const IntegrationParams ip = band_params();
  IntegrationParams plain = ip;
  plain.behind_weight = 0;
  const float D = 0.45f;
  Frame f = plane_frame(D, 160, 120);
  f.K = {150.0, 150.0, 79.5, 59.5, 160, 120};
  auto a = make_cpu_integrator(g, ip), b = make_cpu_integrator(g, plain);
  a->integrate(f);
  b->integrate(f);
  const TsdfVolume &va = a->volume(), &vb = b->volume();
  std::size_t band = 0, behind = 0;
  for (int z = 0; z < g.nz; ++z) {
    const double sdf = D - (g.origin_m.z + z * g.voxel_size_m);
    const Voxel& x = va.at(8, 8, z);
    const Voxel& y = vb.at(8, 8, z);
    if (sdf >= -ip.truncation_m + 1e-4) {
      EXPECT_EQ(x.tsdf, y.tsdf) << "z " << z;
      EXPECT_EQ(x.weight, y.weight);
      band += x.weight > 0;
    } else if (sdf < -ip.truncation_m - 1e-4 && sdf > -3 * ip.truncation_m + 1e-4) {
      EXPECT_FLOAT_EQ(x.tsdf, -1.0f) << "z " << z;
      EXPECT_FLOAT_EQ(x.weight, 0.25f);
      EXPECT_EQ(y.weight, 0.0f);
      ++behind;
    } else if (sdf < -3 * ip.truncation_m - 1e-4) {
      EXPECT_EQ(x.weight, 0.0f) << "z " << z;
    }
  }
  EXPECT_GT(band, 5u);
  EXPECT_GE(behind, 3u);
}

// The occupied band's weight limit (IntegrationParams::behind_max_weight, core::band_capped_weight):
// band votes move the average but raise the weight only up to the limit, never lower it, and
// (unless behind_limit_free) leave voxels whose average says free space to the plain average.
TEST(TsdfUpdate, OccupiedBandWeightLimit) {
  core::IntegrateParamsF p = params_f(0.01f);
  p.behind_m = 0.04f;
  p.behind_weight = 0.2f;
  const float depth = 0.5f;
  const std::uint8_t conf = 2;
  const float zc = depth + 0.02f;  // 2 mu behind the surface: in the band
  auto votes = [&](core::IntegrateParamsF q, float tsdf, float weight, int n) {
    Voxel v{tsdf, weight};
    for (int k = 0; k < n; ++k) EXPECT_TRUE(core::integrate_voxel_at(v.tsdf, v.weight, zc, 0, &depth, &conf, q));
    return v;
  };
  // No limit (0): the weight grows by 0.2 a vote.
  EXPECT_FLOAT_EQ(votes(p, 1.0f, 0.0f, 10).weight, 2.0f);
  core::IntegrateParamsF lim = p;
  lim.behind_max_weight = 0.5f;
  Voxel v = votes(lim, 1.0f, 0.0f, 10);  // a voxel only the band reaches
  EXPECT_EQ(v.weight, 0.5f);
  EXPECT_FLOAT_EQ(v.tsdf, -1.0f);
  // Weight above the limit from direct measurements is kept, not lowered; the value moves.
  v = votes(lim, -0.5f, 1.0f, 1);
  EXPECT_EQ(v.weight, 1.0f);
  EXPECT_FLOAT_EQ(v.tsdf, (-0.5f - 0.2f) / 1.2f);
  // A voxel seen free (tsdf > 0): the plain average, unless the limit applies there too.
  v = votes(lim, 0.5f, 1.0f, 1);
  EXPECT_FLOAT_EQ(v.weight, 1.2f);
  EXPECT_FLOAT_EQ(v.tsdf, (0.5f - 0.2f) / 1.2f);
  lim.behind_limit_free = 1;
  v = votes(lim, 0.5f, 1.0f, 1);
  EXPECT_EQ(v.weight, 1.0f);
  EXPECT_FLOAT_EQ(v.tsdf, (0.5f - 0.2f) / 1.2f);
  // The truncation band itself is never limited.
  Voxel near{1.0f, 0.0f};
  for (int k = 0; k < 10; ++k) core::integrate_voxel_at(near.tsdf, near.weight, depth + 0.005f, 0, &depth, &conf, lim);
  EXPECT_FLOAT_EQ(near.weight, 10.0f);
}

// Through the integrator and the options: twenty frames of a plane give the band's voxels the
// limit's weight (2), not 20 x 0.25 = 5, and leave every other voxel as without the limit.
TEST(CpuIntegrator, OccupiedBandWeightLimitOverManyFrames) {
  const VolumeGeometry g = band_column();
  IntegrationParams plain = band_params();
  plain.behind_max_weight = 0.0f;  // no limit
  IntegrationParams ip = plain;
  ip.behind_max_weight = 2.0f;
  EXPECT_EQ(core_params(ip).behind_max_weight, 2.0f);
  ip.behind_max_weight = -1.0f;
  EXPECT_THROW(core_params(ip), Error);
  ip.behind_max_weight = 2.0f;
  const float D = 0.45f;
  Frame f = plane_frame(D, 160, 120);
  f.K = {150.0, 150.0, 79.5, 59.5, 160, 120};
  auto a = make_cpu_integrator(g, ip), b = make_cpu_integrator(g, plain);
  for (int k = 0; k < 20; ++k) {
    a->integrate(f);
    b->integrate(f);
  }
  std::size_t band = 0;
  for (int z = 0; z < g.nz; ++z) {
    const double sdf = D - (g.origin_m.z + z * g.voxel_size_m);
    const Voxel& x = a->volume().at(8, 8, z);
    const Voxel& y = b->volume().at(8, 8, z);
    if (sdf < -ip.truncation_m - 1e-4 && sdf > -3 * ip.truncation_m + 1e-4) {
      EXPECT_EQ(x.weight, 2.0f) << "z " << z;
      EXPECT_FLOAT_EQ(y.weight, 5.0f) << "z " << z;
      EXPECT_FLOAT_EQ(x.tsdf, -1.0f);
      ++band;
    } else if (sdf > -ip.truncation_m + 1e-4 || sdf < -3 * ip.truncation_m - 1e-4) {
      EXPECT_EQ(x.tsdf, y.tsdf) << "z " << z;
      EXPECT_EQ(x.weight, y.weight) << "z " << z;
    }
  }
  EXPECT_GE(band, 3u);
}

namespace {
/// A small deterministic generator of uniform numbers in [0, 1) (a linear congruential one).
auto uniform01(std::uint32_t seed) {
  return [rng = seed]() mutable {
    rng = rng * 1664525u + 1013904223u;
    return float(rng >> 8) / float(1u << 24);
  };
}

/// Four tilted, noisy depth maps with holes, NaNs, depths beyond the range and mixed
/// confidence (the third frame without), seen from rotated cameras off the axis, 24 pixels
/// wide (three groups of eight AVX2 lanes) but for the last, 21 wide (rows that end inside a
/// group), for the oracle tests below.
std::vector<Frame> oracle_frames() {
  auto next = uniform01(12345);
  std::vector<Frame> frames;
  for (int k = 0; k < 4; ++k) {
    Frame f = plane_frame(0.6f, k == 3 ? 21 : 24, 18);  // a narrow view: touched blocks straddle its edges
    f.K.fx = f.K.fy = 120.0;
    for (int v = 0; v < f.height; ++v)
      for (int u = 0; u < f.width; ++u) {
        float& d = f.depth_m[std::size_t(v) * f.width + u];
        d = 0.2f + 0.004f * float(u) + 0.003f * float(v) + 0.01f * (next() - 0.5f);
        const float r = next();
        // The 21-wide frame's last five columns (past its two groups of eight AVX2 lanes) hold
        // far more unusable depths.
        const float bad = (f.width == 21 && u >= 16) ? 5.0f : 1.0f;
        if (r < 0.03f * bad) d = 0.0f;
        else if (r < 0.05f * bad) d = std::nanf("");
        else if (r < 0.07f * bad) d = 9.0f;  // beyond max_depth
        f.confidence[std::size_t(v) * f.width + u] = std::uint8_t(next() * 3.0f);
      }
    const double a = 0.3 + 0.05 * k;  // a turn about y, and the camera moved off the axis
    f.T_world_camera.R.m[0][0] = std::cos(a);
    f.T_world_camera.R.m[0][2] = std::sin(a);
    f.T_world_camera.R.m[2][0] = -std::sin(a);
    f.T_world_camera.R.m[2][2] = std::cos(a);
    f.T_world_camera.t = {-0.05 + 0.004 * k, 0.01, -0.1};
    if (k == 2) f.confidence.clear();  // a frame without confidence
    frames.push_back(f);
  }
  return frames;
}

VolumeGeometry oracle_grid() {
  VolumeGeometry g = small_grid();
  g.nx = 29;  // not a multiple of 8: partial rows
  g.nz = 60;
  g.origin_m = {-0.06, -0.06, -0.05};
  return g;
}
}  // namespace

TEST(CpuIntegrator, BlocksAreThoseTheSegmentsSamplesFallIn) {
  // Pass 1 (eight pixels at a time in AVX2 lanes where the CPU has them; ctest runs this test
  // again with SCANFORGE_NO_AVX2=1) against the definition: every sample of every usable
  // pixel's segment, core::block_on_ray, nothing else. Low-confidence pixels weigh 0 in one
  // of the settings, so they must not mark blocks there.
  const VolumeGeometry g = oracle_grid();
  IntegrationParams low_ignored;
  low_ignored.weight_low = 0.0f;
  IntegrationParams plain;
  plain.front_trunc = 0;
  plain.behind_trunc = 0;
  for (const IntegrationParams& ip : {IntegrationParams{}, low_ignored, plain})
    for (const Frame& f : oracle_frames()) {
      auto integ = make_cpu_integrator(g, ip);
      integ->integrate(f);
      const core::IntegrateParamsF pf = core_params(ip);
      const core::GridRaysF rays = grid_rays(g, f);
      const core::BlockGridF bg = block_grid(g);
      const core::CameraF cam = camera_of(f);
      const int samples = core::segment_samples(core::segment_length(pf), float(g.voxel_size_m) * 8);
      std::vector<std::uint8_t> want(g.block_count(), 0);
      for (int v = 0; v < f.height; ++v)
        for (int u = 0; u < f.width; ++u) {
          const std::size_t q = std::size_t(v) * f.width + u;
          const float d = f.depth_m[q];
          if (!(d >= pf.min_depth_m && d <= pf.max_depth_m)) continue;
          if (!f.confidence.empty() && !(pf.conf_weight[std::min<int>(f.confidence[q], 2)] > 0.0f)) continue;
          const core::PixelRayG ray =
              core::pixel_ray(rays, (float(u) - cam.cx) / cam.fx, (float(v) - cam.cy) / cam.fy);
          for (int s = 0; s < samples; ++s) {
            const float z = core::segment_sample_z(pf, d, s, samples);
            if (z <= 0.0f) continue;
            const long long b = core::block_on_ray(bg, ray, z);
            if (b >= 0) want[std::size_t(b)] = 1;
          }
        }
      std::size_t n = 0;
      for (auto w : want) n += w;
      EXPECT_GT(n, 0u);
      EXPECT_EQ(integ->volume().touched_blocks(), want);
    }
}

TEST(CpuIntegrator, BlockLoopGivesThePerVoxelFunctionsResult) {
  // The CPU loop splits the shared per-voxel update (projection for a row of voxels at once,
  // then the updates, full rows in AVX2 lanes where the CPU has them; ctest runs this test
  // a second time with SCANFORGE_NO_AVX2=1 for the scalar path); the CUDA kernel calls
  // core::integrate_voxel_cam per voxel. Both must give the same bits: four frames against
  // that function applied, frame after frame, to every voxel of the blocks each frame
  // touches, on tilted, noisy depth maps with holes and NaNs and mixed confidence, seen from
  // rotated cameras, whose views leave part of the grid (and of some blocks) outside the
  // image and behind the camera. The grid's x size is not a multiple of 8 (partial rows).
  const VolumeGeometry g = oracle_grid();
  const std::vector<Frame> frames = oracle_frames();
  IntegrationParams limited;  // the band's weight limit, reached within the four frames
  limited.behind_max_weight = 0.3f;
  IntegrationParams limited_free = limited;
  limited_free.behind_limit_free = true;
  IntegrationParams unlimited;
  unlimited.behind_max_weight = 0.0f;
  for (const IntegrationParams& ip : {IntegrationParams{}, unlimited, [] {
                                        IntegrationParams p;
                                        p.front_trunc = 0;
                                        p.behind_trunc = 0;
                                        return p;
                                      }(), limited, limited_free}) {
    auto integ = make_cpu_integrator(g, ip);
    for (const Frame& f : frames) ASSERT_GT(integ->integrate(f), 0u);
    const TsdfVolume& got = integ->volume();
    TsdfVolume want(g);
    const core::IntegrateParamsF pf = core_params(ip);
    std::size_t blocks = 0, partial_rows = 0;
    for (const Frame& f : frames) {
      // The blocks this frame touches depend on its depth alone: a fresh integrator's.
      auto alone = make_cpu_integrator(g, ip);
      alone->integrate(f);
      const auto& touched = alone->volume().touched_blocks();
      const core::CameraF cam = camera_of(f);
      const core::GridInCameraF gc = grid_in_camera(g, f);
      const std::uint8_t* conf = f.confidence.empty() ? nullptr : f.confidence.data();
      for (int z = 0; z < g.nz; ++z)
        for (int y = 0; y < g.ny; ++y) {
          float rc[3];
          core::grid_row_in_camera(gc, y, z, rc);
          for (int x = 0; x < g.nx; ++x) {
            const std::size_t b = std::size_t(x / 8) + std::size_t(g.bx()) * (y / 8 + std::size_t(g.by()) * (z / 8));
            if (!touched[b]) continue;
            blocks += (x % 8 == 0 && y % 8 == 0 && z % 8 == 0);
            partial_rows += x == g.nx - 1;
            float xc, yc, zc;
            core::grid_voxel_in_camera(gc, rc, x, xc, yc, zc);
            Voxel& w = want.at(x, y, z);
            core::integrate_voxel_cam(w.tsdf, w.weight, xc, yc, zc, cam, f.depth_m.data(), conf, pf);
          }
        }
    }
    EXPECT_GT(blocks, 0u);
    EXPECT_GT(partial_rows, 0u);
    EXPECT_LT(blocks, frames.size() * g.block_count());
    std::size_t observed = 0, averaged = 0;
    for (std::size_t i = 0; i < want.size(); ++i) {
      observed += want.data()[i].weight > 0;
      averaged += want.data()[i].weight > 1.0f;  // more than one frame's weight (1 at most)
    }
    EXPECT_GT(observed, 1000u);
    EXPECT_GT(averaged, 100u);
    EXPECT_EQ(std::memcmp(got.data(), want.data(), got.size() * sizeof(Voxel)), 0);
  }
}

TEST(CpuIntegrator, CarvingIsTheSeenEmptyRuleFrameAfterFrame) {
  // Pass 3 (eight blocks at a time in AVX2 lanes where the CPU has them; ctest runs this
  // test again with SCANFORGE_NO_AVX2=1) against core::block_seen_empty applied to every
  // block, frame after frame: a wide grid (19 blocks along x, the last one partial) seen
  // through noisy, holed depth maps of a far wall from turned cameras, some blocks out of
  // the view, some behind the camera.
  VolumeGeometry g;
  g.voxel_size_m = 0.01;
  g.nx = 150;
  g.ny = 40;
  g.nz = 48;
  g.origin_m = {-0.75, -0.2, -0.1};
  IntegrationParams ip;
  ip.truncation_m = 0.04;
  ip.carve_min_frames = 2;
  auto next = uniform01(777);
  std::vector<Frame> frames;
  for (int k = 0; k < 4; ++k) {
    Frame f = plane_frame(1.2f, 160, 120, 2, k != 1);
    f.K = {90.0, 90.0, 79.5, 59.5, 160, 120};
    for (int v = 0; v < f.height; ++v)
      for (int u = 0; u < f.width; ++u) {
        float& d = f.depth_m[std::size_t(v) * f.width + u];
        d += 0.05f * (next() - 0.5f);
        if (u >= 20 + 10 * k && u < 40 + 10 * k && v >= 30 && v < 50) d = 0.0f;  // a hole
      }
    const double a = -0.3 + 0.2 * k;
    f.T_world_camera.R.m[0][0] = std::cos(a);
    f.T_world_camera.R.m[0][2] = std::sin(a);
    f.T_world_camera.R.m[2][0] = -std::sin(a);
    f.T_world_camera.R.m[2][2] = std::cos(a);
    f.T_world_camera.t = {0.05 * k - 0.1, 0.0, -0.2 + 0.1 * k};
    frames.push_back(f);
  }
  auto integ = make_cpu_integrator(g, ip);
  const core::IntegrateParamsF pf = core_params(ip);
  const core::BlockGridF bg = block_grid(g);
  std::vector<std::uint8_t> want(g.block_count(), 0), count(g.block_count(), 0);
  std::vector<float> pyramid;
  std::size_t changed = 0;
  for (const Frame& f : frames) {
    integ->integrate(f);
    const core::DepthPyramidView pyr = build_depth_pyramid(f, pf, pyramid);
    const core::CameraF cam = camera_of(f);
    for (int bz = 0; bz < g.bz(); ++bz)
      for (int by = 0; by < g.by(); ++by)
        for (int bx = 0; bx < g.bx(); ++bx) {
          const std::size_t b = std::size_t(bx) + std::size_t(g.bx()) * (std::size_t(by) + std::size_t(g.by()) * bz);
          if (!want[b] && core::block_seen_empty(bg, cam, pyr, pf, bx, by, bz)) {
            want[b] = core::count_empty_view(count[b], pf);
            changed += want[b];
          }
        }
    EXPECT_EQ(integ->volume().free_blocks(), want);
  }
  std::printf("[ carving  ] %zu of %zu blocks carved\n", changed, g.block_count());
  EXPECT_GT(changed, 50u);
  EXPECT_LT(changed, g.block_count());
}
