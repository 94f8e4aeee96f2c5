// Stray Scanner reader on synthetic folders: units, intrinsics rescaling, both odometry
// generations, pose skipping rules, streaming behaviour and every malformed file.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;
using sftest::StrayFixture;

std::vector<Frame> read_all(CaptureSource& src) {
  std::vector<Frame> out;
  Frame f;
  while (src.next(f)) out.push_back(f);
  return out;
}

TEST(Stray, ReadsDepthConfidencePosesAndRescalesK) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, "stray");
  EXPECT_EQ(info.frames_listed, 4u);
  EXPECT_EQ(info.frames_usable, 4u);
  EXPECT_TRUE(info.skipped.empty());
  EXPECT_TRUE(info.has_confidence);
  EXPECT_EQ(info.depth_width, fx.w);
  EXPECT_EQ(info.depth_height, fx.h);
  ASSERT_TRUE(info.world_up.has_value());
  EXPECT_EQ(info.world_up->y, 1.0);

  auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 4u);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    const Frame& f = frames[i];
    EXPECT_EQ(f.index, i);
    EXPECT_EQ(f.name, sftest::pad6(long(i)));
    EXPECT_NEAR(f.timestamp_s, 1000.0 + double(i) / 60.0, 1e-5);
    ASSERT_EQ(f.width, fx.w);
    ASSERT_EQ(f.height, fx.h);
    // K at RGB 1920x1440 (cx, cy near 960, 720) scaled to 8x6.
    EXPECT_DOUBLE_EQ(f.K.fx, fx.fx * fx.w / 1920.0);
    EXPECT_DOUBLE_EQ(f.K.fy, fx.fx * fx.h / 1440.0);
    EXPECT_DOUBLE_EQ(f.K.cx, fx.cx * fx.w / 1920.0);
    EXPECT_DOUBLE_EQ(f.K.cy, fx.cy * fx.h / 1440.0);
    EXPECT_EQ(f.K.width, fx.w);
    EXPECT_EQ(f.K.height, fx.h);
    // Depth: millimetres -> metres, 0 stays 0 (invalid).
    auto mm = sftest::depth_mm(fx.w, fx.h, long(i));
    ASSERT_EQ(f.depth_m.size(), mm.size());
    EXPECT_EQ(f.depth_m[0], 0.0f);
    for (std::size_t k = 1; k < mm.size(); ++k) EXPECT_FLOAT_EQ(f.depth_m[k], mm[k] / 1000.0f);
    ASSERT_EQ(f.confidence.size(), mm.size());
    for (std::size_t k = 0; k < mm.size(); ++k) EXPECT_EQ(f.confidence[k], (k + i) % 3);
    // Poses are already CV c2w: passed through.
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.x, fx.poses[i].x);
    EXPECT_DOUBLE_EQ(f.T_world_camera.t.z, fx.poses[i].z);
    EXPECT_DOUBLE_EQ(f.T_world_camera.R.m[0][0], 1.0);
  }
}

TEST(Stray, NonStandardPrincipalPointInfersRgbSizeFromIt) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.fx = 500;
  fx.cx = 319.5;  // RGB 640x480 by the (2 cx, 2 cy) -> multiple-of-16 rule
  fx.cy = 241.0;
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_DOUBLE_EQ(f.K.fx, 500.0 * fx.w / 640.0);
  EXPECT_DOUBLE_EQ(f.K.fy, 500.0 * fx.h / 480.0);
  EXPECT_DOUBLE_EQ(f.K.cx, 319.5 * fx.w / 640.0);
  EXPECT_DOUBLE_EQ(f.K.cy, 241.0 * fx.h / 480.0);
}

TEST(Stray, OldOdometryWithoutHeaderMatchesByRowOrder) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.header = false;
  fx.confidence = false;
  fx.write(dir.path());
  // One more depth frame than pose rows: it has no pose.
  sftest::write_bytes(dir / "depth/000004.png", sftest::png_u16(fx.w, fx.h, sftest::depth_mm(fx.w, fx.h, 4)));
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_listed, 5u);
  EXPECT_EQ(src->info().frames_usable, 4u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::missing_pose), 1u);
  EXPECT_FALSE(src->info().has_confidence);
  auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 4u);
  for (std::size_t i = 0; i < 4; ++i) {
    EXPECT_DOUBLE_EQ(frames[i].T_world_camera.t.x, fx.poses[i].x);
    EXPECT_TRUE(std::isnan(frames[i].timestamp_s));
    EXPECT_TRUE(frames[i].confidence.empty());
  }
}

