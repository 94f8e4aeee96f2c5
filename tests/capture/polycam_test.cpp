// Polycam raw data reader on synthetic captures of a known plane: row-major 3x4 GL poses made
// CV, intrinsics rescaled from the image size to the depth size, 0/127/255 confidence made
// 0/1/2, corrected_cameras/ preferred, and every malformed camera file named in its error.
#include <gtest/gtest.h>

#include "capture/scene_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;
using sftest::scene::PolycamFixture;

TEST(Polycam, CorrectedCamerasArePreferred) {
  sftest::TempDir dir("sf-polycam");
  PolycamFixture fx;
  // Raw cameras with the views in another order: only the corrected ones match the depth maps.
  PolycamFixture raw = fx;
  std::swap(raw.T[0], raw.T[2]);
  raw.write(dir.path());
  fx.cameras = "corrected_cameras";
  fx.write(dir.path());
  auto src = open_capture(dir.path());
  sftest::scene::expect_frames_on_plane(*src, fx.T, fx.depth_K());
  // A corrected folder that lacks a frame: that frame has no pose (the raw one is not mixed in).
  std::filesystem::remove(dir / ("keyframes/corrected_cameras/" + std::to_string(fx.ids[1]) + ".json"));
  auto src2 = open_capture(dir.path());
  EXPECT_EQ(src2->info().frames_usable, 2u);
  EXPECT_EQ(src2->info().skipped.at(SkipReason::missing_pose), 1u);
}

TEST(Polycam, MalformedCameraFilesNameTheFileAndKey) {
  sftest::scene::Written<PolycamFixture> written("sf-polycam");
  auto& [dir, fx] = written;
  const auto cam = dir / ("keyframes/cameras/" + std::to_string(fx.ids[0]) + ".json");
  const std::string c = cam.string();
  const std::string good = fx.camera_json(0);
  using sftest::scene::edit;
  auto open = [&] { open_capture(dir.path()); };
  sftest::scene::expect_bad_files(
      dir.path(), cam,
      {{"{\"fx\": 60,\n \"fy\": }", "invalid JSON", "line 2"},
       {"[60, 58]", "JSON object", "top level"},
       {edit(good, "\"t_13\"", "\"t_x3\""), "missing key \"t_13\"", "t_00 .. t_23"},
       {edit(good, "\"fx\": 60", "\"fx\": \"60\""), "\"fx\"", "positive finite number"},
       {edit(good, "\"fy\": 58", "\"fy\": -58"), "\"fy\"", "positive finite number"},
       {edit(good, "\"width\": 64", "\"width\": 64.5"), "\"width\"", "positive integer"},
       {edit(good, "\"t_00\": ", "\"t_00\": \"x\", \"u\": "), "\"t_00\"", "a number"},
       // Another image size than the other frames'.
       {edit(good, "\"width\": 64, \"height\": 48", "\"width\": 128, \"height\": 96"),
        std::to_string(fx.ids[1]) + ".json: wrong image size: 64x48", "is 128x96"}});
  // An image size of another aspect ratio than the depth maps (a rotated image).
  PolycamFixture rotated = fx;
  rotated.K = {58.0, 60.0, 24.8, 31.0, 48, 64};
  rotated.write(dir.path());
  expect_error(open, ErrorKind::invalid_input,
               {std::to_string(fx.ids[0]) + ".png", "wrong image size", "16x12", "48x64", c, "aspect ratio"});
  fx.write(dir.path());
  // A null pose value (JSON has no NaN): the frame is skipped and counted, like NaN elsewhere.
  sftest::write_text(cam, edit(good, "\"t_03\": ", "\"t_03\": null, \"was\": "));
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_finite_pose), 1u);
  EXPECT_EQ(src->info().frames_usable, 2u);
  // Without its camera folder.
  std::filesystem::remove_all(dir / "keyframes/cameras");
  expect_error(open, ErrorKind::invalid_input, {(dir / "keyframes/cameras").string(), "not found"});
}

TEST(Polycam, LimitsAndImageSizesAreEnforced) {
  sftest::scene::Written<PolycamFixture> written("sf-polycam");
  auto& [dir, fx] = written;
  const std::string cam = (dir / ("keyframes/cameras/" + std::to_string(fx.ids[0]) + ".json")).string();
  sftest::scene::expect_limits(
      dir.path(), {{[](Limits& l) { l.max_text_bytes = 100; }, ErrorKind::limit_exceeded, cam, "max_text_bytes"},
                   {[](Limits& l) { l.max_json_depth = 0; }, ErrorKind::limit_exceeded, cam, "max_json_depth"},
                   // The cameras claim 64x48.
                   {[](Limits& l) { l.max_image_side = 32; }, ErrorKind::invalid_input, cam, "at most 32"}});
  // A confidence map of another size than its depth map, reported when the frame is read.
  const auto conf = dir / ("keyframes/confidence/" + std::to_string(fx.ids[0]) + ".png");
  sftest::write_bytes(conf, sftest::png_u8(8, 6, std::vector<std::uint8_t>(48, 255)));
  auto src = open_capture(dir.path());
  Frame f;
  expect_error([&] { src->next(f); }, ErrorKind::invalid_input, {conf.string(), "wrong image size", "8x6", "16x12"});
}

TEST(Polycam, ImagesWithoutDepthAreExplained) {
  sftest::TempDir dir("sf-polycam");
  sftest::write_text(dir / "keyframes/images/1700000000100000.jpg", sftest::scene::jpeg_header(64, 48));
  sftest::write_text(dir / "keyframes/cameras/1700000000100000.json", PolycamFixture().camera_json(0));
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string() + ": this capture has no depth maps"});
}

}  // namespace
