// ARKitScenes reader on synthetic video folders of a known plane: world-to-camera axis-angle
// poses inverted, frames matched to trajectory lines by the nearest timestamp within 5 ms,
// .pincam intrinsics honoured at their own size, confidence kept 0/1/2, and every malformed
// trajectory or intrinsics file named in its error.
#include <gtest/gtest.h>

#include <cmath>

#include "capture/scene_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;
using sftest::scene::ArkitScenesFixture;

TEST(ArkitScenes, NearestTrajectoryLineWithin5ms) {
  sftest::TempDir dir("sf-arkitscenes");
  ArkitScenesFixture fx;
  // Frame 0's own line is 0.4 ms late; decoys 4 ms early, 4.2 ms late (both within the
  // tolerance: only the nearest is right) and 16.7 ms early carry other views' poses.
  fx.extra_traj = ArkitScenesFixture::traj_line(6845.759 - 0.0040, fx.T[2]) +
                  ArkitScenesFixture::traj_line(6845.759 + 0.0042, fx.T[1]) +
                  ArkitScenesFixture::traj_line(6845.759 - 0.0167, fx.T[1]) +
                  ArkitScenesFixture::traj_line(6845.859 + 0.0030, fx.T[0]);  // frame 1's is 0.3 ms early
  // Frame 2's only line is 7 ms away: no pose for it.
  fx.traj_offset_s[2] = 0.007;
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().frames_usable, 2u);
  EXPECT_EQ(src->info().skipped.at(SkipReason::missing_pose), 1u);
  sftest::scene::expect_frames_on_plane(*src, {fx.T[0], fx.T[1]}, fx.depth_K());
}

TEST(ArkitScenes, PincamSizeIsHonoured) {
  // Intrinsics stated at twice the depth size are rescaled from the sizes in the files.
  sftest::TempDir dir("sf-arkitscenes");
  ArkitScenesFixture fx;
  fx.K = {28.0, 27.0, 15.2, 11.8, 32, 24};
  fx.write(dir.path());
  sftest::scene::expect_frames_on_plane(*open_capture(dir.path()), fx.T, fx.depth_K());
  // .pincam files beside the other folders (no lowres_wide_intrinsics/), 1 ms off the depth names.
  for (std::size_t i = 0; i < fx.ts.size(); ++i) {
    const std::string stem = fx.vid + "_" + fx.ts[i];
    char shifted[32];
    std::snprintf(shifted, sizeof shifted, "%.3f", std::stod(fx.ts[i]) + 0.001);
    std::filesystem::rename(dir / ("lowres_wide_intrinsics/" + stem + ".pincam"),
                            dir / (fx.vid + "_" + shifted + ".pincam"));
  }
  std::filesystem::remove(dir / "lowres_wide_intrinsics");
  sftest::scene::expect_frames_on_plane(*open_capture(dir.path()), fx.T, fx.depth_K());
}

TEST(ArkitScenes, MalformedFilesNameTheFile) {
  sftest::scene::Written<ArkitScenesFixture> written("sf-arkitscenes");
  auto& [dir, fx] = written;
  const auto traj = dir / "lowres_wide.traj";
  const std::string t = traj.string();
  const std::string good = sftest::read_bytes(traj);
  auto open = [&] { open_capture(dir.path()); };

  sftest::scene::expect_bad_files(dir.path(), traj,
                                  {{good + "6845.959 0.1 0.2 0.3 1 2\n", ":4: expected 7 numbers", "found 6"},
                                   {"6845.959 0.1 0.2 zero 1 2 3\n" + good, ":1: ", "cannot parse \"zero\""},
                                   {good + "nan 0.1 0.2 0.3 1 2 3\n", ":4: ", "timestamp"}});
  std::filesystem::remove(traj);
  expect_error(open, ErrorKind::invalid_input, {t, "file not found"});
  // A pose that cannot be used: frame 1's line with its first rotation component replaced.
  // Its frame is skipped and counted, and no frame comes back with a non-finite rotation.
  auto expect_skipped_with_rx = [&](const std::string& rx) {
    fx.write(dir.path());
    std::string s = sftest::read_bytes(traj);
    const auto at = s.find('\n') + 1;  // second line = frame 1
    const auto sp = s.find(' ', at);
    s.replace(sp, s.find(' ', sp + 1) - sp, " " + rx);
    sftest::write_text(traj, s);
    auto src = open_capture(dir.path());
    EXPECT_EQ(src->info().skipped.at(SkipReason::non_finite_pose), 1u) << rx;
    EXPECT_EQ(src->info().frames_usable, 2u) << rx;
    Frame f;
    while (src->next(f))
      for (const auto& row : f.T_world_camera.R.m) EXPECT_TRUE(std::isfinite(row[0] + row[1] + row[2])) << rx;
  };
  expect_skipped_with_rx("nan");
  // Finite numbers whose rotation overflows (|r|^2 of 1e275 is infinite): skipped the same way,
  // not returned with a NaN rotation (found by the arkitscenes_traj fuzz target).
  expect_skipped_with_rx("-1e275");
  fx.write(dir.path());

  const auto pin = dir / ("lowres_wide_intrinsics/" + fx.vid + "_" + fx.ts[1] + ".pincam");
  const std::string p = pin.string();
  sftest::scene::expect_bad_files(dir.path(), pin,
                                  {{"16 12 14 13.5 7.6\n", "w h fx fy cx cy", "found 5"},
                                   {"16 12 14 -13.5 7.6 5.9\n", "fx, fy, cx and cy", "positive finite"},
                                   {"16 12 14 nan 7.6 5.9\n", "fx, fy, cx and cy", "positive finite"},
                                   {"16.5 12 14 13.5 7.6 5.9\n", "image width", "positive integer"},
                                   // The other frames say 16x12.
                                   {"32 24 28 27 15.2 11.8\n", "wrong image size: 32x24", "is 16x12"},
                                   {"12 16 14 13.5 7.6 5.9\n", "wrong image size: 12x16", "is 16x12"}});
  std::filesystem::remove(pin);
  expect_error(open, ErrorKind::invalid_input, {p, "file not found", fx.vid + "_" + fx.ts[1] + ".png", "5 ms"});
}

TEST(ArkitScenes, LimitsAreEnforced) {
  sftest::scene::Written<ArkitScenesFixture> written("sf-arkitscenes");
  auto& [dir, fx] = written;
  sftest::scene::expect_limits(
      dir.path(),
      {{[](Limits& l) { l.max_text_bytes = 64; }, ErrorKind::limit_exceeded, "lowres_wide.traj", "max_text_bytes"},
       {[](Limits& l) { l.max_frames = 2; }, ErrorKind::limit_exceeded, dir.path().string(), "max_frames"},
       // The .pincam files say 16x12, the depth maps are 16x12.
       {[](Limits& l) { l.max_image_side = 15; }, ErrorKind::invalid_input, ".pincam", "at most 15"},
       {[](Limits& l) { l.max_image_pixels = 100; }, ErrorKind::limit_exceeded, "6845.759.png", "max_image_pixels"}});
}

}  // namespace
