// Frame-to-model processing (src/refine): the TSDF sampler against its own slow path and an
// analytic field, outlier rejection on a wall with see-through and floating depths, the
// depth-edge filter against a brute-force oracle, and pose refinement on a corner of three
// walls (every degree of freedom constrained) from a perturbed start.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "refine/refine.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/geometry.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/volume.hpp"

namespace {
using namespace scanforge;
using refine::Sample;
using refine::TsdfSampler;

constexpr double kVoxel = 0.004, kMu = 0.016;

/// A volume over `box` whose voxels hold clamp(sdf / mu, -1, 1) and weight(p).
TsdfVolume analytic_volume(const Box3d& box, const std::function<double(Vec3d)>& sdf,
                           const std::function<float(Vec3d)>& weight) {
  TsdfVolume v(geometry_for_box(box, kVoxel, std::size_t(1) << 30));
  const VolumeGeometry& g = v.geometry();
  for (int z = 0; z < g.nz; ++z)
    for (int y = 0; y < g.ny; ++y)
      for (int x = 0; x < g.nx; ++x) {
        const Vec3d p = g.origin_m + Vec3d{x * kVoxel, y * kVoxel, z * kVoxel};
        Voxel& vx = v.at(x, y, z);
        vx.tsdf = float(std::clamp(sdf(p) / kMu, -1.0, 1.0));
        vx.weight = weight(p);
      }
  v.mark_all_touched();
  return v;
}

/// A 64 x 48 camera with a 56-degree horizontal field of view.
Frame blank_frame(const Rigid3d& T_world_camera) {
  Frame f;
  f.width = 64;
  f.height = 48;
  f.K = {60, 60, 31.5, 23.5, 64, 48};
  f.T_world_camera = T_world_camera;
  f.depth_m.assign(std::size_t(f.width) * f.height, 0.0f);
  return f;
}

Vec3d ray_dir(const Frame& f, int u, int v) {
  return f.T_world_camera.R * Vec3d{(u - f.K.cx) / f.K.fx, (v - f.K.cy) / f.K.fy, 1.0};
}

bool same(const Sample& a, const Sample& b) {
  return a.valid == b.valid && a.weight == b.weight && (a.tsdf == b.tsdf || (std::isnan(a.tsdf) && std::isnan(b.tsdf)));
}

TEST(TsdfSampler, ConfidentAtIsAtWhereTheCellIsConfidentAndWeightZeroElsewhere) {
  // Random voxels, weights around the threshold (some exactly on it, some NaN), sampled at
  // random points inside and outside the volume, on voxel centres and on the last cells.
  TsdfVolume v(geometry_for_box({{0, 0, 0}, {0.27, 0.19, 0.13}}, kVoxel, std::size_t(1) << 30));
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> tsdf(-1, 1);
  std::uniform_int_distribution<int> pick(0, 9);
  for (std::size_t i = 0; i < v.size(); ++i) {
    const int k = pick(rng);
    v.data()[i] = {tsdf(rng), k == 0 ? std::numeric_limits<float>::quiet_NaN() : k < 3 ? 3.0f : k < 5 ? 2.5f : 8.0f};
  }
  const TsdfSampler model(v, kMu, 3.0f);
  const VolumeGeometry& g = v.geometry();
  std::uniform_real_distribution<double> ux(-0.01, g.nx * kVoxel + 0.01), uy(-0.01, g.ny * kVoxel + 0.01),
      uz(-0.01, g.nz * kVoxel + 0.01);
  std::vector<Vec3d> points;
  for (int i = 0; i < 200000; ++i) points.push_back(g.origin_m + Vec3d{ux(rng), uy(rng), uz(rng)});
  for (int z = 0; z < g.nz; z += 7)
    for (int y = 0; y < g.ny; y += 5)
      for (int x = 0; x < g.nx; ++x) points.push_back(g.origin_m + Vec3d{x * kVoxel, y * kVoxel, z * kVoxel});
  std::size_t confident = 0, not_confident = 0;
  for (const Vec3d& p : points) {
    const Sample slow = model.at(p), fast = model.confident_at(p);
    if (slow.weight >= 3.0f) {
      ++confident;
      EXPECT_TRUE(same(slow, fast)) << p.x << " " << p.y << " " << p.z;
    } else {
      ++not_confident;
      EXPECT_FALSE(fast.valid);
      EXPECT_EQ(fast.weight, 0.0f) << p.x << " " << p.y << " " << p.z << " (at() weight " << slow.weight << ")";
    }
  }
  EXPECT_GT(confident, 1000u);  // both cases really occur
  EXPECT_GT(not_confident, 1000u);
}

TEST(TsdfSampler, TrilinearOfALinearFieldIsExactAndItsGradientTheNormal) {
  const Vec3d n = normalized(Vec3d{0.3, -0.5, 0.8});
  auto plane = [&](Vec3d p) { return dot(p - Vec3d{0.05, 0.05, 0.05}, n); };
  const TsdfVolume v = analytic_volume({{0, 0, 0}, {0.1, 0.1, 0.1}}, plane, [](Vec3d) { return 5.0f; });
  const TsdfSampler model(v, kMu, 3.0f);
  std::mt19937 rng(2);
  std::uniform_real_distribution<double> u(0.01, 0.09);
  int checked = 0;
  for (int i = 0; i < 2000; ++i) {
    const Vec3d p{u(rng), u(rng), u(rng)};
    // Only where every corner of the cell is inside the band (unclamped): there it is linear.
    if (std::abs(plane(p)) > kMu - 2 * kVoxel) continue;
    Vec3d grad;
    const Sample s = model.at(p, grad);
    ASSERT_TRUE(s.valid);
    EXPECT_NEAR(s.tsdf * kMu, plane(p), 1e-6);
    EXPECT_NEAR(grad.x, n.x, 1e-4);
    EXPECT_NEAR(grad.y, n.y, 1e-4);
    EXPECT_NEAR(grad.z, n.z, 1e-4);
    ++checked;
  }
  EXPECT_GT(checked, 100);
}

// A wall at z = 0.4 in front of a camera at the origin looking down +z; the model has seen the
// part with x <= 0.05 (weight 10) and nothing of the rest.
constexpr double kWall = 0.4, kSeenUpToX = 0.05;

struct WallScene {
  TsdfVolume volume = analytic_volume(
      {{-0.1, -0.1, 0.2}, {0.1, 0.1, 0.5}}, [](Vec3d p) { return kWall - p.z; },
      [](Vec3d p) { return p.x <= kSeenUpToX ? 10.0f : 0.0f; });
  IntegrationParams ip;
  WallScene() { ip.truncation_m = kMu; }
};

enum class Kind { inlier, see_through, floater };

TEST(RejectOutliers, DropsSeeThroughAndFloatingDepthsWhereTheModelKnowsAndKeepsTheRest) {
  const WallScene scene;
  const TsdfSampler model(scene.volume, kMu, 3.0f);
  Frame f = blank_frame(Rigid3d::identity());
  std::mt19937 rng(9);
  std::uniform_real_distribution<double> noise(-0.001, 0.001);
  std::vector<Kind> kind(f.depth_m.size());
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const std::size_t i = std::size_t(v) * f.width + u;
      const int k = (u * 7 + v * 13) % 10;
      kind[i] = k == 0 ? Kind::see_through : k == 1 ? Kind::floater : Kind::inlier;
      f.depth_m[i] = float(kind[i] == Kind::see_through ? kWall + 0.07
                           : kind[i] == Kind::floater   ? kWall - 0.1
                                                        : kWall + noise(rng));
    }
  const Frame original = f;
  std::vector<float> carve;
  const refine::OutlierStats st = refine::reject_outliers(model, f, scene.ip, {}, &carve);
  std::size_t judged_region = 0, unseen_region = 0;
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const std::size_t i = std::size_t(v) * f.width + u;
      const Vec3d d = ray_dir(f, u, v);
      // Judged: where the ray meets the wall and the measured point both lie in the seen part;
      // not: the ray enters the model's box (z = 0.2) already beyond it.
      auto in_seen = [](Vec3d p) {
        return std::abs(p.x) < 0.1 - kVoxel && std::abs(p.y) < 0.1 - kVoxel && p.x < kSeenUpToX - 2 * kVoxel;
      };
      const bool seen = in_seen(d * kWall) && in_seen(d * double(original.depth_m[i]));
      const bool unseen = d.x * 0.2 > kSeenUpToX + 2 * kVoxel;
      if (seen) {
        ++judged_region;
        if (kind[i] == Kind::inlier) {
          EXPECT_EQ(f.depth_m[i], original.depth_m[i]) << "inlier rejected at " << u << "," << v;
        } else {
          EXPECT_EQ(f.depth_m[i], 0.0f) << "outlier kept at " << u << "," << v;
        }
        // A see-through depth carves only up to the wall: the model's depth along its ray.
        if (kind[i] == Kind::see_through) EXPECT_NEAR(carve[i], kWall, 0.002) << u << "," << v;
        else EXPECT_EQ(carve[i], original.depth_m[i]);
      } else if (unseen) {
        ++unseen_region;
        EXPECT_EQ(f.depth_m[i], original.depth_m[i]) << "kept where the model knows nothing: " << u << "," << v;
      }
    }
  EXPECT_GT(judged_region, 500u);
  EXPECT_GT(unseen_region, 300u);
  EXPECT_GE(st.judged, judged_region);
  EXPECT_LE(st.threshold_m, kMu);
  EXPECT_NEAR(st.offset_m, 0.0, 0.001);  // the inliers' median residual: the wall is where they say
}

