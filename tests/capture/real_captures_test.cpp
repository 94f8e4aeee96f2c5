// The readers on the real captures in ../shared/data/captures (skipped visibly when absent).
// Each capture is streamed completely; every frame is checked for invariants (sizes, finite
// rigid poses, plausible depth), and the pose convention is checked geometrically: depth seen
// in one frame, moved through both poses, must land on the depth seen in a later frame. The
// same check with the camera axes deliberately flipped (GL instead of CV) must do clearly worse,
// so the test could tell a wrong convention apart.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <deque>
#include <fstream>
#include <sstream>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;

struct Expect {
  double min_depth_m, max_depth_m;        // every valid pixel
  double min_median_m, max_median_m;      // median over frames of each frame's median depth
  double min_valid_fraction;
  int pair_gap;                  // frames between the two views of the reprojection check
  double max_median_residual_m;  // for the correct convention
};

Rigid3d flip_axes(const Rigid3d& T) {
  Rigid3d out = T;
  for (int r = 0; r < 3; ++r) {
    out.R.m[r][1] = -T.R.m[r][1];
    out.R.m[r][2] = -T.R.m[r][2];
  }
  return out;
}

bool rigid(const Mat3d& R) {
  Mat3d RtR = transpose(R) * R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      if (std::abs(RtR.m[r][c] - (r == c ? 1.0 : 0.0)) > 1e-3) return false;
  const auto& m = R.m;
  double det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
               m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
  return det > 0;
}

Vec3d back_project(const Frame& f, double u, double v, double d) {
  return {(u - f.K.cx) / f.K.fx * d, (v - f.K.cy) / f.K.fy * d, d};
}

/// Residuals |depth_b(project(p)) - z_b(p)| for a grid of pixels of `a`, with poses Ta, Tb.
void reprojection_residuals(const Frame& a, const Rigid3d& Ta, const Frame& b, const Rigid3d& Tb,
                            std::vector<double>& out) {
  const Rigid3d Tb_inv = Tb.inverse();
  const int step = std::max(1, a.width / 32);
  for (int v = 0; v < a.height; v += step)
    for (int u = 0; u < a.width; u += step) {
      const float d = a.depth_m[std::size_t(v) * a.width + u];
      if (!(d > 0)) continue;
      Vec3d pb = Tb_inv * (Ta * back_project(a, u, v, d));
      if (pb.z <= 0.05) continue;
      const int ub = int(std::lround(b.K.fx * pb.x / pb.z + b.K.cx));
      const int vb = int(std::lround(b.K.fy * pb.y / pb.z + b.K.cy));
      if (ub < 0 || vb < 0 || ub >= b.width || vb >= b.height) continue;
      const float db = b.depth_m[std::size_t(vb) * b.width + ub];
      if (!(db > 0)) continue;
      out.push_back(std::abs(double(db) - pb.z));
    }
}

double median(std::vector<double> v) {
  if (v.empty()) return INFINITY;
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(v.size() / 2), v.end());
  return v[v.size() / 2];
}