TEST(Stray, FrameColumnMatchesRowsInAnyOrderAndGapsCountAsMissing) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  // Rewrite odometry: rows shuffled, frame 2 absent, an extra row for a frame without depth.
  sftest::write_text(dir / "odometry.csv",
                     "timestamp, frame, x, y, z, qx, qy, qz, qw\n"
                     "3.0, 000003, 3, 0, 0, 0, 0, 0, 1\n"
                     "0.0, 000000, 0.5, 0, 0, 0, 0, 0, 1\n"
                     "9.0, 000009, 9, 0, 0, 0, 0, 0, 1\n"
                     "1.0, 000001, 1, 0, 0, 0, 0, 0, 1\n");
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_listed, 4u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::missing_pose), 1u);
  auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(frames[0].name, "000000");
  EXPECT_DOUBLE_EQ(frames[0].T_world_camera.t.x, 0.5);
  EXPECT_EQ(frames[1].name, "000001");
  EXPECT_DOUBLE_EQ(frames[1].T_world_camera.t.x, 1.0);
  EXPECT_EQ(frames[2].name, "000003");
  EXPECT_EQ(frames[2].index, 3u);  // listed position: skipped frames leave a gap
  EXPECT_DOUBLE_EQ(frames[2].T_world_camera.t.x, 3.0);
  EXPECT_DOUBLE_EQ(frames[2].timestamp_s, 3.0);
}

TEST(Stray, CrlfLineEndingsAndByteOrderMarkAreAccepted) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  sftest::write_text(dir / "odometry.csv",
                     "\xEF\xBB\xBFtimestamp, frame, x, y, z, qx, qy, qz, qw\r\n"
                     "0.0, 000000, 0.5, 0, 0, 0, 0, 0, 1\r\n"
                     "1.0, 000001, 1, 0, 0, 0, 0, 0, 1\r\n"
                     "2.0, 000002, 2, 0, 0, 0, 0, 0, 1\r\n"
                     "3.0, 000003, 3, 0, 0, 0, 0, 0, 1\r\n\r\n");
  sftest::write_text(dir / "camera_matrix.csv", "1352.0, 0.0, 962.0\r\n0.0, 1352.0, 723.0\r\n0.0, 0.0, 1.0");
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 4u);
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_DOUBLE_EQ(f.T_world_camera.t.x, 0.5);
  EXPECT_DOUBLE_EQ(f.timestamp_s, 0.0);
}

TEST(Stray, NextReusesBuffersAndRewindRestarts) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  const float* depth_ptr = f.depth_m.data();
  const std::uint8_t* conf_ptr = f.confidence.data();
  const std::vector<float> first = f.depth_m;
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.depth_m.data(), depth_ptr);
  EXPECT_EQ(f.confidence.data(), conf_ptr);
  EXPECT_NE(f.depth_m, first);
  while (src->next(f)) {
  }
  EXPECT_FALSE(src->next(f));
  src->rewind();
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.name, "000000");
  EXPECT_EQ(f.depth_m, first);
}

// ---- pose rules ----

TEST(Stray, LeadingZeroTranslationRunWithChangingRotationIsSkipped) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.ids = {0, 1, 2, 3, 4, 5};
  const double s = std::sqrt(0.5);
  fx.poses = {{0, 0, 0, 0, 0, 0, 1},         {0, 0, 0, 0, 0.0998, 0, 0.995},  {0, 0, 0, 0, s, 0, s},
              {0.2, 0, 0, 0, s, 0, s},        {0, 0, 0, 0, s, 0, s},           {0.3, 0.1, 0, 0, 0, 0, 1}};
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.frames_listed, 6u);
  EXPECT_EQ(info.skipped.at(SkipReason::tracking_not_started), 3u);
  // A zero translation after tracking started (frame 4) is a real position: kept.
  EXPECT_EQ(info.frames_usable, 3u);
  auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 3u);
  EXPECT_EQ(frames[0].name, "000003");
  EXPECT_EQ(frames[1].name, "000004");
}

TEST(Stray, SingleIdentityFirstPoseIsKept) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.poses[0] = {0, 0, 0, 0, 0, 0, 1};
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 4u);
  EXPECT_TRUE(src->info().skipped.empty());
}

TEST(Stray, StaticCameraAtOriginIsNotTrackingNotStarted) {
  // Zero translation with an unchanging rotation is a camera at rest, not ARKit warming up.
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.poses[0] = fx.poses[1] = fx.poses[2] = {0, 0, 0, 0, 0, 0, 1};
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 4u);
}

TEST(Stray, NonFiniteAndNonRigidPosesAreSkippedAndCounted) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.ids = {0, 1, 2, 3, 4, 5};
  const double nan = std::nan("");
  fx.poses = {{0.1, 0, 0, 0, 0, 0, 1},
              {nan, 0, 0, 0, 0, 0, 1},          // NaN translation
              {0.1, 0, 0, 0, 0, 0, 2},          // |q| = 2: not a rotation
              {0.1, 0, 0, 0, 0, 0, 0},          // zero quaternion
              {0.1, 0, 0, 0, 0, 0, 1.005},      // |q| = 1.005: rounding, normalised and kept
              {0.1, 0, 0, 0, 0, INFINITY, 1}};  // inf in the rotation
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  const CaptureInfo& info = src->info();
  EXPECT_EQ(info.skipped.at(SkipReason::non_finite_pose), 2u);
  EXPECT_EQ(info.skipped.at(SkipReason::non_rigid_rotation), 2u);
  EXPECT_EQ(info.frames_usable, 2u);
  auto frames = read_all(*src);
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[1].name, "000004");
  // The normalised rotation is exactly rigid.
  const Mat3d& R = frames[1].T_world_camera.R;
  EXPECT_NEAR(R.m[0][0], 1.0, 1e-12);
  EXPECT_NEAR(R.m[1][1], 1.0, 1e-12);
}