TEST(RejectOutliers, TheCellBitsGiveTheSameAnswerAsReadingEveryVoxel) {
  // The model built with the rejection's own threshold answers unconfident cells from bits; one
  // with a different threshold (no voxel weight lies between the two) reads every voxel.
  const WallScene scene;
  const TsdfSampler fast(scene.volume, kMu, 3.0f), slow(scene.volume, kMu, 2.999f);
  Frame a = blank_frame(Rigid3d{rotation_from_vector({0.05, -0.2, 0.02}), {0.01, 0.0, -0.02}});
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> depth(0.25, 0.5);
  for (float& d : a.depth_m) d = float(depth(rng));
  Frame b = a;
  std::vector<float> ca, cb;
  const refine::OutlierStats sa = refine::reject_outliers(fast, a, scene.ip, {}, &ca);
  const refine::OutlierStats sb = refine::reject_outliers(slow, b, scene.ip, {}, &cb);
  EXPECT_EQ(a.depth_m, b.depth_m);
  EXPECT_EQ(ca, cb);
  EXPECT_EQ(sa.judged, sb.judged);
  EXPECT_EQ(sa.rejected, sb.rejected);
  EXPECT_GT(sa.rejected, 0u);
  // The bits also let the march jump over blocks where no sample can end it (the confident
  // free space in front of the wall): fewer samples for the same answers.
  std::printf("march samples: %zu with the bits, %zu reading every voxel\n", sa.samples, sb.samples);
  EXPECT_LT(2 * sa.samples, sb.samples);
}