/// Streams the whole capture, checking invariants; fills the frames' names.
void check_all_frames(CaptureSource& src, const Expect& e, std::vector<std::string>& names) {
  const CaptureInfo& info = src.info();
  names.clear();
  std::deque<Frame> window;  // the last pair_gap + 1 frames
  std::vector<double> residual_cv, residual_flipped;
  std::vector<double> centre_distance;
  Frame f;
  std::size_t valid = 0, total = 0;
  std::vector<double> frame_medians, scratch;
  bool have_prev_centre = false;
  Vec3d prev_centre;
  while (src.next(f)) {
    names.push_back(f.name);
    SCOPED_TRACE(f.name);
    ASSERT_EQ(f.width, info.depth_width);
    ASSERT_EQ(f.height, info.depth_height);
    ASSERT_EQ(f.depth_m.size(), std::size_t(f.width) * f.height);
    ASSERT_EQ(f.K.width, f.width);
    ASSERT_EQ(f.K.height, f.height);
    if (info.has_confidence) {
      ASSERT_EQ(f.confidence.size(), f.depth_m.size());
      for (auto c : f.confidence) ASSERT_LE(c, 2);
    }
    const Rigid3d& T = f.T_world_camera;
    for (int r = 0; r < 3; ++r) {
      ASSERT_TRUE(std::isfinite(T.t[r]));
      for (int c = 0; c < 3; ++c) ASSERT_TRUE(std::isfinite(T.R.m[r][c]));
    }
    ASSERT_TRUE(rigid(T.R));
    std::size_t frame_valid = 0;
    for (float d : f.depth_m) {
      ASSERT_TRUE(std::isfinite(d));
      if (d == 0) continue;
      ASSERT_GE(d, e.min_depth_m);
      ASSERT_LE(d, e.max_depth_m);
      ++frame_valid;
    }
    valid += frame_valid;
    scratch.clear();
    for (float d : f.depth_m)
      if (d > 0) scratch.push_back(d);
    frame_medians.push_back(median(scratch));
    total += f.depth_m.size();
    // Centre pixel of consecutive frames: nearby world points.
    const int cu = f.width / 2, cv = f.height / 2;
    const float dc = f.depth_m[std::size_t(cv) * f.width + cu];
    if (dc > 0) {
      Vec3d p = T * back_project(f, cu, cv, dc);
      if (have_prev_centre) centre_distance.push_back(norm(p - prev_centre));
      prev_centre = p;
      have_prev_centre = true;
    } else {
      have_prev_centre = false;
    }
    window.push_back(f);
    if (int(window.size()) > e.pair_gap + 1) window.pop_front();
    if (int(window.size()) == e.pair_gap + 1 && names.size() % std::size_t(e.pair_gap) == 0) {
      const Frame& a = window.front();
      const Frame& b = window.back();
      reprojection_residuals(a, a.T_world_camera, b, b.T_world_camera, residual_cv);
      reprojection_residuals(a, flip_axes(a.T_world_camera), b, flip_axes(b.T_world_camera), residual_flipped);
    }
  }
  EXPECT_GE(double(valid) / double(total), e.min_valid_fraction);
  const double median_depth = median(frame_medians);
  EXPECT_GE(median_depth, e.min_median_m);
  EXPECT_LE(median_depth, e.max_median_m);
  EXPECT_FALSE(centre_distance.empty());
  EXPECT_LT(median(centre_distance), 0.05) << "consecutive centre pixels land far apart";
  const double m_cv = median(residual_cv), m_flip = median(residual_flipped);
  EXPECT_GT(residual_cv.size(), 100u);
  EXPECT_LT(m_cv, e.max_median_residual_m) << "reprojected depth disagrees: pose convention wrong?";
  EXPECT_GT(m_flip, 2 * m_cv) << "the check cannot tell CV from GL axes on this capture";
  std::cout << "  [" << info.layout << "] " << names.size() << " frames, valid depth "
            << 100.0 * double(valid) / double(total) << "%, median depth " << median_depth
            << " m, median centre step " << median(centre_distance)
            << " m, median reprojection residual " << m_cv << " m (flipped axes: " << m_flip << " m, "
            << residual_cv.size() << " samples)\n";
}

/// Leading exactly-zero-translation run of odometry.csv, recomputed here independently
/// (0 when the run is shorter than 2 or its rotation never changes).
std::size_t leading_zero_translation_run(const std::filesystem::path& odometry) {
  std::ifstream in(odometry);
  std::string line;
  std::getline(in, line);  // header
  std::size_t run = 0;
  std::vector<double> first_q;
  bool rotation_changes = false;
  while (std::getline(in, line)) {
    std::stringstream ss(line);
    std::string tok;
    std::vector<double> v;
    while (std::getline(ss, tok, ',')) v.push_back(std::stod(tok));
    if (v.size() < 9 || v[2] != 0 || v[3] != 0 || v[4] != 0) break;
    std::vector<double> q(v.begin() + 5, v.begin() + 9);
    if (first_q.empty()) first_q = q;
    else if (q != first_q) rotation_changes = true;
    ++run;
  }
  return (run >= 2 && rotation_changes) ? run : 0;
}

TEST(RealCaptures, StrayRoom942) {
  SF_REQUIRE_SHARED(root, "captures/stray-room-942");
  auto src = open_capture(root);
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "stray");
  EXPECT_EQ(info.frames_listed, 942u);
  EXPECT_TRUE(info.has_confidence);
  EXPECT_EQ(info.depth_width, 256);
  EXPECT_EQ(info.depth_height, 192);
  ASSERT_TRUE(info.world_up.has_value());
  EXPECT_EQ(info.world_up->y, 1.0);
  // The tracking-not-started run, recomputed from the file itself (see the report: the copy
  // of this capture in shared data has no zero-translation rows, so the run may be empty).
  const std::size_t run = leading_zero_translation_run(root / "odometry.csv");
  const std::size_t skipped_tns =
      info.skipped.count(SkipReason::tracking_not_started) ? info.skipped.at(SkipReason::tracking_not_started) : 0;
  EXPECT_EQ(skipped_tns, run);
  EXPECT_EQ(info.frames_usable, 942u - run);
  std::cout << "  stray-room-942: leading zero-translation run in odometry.csv = " << run << " frames\n";

  Frame f;
  ASSERT_TRUE(src->next(f));
  // camera_matrix.csv: fx = fy = 1352.0168, cx = 962.04865, cy = 722.88153 at 1920x1440.
  EXPECT_NEAR(f.K.fx, 1352.0168 * 256 / 1920, 1e-6);
  EXPECT_NEAR(f.K.fy, 1352.0168 * 192 / 1440, 1e-6);
  EXPECT_NEAR(f.K.cx, 962.04865 * 256 / 1920, 1e-6);
  EXPECT_NEAR(f.K.cy, 722.88153 * 192 / 1440, 1e-6);
  EXPECT_EQ(f.name, run == 0 ? "000000" : sftest::pad6(long(run)));
  src->rewind();
  std::vector<std::string> names;
  check_all_frames(*src, {0.1, 10.0, 0.5, 5.0, 0.5, 10, 0.05}, names);
  EXPECT_EQ(names.size(), info.frames_usable);
}