TEST(Stray, ConfidenceOn0To255ScaleIsNormalised) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  std::vector<std::uint8_t> c(std::size_t(fx.w) * fx.h, 255);
  c[0] = 0;
  c[1] = 127;
  sftest::write_bytes(dir / "confidence/000000.png", sftest::png_u8(fx.w, fx.h, c));
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  EXPECT_EQ(f.confidence[0], 0);
  EXPECT_EQ(f.confidence[1], 1);
  EXPECT_EQ(f.confidence[2], 2);
}

// ---- bad input ----

TEST(Stray, WrongSizedImagesAreReportedByNextNamingTheFile) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  sftest::write_bytes(dir / "depth/000001.png", sftest::png_u16(fx.w + 1, fx.h, sftest::depth_mm(fx.w + 1, fx.h, 1)));
  sftest::write_bytes(dir / "confidence/000002.png",
                      sftest::png_u8(fx.w, fx.h + 2, std::vector<std::uint8_t>(std::size_t(fx.w) * (fx.h + 2), 1)));
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input, {"000001.png", "wrong image size", "9x6"});
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input,
               {(dir / "confidence/000002.png").string(), "wrong image size"});
  ASSERT_TRUE(src->next(f));  // frame 3 is fine: a bad frame does not end the stream
  EXPECT_EQ(f.name, "000003");
}

TEST(Stray, CorruptOrTruncatedImagesAreReportedByNextNamingTheFile) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  const std::string png = sftest::read_bytes(dir / "depth/000002.png");
  sftest::write_bytes(dir / "depth/000002.png", png.substr(0, png.size() / 2));
  sftest::write_bytes(dir / "confidence/000003.png", "garbage");
  auto src = open_capture(dir.path());
  Frame f;
  ASSERT_TRUE(src->next(f));
  ASSERT_TRUE(src->next(f));
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input,
               {(dir / "depth/000002.png").string(), "corrupt or truncated PNG"});
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input, {(dir / "confidence/000003.png").string()});
  // An 8-bit depth map is a different product: named, with what it is.
  sftest::write_bytes(dir / "depth/000001.png", sftest::png_u8(fx.w, fx.h, std::vector<std::uint8_t>(48, 3)));
  src->rewind();
  ASSERT_TRUE(src->next(f));
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input, {"000001.png", "8-bit"});
}

TEST(Stray, MissingOrBrokenOdometryNamesTheFileAndLine) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  const auto odo = dir / "odometry.csv";
  const std::string header = "timestamp, frame, x, y, z, qx, qy, qz, qw\n";

  std::filesystem::remove(odo);
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string(), "not found"});

  sftest::write_text(odo, "");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string(), "empty"});

  sftest::write_text(odo, header + "0.0, 000000, 0, 0, 0, 0, 0, 0, 1\n1.0, 000001, 0, 0, 0, 0, 0\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":3:", "found 7"});

  sftest::write_text(odo, header + "0.0, 000000, 0, 0, zero, 0, 0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":2:", "zero"});

  sftest::write_text(odo, "timestamp, frame, x, y, z, qx, qy, qw\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":1:", "qz"});

  sftest::write_text(odo, header + "0.0, 000000, 0, 0, 0, 0, 0, 0, 1\n0.0, 000000, 0, 0, 0, 0, 0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":3:", "twice"});

  sftest::write_text(odo, header + "0.0, 1.5, 0, 0, 0, 0, 0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":2:", "frame"});

  sftest::write_text(odo, "1, 2, 3, 4, 5\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {odo.string() + ":1:", "5 columns"});

  // Header only: every frame lacks a pose.
  sftest::write_text(odo, header);
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string(), "no usable frame", "4 frames listed", "missing_pose: 4"});
}

TEST(Stray, MissingOrBrokenCameraMatrixNamesTheFile) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  const auto km = dir / "camera_matrix.csv";
  std::filesystem::remove(km);
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {km.string(), "not found"});
  sftest::write_text(km, "1352, 0, 962\n0, 1352, 723\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {km.string(), "found 2 rows"});
  sftest::write_text(km, "1352, 0, 962\n0, 1352\n0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {km.string() + ":2:"});
  sftest::write_text(km, "1352, 0, 962\n0, 1352, abc\n0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {km.string() + ":2:", "abc"});
  sftest::write_text(km, "0, 0, 962\n0, 1352, 723\n0, 0, 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {km.string(), "intrinsics"});
}

TEST(Stray, NoDepthFolderOrNpyDepthIsExplained) {
  sftest::TempDir dir("sf-stray");
  StrayFixture fx;
  fx.write(dir.path());
  std::filesystem::remove_all(dir / "depth");
  sftest::write_text(dir / "rgb.mp4", "video");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string(), "this capture has no depth maps: ScanForge needs a LiDAR or depth camera"});
  sftest::write_text(dir / "depth/000000.npy", "npy");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {".npy"});
}

}  // namespace
