// 7-Scenes / 3DMatch frame folders on synthetic fixtures: flat and seq-*/ layouts, Kinect's two
// invalid depth codes, 4x4 pose parsing and validation, malformed text files.
#include <gtest/gtest.h>

#include <cmath>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;

constexpr int kW = 8, kH = 6;

std::string pose_text(double tx, double ty, double tz, double angle_z = 0) {
  const double c = std::cos(angle_z), s = std::sin(angle_z);
  char b[512];
  std::snprintf(b, sizeof b,
                "%.17g %.17g 0 %.17g\n%.17g %.17g 0 %.17g\n0 0 1 %.17g\n0 0 0 1\n", c, -s, tx, s, c, ty, tz);
  return b;
}

void write_frame(const std::filesystem::path& dir, long long id, bool with_pose = true) {
  auto mm = sftest::depth_mm(kW, kH, id);
  mm[1] = 65535;  // Kinect "no reading"
  const std::string stem = "frame-" + sftest::pad6(id);
  sftest::write_bytes(dir / (stem + ".depth.png"), sftest::png_u16(kW, kH, mm));
  sftest::write_text(dir / (stem + ".color.jpg"), "jpeg");
  if (with_pose) sftest::write_text(dir / (stem + ".pose.txt"), pose_text(0.1 * double(id), -0.2, 1.5, 0.1 * double(id)));
}

const char* kIntrinsics = "5.85e+02 0 4.0\n0 5.85e+02 3.0\n0 0 1\n";

TEST(SevenScenes, FlatFolderReadsDepthPosesAndIntrinsics) {
  sftest::TempDir dir("sf-7s");
  for (long long id : {0, 1, 2, 10}) write_frame(dir.path(), id);
  sftest::write_text(dir / "camera-intrinsics.txt", kIntrinsics);
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "7scenes");
  EXPECT_EQ(info.frames_listed, 4u);
  EXPECT_EQ(info.frames_usable, 4u);
  EXPECT_FALSE(info.has_confidence);
  EXPECT_FALSE(info.world_up.has_value());
  Frame f;
  const long long ids[] = {0, 1, 2, 10};  // numeric order
  for (long long id : ids) {
    ASSERT_TRUE(src->next(f));
    EXPECT_EQ(f.name, "frame-" + sftest::pad6(id));
    EXPECT_EQ(f.K.fx, 585.0);
    EXPECT_EQ(f.K.fy, 585.0);
    EXPECT_EQ(f.K.cx, 4.0);
    EXPECT_EQ(f.K.cy, 3.0);
    EXPECT_EQ(f.K.width, kW);
    auto mm = sftest::depth_mm(kW, kH, id);
    EXPECT_EQ(f.depth_m[0], 0.0f);
    EXPECT_EQ(f.depth_m[1], 0.0f);  // 65535
    for (std::size_t k = 2; k < mm.size(); ++k) EXPECT_FLOAT_EQ(f.depth_m[k], mm[k] / 1000.0f);
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.x, 0.1 * double(id));
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.y, -0.2);
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.z, 1.5);
    // Row-major 4x4: R[0][1] = -sin(angle).
    EXPECT_NEAR(f.T_world_camera.R.m[0][1], -std::sin(0.1 * double(id)), 1e-15);
    EXPECT_NEAR(f.T_world_camera.R.m[1][0], std::sin(0.1 * double(id)), 1e-15);
  }
  EXPECT_FALSE(src->next(f));
}

TEST(SevenScenes, ThreeDMatchSequencesWithTopLevelAndOwnIntrinsics) {
  sftest::TempDir dir("sf-3dm");
  sftest::write_text(dir / "camera-intrinsics.txt", kIntrinsics);
  for (long long id : {0, 1, 116}) write_frame(dir / "seq-01", id);
  for (long long id : {5, 3}) write_frame(dir / "seq-02", id);
  sftest::write_text(dir / "seq-02/camera-intrinsics.txt", "500 0 4\n0 501 3\n0 0 1\n");
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().layout, "7scenes");
  EXPECT_EQ(src->info().frames_listed, 5u);
  Frame f;
  std::vector<std::string> names;
  std::vector<double> fxs;
  while (src->next(f)) {
    names.push_back(f.name);
    fxs.push_back(f.K.fx);
  }
  EXPECT_EQ(names, (std::vector<std::string>{"seq-01/frame-000000", "seq-01/frame-000001", "seq-01/frame-000116",
                                             "seq-02/frame-000003", "seq-02/frame-000005"}));
  EXPECT_EQ(fxs, (std::vector<double>{585, 585, 585, 500, 500}));
}