TEST(RealCaptures, Record3dDoorHandle) {
  SF_REQUIRE_SHARED(root, "captures/record3d-door-handle");
  auto src = open_capture(root);
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "record3d");
  EXPECT_EQ(info.frames_listed, 341u);
  EXPECT_EQ(info.frames_usable, 341u);
  EXPECT_FALSE(info.has_confidence);
  EXPECT_FALSE(info.world_up.has_value());
  EXPECT_EQ(info.depth_width, 192);  // portrait
  EXPECT_EQ(info.depth_height, 256);
  Frame f;
  ASSERT_TRUE(src->next(f));
  // metadata.json: K column-major at 1440x1920: fx = fy = 1404.3, cx = 724.6, cy = 963.8.
  EXPECT_NEAR(f.K.fx, 1404.3 * 192 / 1440, 0.01);
  EXPECT_NEAR(f.K.fy, 1404.3 * 256 / 1920, 0.01);
  EXPECT_NEAR(f.K.cx, 724.6 * 192 / 1440, 0.01);
  EXPECT_NEAR(f.K.cy, 963.8 * 256 / 1920, 0.01);
  EXPECT_TRUE(f.confidence.empty());
  src->rewind();
  std::vector<std::string> names;
  // Door handle at about 25 cm; a few LiDAR pixels see the room behind (up to ~5 m).
  check_all_frames(*src, {0.05, 6.5, 0.15, 0.6, 0.5, 10, 0.02}, names);
  ASSERT_EQ(names.size(), 341u);
  for (const char* gone : {"60", "234", "262", "302"})
    EXPECT_EQ(std::count(names.begin(), names.end(), gone), 0) << gone;
  EXPECT_EQ(names.front(), "0");
  EXPECT_EQ(names.back(), "344");
}

TEST(RealCaptures, SevenScenes200) {
  SF_REQUIRE_SHARED(root, "captures/7scenes-200");
  auto src = open_capture(root);
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "7scenes");
  EXPECT_EQ(info.frames_listed, 200u);
  EXPECT_EQ(info.frames_usable, 200u);
  EXPECT_EQ(info.depth_width, 640);
  EXPECT_EQ(info.depth_height, 480);
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.K.fx, 585.0);
  EXPECT_EQ(f.K.fy, 585.0);
  EXPECT_EQ(f.K.cx, 320.0);
  EXPECT_EQ(f.K.cy, 240.0);
  EXPECT_EQ(f.name, "frame-000000");
  src->rewind();
  std::vector<std::string> names;
  check_all_frames(*src, {0.2, 10.0, 0.5, 4.0, 0.5, 10, 0.05}, names);
  EXPECT_EQ(names.size(), 200u);
}

TEST(RealCaptures, ThreeDMatch5) {
  SF_REQUIRE_SHARED(root, "captures/3dmatch-5");
  auto src = open_capture(root);
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "7scenes");
  EXPECT_EQ(info.frames_listed, 5u);
  EXPECT_EQ(info.frames_usable, 5u);
  EXPECT_EQ(info.depth_width, 640);
  EXPECT_EQ(info.depth_height, 480);
  Frame f;
  std::vector<Frame> frames;
  while (src->next(f)) frames.push_back(f);
  ASSERT_EQ(frames.size(), 5u);
  const char* names[] = {"seq-01/frame-000000", "seq-01/frame-000001", "seq-01/frame-000002", "seq-01/frame-000116",
                         "seq-01/frame-000422"};
  for (int i = 0; i < 5; ++i) {
    EXPECT_EQ(frames[std::size_t(i)].name, names[i]);
    EXPECT_NEAR(frames[std::size_t(i)].K.fx, 570.342205, 1e-9);
    EXPECT_TRUE(rigid(frames[std::size_t(i)].T_world_camera.R));
  }
  // Consecutive ids 0 -> 1 -> 2: reprojected depth agrees, centre pixels land close.
  for (int i = 0; i < 2; ++i) {
    const Frame& a = frames[std::size_t(i)];
    const Frame& b = frames[std::size_t(i + 1)];
    std::vector<double> r;
    reprojection_residuals(a, a.T_world_camera, b, b.T_world_camera, r);
    EXPECT_GT(r.size(), 100u);
    EXPECT_LT(median(r), 0.05);
    const int cu = a.width / 2, cv = a.height / 2;
    const float da = a.depth_m[std::size_t(cv) * a.width + cu], db = b.depth_m[std::size_t(cv) * b.width + cu];
    if (da > 0 && db > 0) {
      Vec3d pa = a.T_world_camera * back_project(a, cu, cv, da);
      Vec3d pb = b.T_world_camera * back_project(b, cu, cv, db);
      EXPECT_LT(norm(pa - pb), 0.1);
    }
  }
}

}  // namespace