TEST(RejectOutliers, EachRayMarchesAsIfAlone) {
  // The rays are marched several at a time, interleaved step by step: each must take the
  // samples a march of its own would, whatever rays share its turn. Sample counts add up over
  // frames of one pixel each, and the whole frame's answers do not depend on the thread count
  // (which changes how the rows are split and so which rays march together).
  const WallScene scene;
  const TsdfSampler model(scene.volume, kMu, 3.0f);
  Frame a = blank_frame(Rigid3d{rotation_from_vector({-0.04, 0.15, 0.03}), {-0.01, 0.01, -0.01}});
  std::mt19937 rng(12);
  std::uniform_real_distribution<double> depth(0.2, 0.55);
  for (float& d : a.depth_m) d = float(depth(rng));
  std::size_t alone = 0;
  for (std::size_t i = 0; i < a.depth_m.size(); ++i) {
    Frame one = blank_frame(a.T_world_camera);
    one.depth_m[i] = a.depth_m[i];
    alone += refine::reject_outliers(model, one, scene.ip).samples;
  }
  auto run = [&](int threads, Frame& f, std::vector<float>& carve) {
    tbb::task_arena arena(threads);
    refine::OutlierStats st;
    arena.execute([&] { st = refine::reject_outliers(model, f, scene.ip, {}, &carve); });
    return st;
  };
  Frame b = a, c = a;
  std::vector<float> cb, cc;
  const refine::OutlierStats sb = run(1, b, cb), sc = run(3, c, cc);
  EXPECT_EQ(sb.samples, alone);
  EXPECT_EQ(sc.samples, alone);
  EXPECT_GT(sb.rejected, 0u);
  EXPECT_EQ(b.depth_m, c.depth_m);
  EXPECT_EQ(cb, cc);
  EXPECT_EQ(sb.judged, sc.judged);
  EXPECT_EQ(sb.rejected, sc.rejected);
  EXPECT_EQ(sb.threshold_m, sc.threshold_m);
}

