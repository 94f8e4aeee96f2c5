// Redwood / Open3D RGB-D folders: depth/*.png + trajectory.log (+ camera JSON), on synthetic
// fixtures and on the real redwood-5 folder when ../shared/data is present.
#include <gtest/gtest.h>

#include <cmath>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;

constexpr int kW = 8, kH = 6;

std::string pad5(long long id) {
  std::string s = std::to_string(id);
  return std::string(s.size() < 5 ? 5 - s.size() : 0, '0') + s;
}

// A rotation about z by `a` and a translation, as a Redwood entry "id id n" + 4 rows.
std::string entry(long long id, double a, double tx, double ty, double tz, const char* bottom = "0 0 0 1") {
  const double c = std::cos(a), s = std::sin(a);
  char b[512];
  std::snprintf(b, sizeof b, "%lld %lld %lld\n%.17g %.17g 0 %.17g\n%.17g %.17g 0 %.17g\n0 0 1 %.17g\n%s\n", id, id,
                id + 1, c, -s, tx, s, c, ty, tz, bottom);
  return b;
}

void write_depth(const std::filesystem::path& root, long long id) {
  sftest::write_bytes(root / "depth" / (pad5(id) + ".png"), sftest::png_u16(kW, kH, sftest::depth_mm(kW, kH, id)));
}

const char* kCameraJson =
    "{\"width\": 8, \"height\": 6, \"intrinsic_matrix\": [7.0, 0, 0, 0, 6.5, 0, 3.5, 2.5, 1]}";

TEST(Redwood, ReadsDepthTrajectoryAndCameraJson) {
  sftest::TempDir dir("sf-rw");
  std::string log;
  for (long long id : {0, 1, 2}) {
    write_depth(dir.path(), id);
    log += entry(id, 0.1 * double(id), 0.1 * double(id), -0.2, 1.5);
  }
  sftest::write_text(dir / "trajectory.log", log);
  sftest::write_text(dir / "odometry.log", "not a trajectory\n");  // ignored: trajectory.log wins
  sftest::write_text(dir / "camera.json", kCameraJson);
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().layout, "redwood");
  EXPECT_EQ(src->info().frames_usable, 3u);
  EXPECT_FALSE(src->info().world_up.has_value());
  Frame f;
  for (long long id : {0, 1, 2}) {
    ASSERT_TRUE(src->next(f));
    EXPECT_EQ(f.name, pad5(id));
    EXPECT_EQ(f.K.fx, 7.0);
    EXPECT_EQ(f.K.fy, 6.5);
    EXPECT_EQ(f.K.cx, 3.5);
    EXPECT_EQ(f.K.cy, 2.5);
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.x, 0.1 * double(id));
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.z, 1.5);
    EXPECT_NEAR(f.T_world_camera.R.m[1][0], std::sin(0.1 * double(id)), 1e-12);
    const auto mm = sftest::depth_mm(kW, kH, id);
    EXPECT_EQ(f.depth_m[0], 0.0f);
    for (std::size_t k = 1; k < mm.size(); ++k) EXPECT_FLOAT_EQ(f.depth_m[k], mm[k] / 1000.0f);
  }
  EXPECT_FALSE(src->next(f));
}

TEST(Redwood, PrimeSenseDefaultsRescaledAndMissingPosesSkipped) {
  sftest::TempDir dir("sf-rw");
  for (long long id : {0, 1, 2}) write_depth(dir.path(), id);
  // No camera JSON: PrimeSense defaults at 640x480, rescaled to the 8x6 depth. Frame 1 has no
  // entry; frame 2's matrix is not rigid.
  sftest::write_text(dir / "scene.log", entry(0, 0, 0, 0, 0) + entry(2, 0, 0, 0, 0, "0 0 0.5 1"));
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 1u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::missing_pose), 1u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_rigid_rotation), 1u);
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_DOUBLE_EQ(f.K.fx, 525.0 * kW / 640);
  EXPECT_DOUBLE_EQ(f.K.fy, 525.0 * kH / 480);
  EXPECT_DOUBLE_EQ(f.K.cx, 319.5 * kW / 640);
}

TEST(Redwood, MalformedFilesAreCleanErrorsNamingTheFile) {
  struct Case {
    const char* log;
    const char* needle;
  };
  const Case cases[] = {
      {"0 0\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "3 integers"},
      {"0 0 1\n1 0 0 0\n0 1 0 0\n", "truncated"},
      {"0 0 1\n1 0 0 0\n0 1 0 x\n0 0 1 0\n0 0 0 1\n", "cannot parse"},
      {"-3 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "non-negative integer"},
      {"0 0 1\n1 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "4 numbers"},
      {"0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", "appears twice"},
  };
  for (const Case& c : cases) {
    SCOPED_TRACE(c.log);
    sftest::TempDir dir("sf-rw");
    write_depth(dir.path(), 0);
    sftest::write_text(dir / "trajectory.log", c.log);
    expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {"trajectory.log", c.needle});
  }
  for (const char* json : {"{\"intrinsic_matrix\": [1, 2]}", "{\"intrinsic_matrix\": \"x\"}", "[1, {]",
                           "{\"width\": -4, \"intrinsic_matrix\": [7.0, 0, 0, 0, 6.5, 0, 3.5, 2.5, 1]}"}) {
    SCOPED_TRACE(json);
    sftest::TempDir dir("sf-rw");
    write_depth(dir.path(), 0);
    sftest::write_text(dir / "trajectory.log", entry(0, 0, 0, 0, 0));
    sftest::write_text(dir / "cam.json", std::string(json) + " intrinsic_matrix");
    expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {"cam.json"});
  }
  // NaN in a pose: the frame is skipped and counted, not integrated.
  sftest::TempDir dir("sf-rw");
  write_depth(dir.path(), 0);
  write_depth(dir.path(), 1);
  sftest::write_text(dir / "trajectory.log", entry(0, 0, 0, 0, 0) + entry(1, 0, NAN, 0, 0));
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 1u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_finite_pose), 1u);
}

TEST(RealCaptures, Redwood5) {
  SF_REQUIRE_SHARED(root, "captures/redwood-5");
  auto src = open_capture(root);
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "redwood");
  EXPECT_EQ(info.frames_listed, 5u);
  EXPECT_EQ(info.frames_usable, 5u);
  EXPECT_EQ(info.depth_width, 640);
  EXPECT_EQ(info.depth_height, 480);
  Frame f;
  ASSERT_TRUE(src->next(f));
  // camera_primesense.json: fx = fy = 525, cx = 319.5, cy = 239.5 at 640x480.
  EXPECT_DOUBLE_EQ(f.K.fx, 525.0);
  EXPECT_DOUBLE_EQ(f.K.cy, 239.5);
  // trajectory.log, entry 0: translation (-0.3106, 0.5730, 2.1265).
  EXPECT_NEAR(f.T_world_camera.t.x, -0.31057997014702826, 1e-12);
  EXPECT_NEAR(f.T_world_camera.t.z, 2.1264800183565487, 1e-12);
  std::size_t valid = 0;
  for (float d : f.depth_m) valid += d > 0;
  EXPECT_GT(valid, f.depth_m.size() / 2);  // a living room: most pixels have a reading
}

}  // namespace
