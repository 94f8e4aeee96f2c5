// Folder-level failures of open_capture: what a user sees when pointing ScanForge at the wrong
// folder, a colour-only capture, an unusable capture, or one beyond the configured limits.
#include <gtest/gtest.h>

#include "capture/capture_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;

TEST(OpenCapture, MissingFolderAndPlainFile) {
  sftest::TempDir dir("sf-open");
  const auto missing = dir / "nope";
  expect_error([&] { open_capture(missing); }, ErrorKind::invalid_input, {missing.string(), "not found"});
  sftest::write_text(dir / "file.txt", "x");
  expect_error([&] { open_capture(dir / "file.txt"); }, ErrorKind::invalid_input,
               {(dir / "file.txt").string(), "not a folder"});
  // Archives say what to pass instead: a ZIP (by its first bytes, whatever its name) is to be
  // unpacked; Record3D's .r3d (also a ZIP) is to be exported as EXR + JPG.
  sftest::write_text(dir / "capture.zip.bin", std::string("PK\x03\x04rest", 8));
  expect_error([&] { open_capture(dir / "capture.zip.bin"); }, ErrorKind::invalid_input,
               {(dir / "capture.zip.bin").string() + ": a ZIP archive, not a folder: unpack it", "Stray Scanner"});
  sftest::write_text(dir / "scan.R3D", std::string("PK\x03\x04rest", 8));
  expect_error([&] { open_capture(dir / "scan.R3D"); }, ErrorKind::invalid_input,
               {(dir / "scan.R3D").string() + ": a Record3D .r3d archive", "\"EXR + JPG\"", "metadata.json"});
}

TEST(OpenCapture, UnknownLayoutListsWhatIsSupported) {
  sftest::TempDir dir("sf-open");
  const std::string expected =
      ": unknown capture layout: expected Stray Scanner (depth/ + odometry.csv), Record3D (depth/*.exr + "
      "metadata.json), 7-Scenes/3DMatch (frame-*.depth.png), Redwood (depth/*.png + trajectory.log), Polycam "
      "(keyframes/), 3D Scanner App (depth_*.png + frame_*.json) or ARKitScenes (lowres_depth/ + lowres_wide.traj)";
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {dir.path().string() + expected});
  // A Redwood folder (depth/*.png + color/ + trajectory.log) is read as one now; a trajectory
  // cut inside its first entry is reported as such, naming the file and the line.
  sftest::write_bytes(dir / "depth/00000.png", sftest::png_u16(4, 3, std::vector<std::uint16_t>(12, 1000)));
  sftest::write_text(dir / "color/00000.jpg", "jpeg");
  sftest::write_text(dir / "trajectory.log", "0 0 1\n");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {(dir / "trajectory.log").string() + ": truncated", "line 1"});
}

TEST(OpenCapture, ColourWithoutDepthIsExplained) {
  const std::string msg = ": this capture has no depth maps: ScanForge needs a LiDAR or depth camera";
  {
    sftest::TempDir dir("sf-open");
    sftest::write_text(dir / "rgb/000000.jpg", "jpeg");
    expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {dir.path().string() + msg});
  }
  {
    sftest::TempDir dir("sf-open");
    sftest::write_text(dir / "IMG_0001.JPG", "jpeg");
    expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {dir.path().string() + msg});
  }
  {
    // Stray metadata with an empty depth folder.
    sftest::TempDir dir("sf-open");
    sftest::StrayFixture fx;
    fx.write(dir.path());
    std::filesystem::remove_all(dir / "depth");
    std::filesystem::create_directories(dir / "depth");
    expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input, {dir.path().string() + msg});
  }
}

TEST(OpenCapture, NoUsableFrameCountsTheReasons) {
  sftest::TempDir dir("sf-open");
  sftest::StrayFixture fx;
  fx.ids = {0, 1, 2, 3, 4};
  fx.poses = {{0, 0, 0, 0, 0, 0, 1},
              {0, 0, 0, 0, 0.1, 0, 0.99498743710662},
              {0, 0, 0, 0, 0.2, 0, 0.97979589711327},
              {std::nan(""), 0, 0, 0, 0, 0, 1},
              {1, 0, 0, 0, 0, 0, 3}};
  fx.write(dir.path());
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string() + ": no usable frame: 5 frames listed, all skipped (",
                "non_finite_pose: 1 from frame 000003", "non_rigid_rotation: 1 from frame 000004",
                "tracking_not_started: 3 from frame 000000"});
}

TEST(OpenCapture, LimitsOnFramesAndTextSize) {
  sftest::TempDir dir("sf-open");
  sftest::StrayFixture fx;
  fx.write(dir.path());
  CaptureOptions o;
  o.limits.max_frames = 3;
  expect_error([&] { open_capture(dir.path(), o); }, ErrorKind::limit_exceeded, {dir.path().string(), "max_frames"});
  o.limits.max_frames = 4;
  EXPECT_EQ(open_capture(dir.path(), o)->info().frames_usable, 4u);
  o = CaptureOptions{};
  o.limits.max_text_bytes = 64;
  expect_error([&] { open_capture(dir.path(), o); }, ErrorKind::limit_exceeded, {"odometry.csv", "max_text_bytes"});
  // Image limits reach the decoders through the capture options.
  o = CaptureOptions{};
  o.limits.max_image_pixels = 10;
  expect_error([&] { open_capture(dir.path(), o); }, ErrorKind::limit_exceeded, {"000000.png", "max_image_pixels"});
}

TEST(OpenCapture, SkipReasonNames) {
  EXPECT_STREQ(to_string(SkipReason::non_finite_pose), "non_finite_pose");
  EXPECT_STREQ(to_string(SkipReason::non_rigid_rotation), "non_rigid_rotation");
  EXPECT_STREQ(to_string(SkipReason::tracking_not_started), "tracking_not_started");
  EXPECT_STREQ(to_string(SkipReason::missing_pose), "missing_pose");
}

TEST(OpenCapture, DepthScaleOverride) {
  sftest::TempDir dir("sf-open");
  sftest::StrayFixture fx;
  fx.write(dir.path());
  CaptureOptions o;
  o.depth_scale_override = 0.0002;  // a 0.2 mm-per-unit sensor
  auto src = open_capture(dir.path(), o);
  Frame f;
  ASSERT_TRUE(src->next(f));
  auto mm = sftest::depth_mm(fx.w, fx.h, 0);
  EXPECT_EQ(f.depth_m[0], 0.0f);
  EXPECT_FLOAT_EQ(f.depth_m[5], float(mm[5] * 0.0002));
}

}  // namespace