TEST(DropDepthEdges, DropsWhatLiesWithinTheRadiusOfADiscontinuity) {
  Frame f = blank_frame(Rigid3d::identity());
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) f.depth_m[std::size_t(v) * f.width + u] = u < 30 ? 0.5f : 1.0f;
  f.depth_m[10 * f.width + 8] = 0.0f;                 // a hole
  f.depth_m[40 * f.width + 50] = 1.015f;               // a step below 2 cm + 2 %: not an edge
  const Frame before = f;
  auto valid = [&](int u, int v) { return before.depth_m[std::size_t(v) * f.width + u] > 0; };
  auto edge = [&](int u, int v) {
    if (!valid(u, v)) return false;
    const float z = before.depth_m[std::size_t(v) * f.width + u];
    const int du[4] = {-1, 1, 0, 0}, dv[4] = {0, 0, -1, 1};
    for (int k = 0; k < 4; ++k) {
      const int x = u + du[k], y = v + dv[k];
      if (x < 0 || y < 0 || x >= f.width || y >= f.height) continue;
      const float w = before.depth_m[std::size_t(y) * f.width + x];
      if (!(w > 0) || std::abs(w - z) > 0.02f + 0.02f * std::min(w, z)) return true;
    }
    return false;
  };
  for (int radius : {1, 2}) {
    f = before;
    const std::size_t dropped = refine::drop_depth_edges(f, radius);
    std::size_t expected = 0;
    for (int v = 0; v < f.height; ++v)
      for (int u = 0; u < f.width; ++u) {
        bool near = false;  // brute force: any edge pixel within the Chebyshev radius
        for (int y = std::max(0, v - radius); y <= std::min(f.height - 1, v + radius) && !near; ++y)
          for (int x = std::max(0, u - radius); x <= std::min(f.width - 1, u + radius) && !near; ++x)
            near = edge(x, y);
        const bool drop = valid(u, v) && near;
        expected += drop;
        EXPECT_EQ(f.depth_m[std::size_t(v) * f.width + u], drop ? 0.0f : before.depth_m[std::size_t(v) * f.width + u])
            << "radius " << radius << " at " << u << "," << v;
      }
    EXPECT_EQ(dropped, expected) << radius;
    // Counted by hand: the step's 2 + 2 radius columns of 48 rows, and the hole's four
    // neighbours' squares less the hole itself (20 pixels at radius 1, 44 at radius 2).
    EXPECT_EQ(dropped, std::size_t(f.height * (2 + 2 * radius) + (radius == 1 ? 20 : 44))) << radius;
  }
  EXPECT_EQ(refine::drop_depth_edges(f, 0), 0u);
}

// A corner: walls x = 0.1 and z = 0.5 and a floor y = 0.1 (CV camera axes, y down), the free
// space the box x < 0.1, y < 0.1, z < 0.5 around a camera at the origin.
double corner_sdf(Vec3d p) {
  const double dx = p.x - 0.1, dy = p.y - 0.1, dz = p.z - 0.5;
  if (dx < 0 && dy < 0 && dz < 0) return std::min({-dx, -dy, -dz});
  return -std::sqrt(std::max(dx, 0.0) * std::max(dx, 0.0) + std::max(dy, 0.0) * std::max(dy, 0.0) +
                    std::max(dz, 0.0) * std::max(dz, 0.0));
}

Frame render_corner(const Rigid3d& T) {
  Frame f = blank_frame(T);
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const Vec3d d = ray_dir(f, u, v);
      double t = std::numeric_limits<double>::infinity();  // leaving the free box: the nearest wall
      const double planes[3] = {0.1, 0.1, 0.5};
      for (int a = 0; a < 3; ++a)
        if (d[a] > 1e-9) t = std::min(t, (planes[a] - T.t[a]) / d[a]);
      f.depth_m[std::size_t(v) * f.width + u] = float(t);  // dir has camera z = 1: t is the depth
    }
  return f;
}