TEST(SevenScenes, BadPosesAreSkippedAndCounted) {
  sftest::TempDir dir("sf-7s");
  sftest::write_text(dir / "camera-intrinsics.txt", kIntrinsics);
  for (long long id : {0, 1, 2, 3, 4, 5}) write_frame(dir.path(), id);
  std::filesystem::remove(dir / "frame-000001.pose.txt");
  sftest::write_text(dir / "frame-000002.pose.txt", "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  sftest::write_text(dir / "frame-000003.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 -1 0\n0 0 0 1\n");  // det -1
  sftest::write_text(dir / "frame-000004.pose.txt", "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");   // scaled
  sftest::write_text(dir / "frame-000005.pose.txt", "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 2\n");   // projective
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.frames_listed, 6u);
  EXPECT_EQ(info.frames_usable, 1u);
  EXPECT_EQ(info.skipped.at(SkipReason::missing_pose), 1u);
  EXPECT_EQ(info.skipped.at(SkipReason::non_finite_pose), 1u);
  EXPECT_EQ(info.skipped.at(SkipReason::non_rigid_rotation), 3u);
  // The first frame each reason skipped is named, so the bad file can be found.
  EXPECT_EQ(info.first_skipped.size(), info.skipped.size());
  EXPECT_EQ(info.first_skipped.at(SkipReason::missing_pose), "frame-000001");
  EXPECT_EQ(info.first_skipped.at(SkipReason::non_finite_pose), "frame-000002");
  EXPECT_EQ(info.first_skipped.at(SkipReason::non_rigid_rotation), "frame-000003");
}

TEST(SevenScenes, MalformedTextFilesNameTheFileAndLine) {
  sftest::TempDir dir("sf-7s");
  for (long long id : {0, 1}) write_frame(dir.path(), id);
  const auto K = dir / "camera-intrinsics.txt";
  const auto P = dir / "frame-000001.pose.txt";
  auto open = [&] { open_capture(dir.path()); };
  expect_error(open, ErrorKind::invalid_input, {K.string(), "not found"});
  sftest::write_text(K, "585 0 320\n0 585 240\n");
  expect_error(open, ErrorKind::invalid_input, {K.string(), "found 6 numbers"});
  sftest::write_text(K, "585 0 320\n0 x585 240\n0 0 1\n");
  expect_error(open, ErrorKind::invalid_input, {K.string() + ":2:", "x585"});
  sftest::write_text(K, "585 0 320\n0 585 240\n0 0 1\n7\n");
  expect_error(open, ErrorKind::invalid_input, {K.string() + ":4:"});
  sftest::write_text(K, kIntrinsics);
  sftest::write_text(P, "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0\n");
  expect_error(open, ErrorKind::invalid_input, {P.string(), "found 15 numbers"});
  sftest::write_text(P, "1 0 0 0\n0 1 0 0\n0 0 1 zero\n0 0 0 1\n");
  expect_error(open, ErrorKind::invalid_input, {P.string() + ":3:", "zero"});
  sftest::write_text(P, pose_text(0, 0, 0));
  EXPECT_EQ(open_capture(dir.path())->info().frames_usable, 2u);
}

TEST(SevenScenes, ColourOnlyFramesHaveNoDepth) {
  sftest::TempDir dir("sf-7s");
  sftest::write_text(dir / "camera-intrinsics.txt", kIntrinsics);
  sftest::write_text(dir / "frame-000000.color.jpg", "jpeg");
  sftest::write_text(dir / "frame-000000.pose.txt", pose_text(0, 0, 0));
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string(), "this capture has no depth maps"});
}

}  // namespace