TEST(RefinePose, AlignsAPerturbedPoseToACornerOfThreeWalls) {
  const TsdfVolume v = analytic_volume({{-0.15, -0.15, 0.25}, {0.2, 0.2, 0.6}}, corner_sdf,
                                       [](Vec3d) { return 10.0f; });
  const TsdfSampler model(v, kMu, 3.0f);
  IntegrationParams ip;
  ip.truncation_m = kMu;
  const Rigid3d truth{rotation_from_vector({0.03, -0.04, 0.01}), {0.005, -0.004, 0.01}};
  const Frame f = render_corner(truth);
  const Rigid3d delta{rotation_from_vector({0.006, -0.004, 0.008}), {0.003, -0.002, 0.004}};
  const Rigid3d start = delta * truth;
  const refine::PoseRefineResult r = refine::refine_pose(model, f, start, {0, 0, 0.4}, ip);
  ASSERT_TRUE(r.refined);
  const Rigid3d err = r.T_world_camera * truth.inverse();
  const Rigid3d err0 = start * truth.inverse();
  auto angle = [](const Mat3d& R) {
    return std::acos(std::clamp((R.m[0][0] + R.m[1][1] + R.m[2][2] - 1) / 2, -1.0, 1.0));
  };
  EXPECT_LT(norm(r.T_world_camera.t - truth.t), 0.0005) << "start was " << norm(start.t - truth.t) << " m off";
  EXPECT_LT(angle(err.R), 0.1 * 3.14159265358979 / 180) << "start was " << angle(err0.R) * 180 / 3.14159265 << " deg";
  EXPECT_LT(r.rms_m, 0.001);
  // At the true pose there is nothing to correct.
  const refine::PoseRefineResult r0 = refine::refine_pose(model, f, truth, {0, 0, 0.4}, ip);
  EXPECT_LT(norm(r0.T_world_camera.t - truth.t), 0.0003);
}

}  // namespace

namespace {

/// An integrator that only records the depth images it is given; its model is the wall.
class RecordingIntegrator final : public Integrator {
 public:
  RecordingIntegrator(const TsdfVolume& model, IntegrationParams ip, std::vector<std::vector<float>>* log)
      : model_(model), ip_(ip), log_(log) {}
  std::size_t integrate(const Frame& f) override {
    log_->push_back(f.depth_m);
    return 1;
  }
  std::size_t total_updates() override { return log_->size(); }
  const TsdfVolume& volume() override { return model_; }
  Device device() const override { return Device::cpu; }
  const IntegrationParams& params() const override { return ip_; }

 private:
  const TsdfVolume& model_;
  IntegrationParams ip_;
  std::vector<std::vector<float>>* log_;
};

/// Frames of the wall, every tenth pixel seeing 7 cm through it.
class WallFrames final : public CaptureSource {
 public:
  explicit WallFrames(std::size_t n) : n_(n) { info_.frames_listed = info_.frames_usable = n; }
  const CaptureInfo& info() const override { return info_; }
  bool next(Frame& out) override {
    if (i_ == n_) return false;
    out = blank_frame(Rigid3d::identity());
    out.index = i_++;
    for (std::size_t p = 0; p < out.depth_m.size(); ++p) out.depth_m[p] = float(p % 10 == 3 ? kWall + 0.07 : kWall);
    return true;
  }
  void rewind() override { i_ = 0; }

 private:
  CaptureInfo info_;
  std::size_t n_, i_ = 0;
};

std::size_t zeros(const std::vector<float>& d) { return std::size_t(std::count(d.begin(), d.end(), 0.0f)); }

TEST(FuseCapture, FirstPassFusesEveryDepthUnlessAskedToRejectThere) {
  const WallScene scene;
  for (bool first_pass : {false, true}) {
    std::vector<std::vector<float>> log[2];
    int made = 0;
    WallFrames src(4);
    FrameRefineOptions o;
    o.reject_outliers = true;
    o.reject_in_first_pass = first_pass;
    refine::FusionStats st;
    (void)refine::fuse_capture(
        src, o, scene.ip,
        [&] { return std::make_unique<RecordingIntegrator>(scene.volume, scene.ip, &log[std::min(made++, 1)]); },
        {}, {}, &st);
    ASSERT_EQ(made, 2);
    ASSERT_EQ(log[0].size(), 4u);
    ASSERT_EQ(log[1].size(), 4u);
    EXPECT_EQ(st.passes, 2);
    for (std::size_t k = 0; k < 4; ++k) {
      // Pass 2 judges every frame against the first pass's model (here the wall): the
      // see-through depths go, in the part of the frame that the model has seen.
      EXPECT_GT(zeros(log[1][k]), 50u) << k;
      // Pass 1 fuses every depth as read, unless asked to judge each frame after the first.
      if (first_pass && k > 0) EXPECT_EQ(zeros(log[0][k]), zeros(log[1][k])) << k;
      else EXPECT_EQ(zeros(log[0][k]), 0u) << "pass 1, frame " << k << (first_pass ? " (the first)" : "");
    }
    EXPECT_GT(st.rejected_share, 0.0);
  }
}

}  // namespace
