// 3D Scanner App "All Data" reader on synthetic exports of a known plane: row-major K at the
// JPG's size (read from the JPG header) rescaled to the depth size, row-major 4x4 GL poses made
// CV, 0/1/2 confidence, and every malformed frame file named in its error.
#include <gtest/gtest.h>

#include "capture/scene_fixtures.hpp"

namespace {
using namespace scanforge;
using sftest::expect_error;
using sftest::scene::Scanner3dFixture;

TEST(Scanner3d, IntrinsicsFollowTheJpgSize) {
  // The same scene with 4x larger JPGs (and K to match): the frames must not change.
  sftest::TempDir dir("sf-3dscanner");
  Scanner3dFixture fx;
  fx.K = {180.0, 176.0, 92.8, 71.6, 192, 144};
  fx.write(dir.path());
  sftest::scene::expect_frames_on_plane(*open_capture(dir.path()), fx.T, fx.depth_K());
  // Missing JPGs: the size comes from the others; none at all is an error naming the JPG.
  std::filesystem::remove(dir / "frame_00000.jpg");
  std::filesystem::remove(dir / "frame_00002.jpg");
  sftest::scene::expect_frames_on_plane(*open_capture(dir.path()), fx.T, fx.depth_K());
  std::filesystem::remove(dir / "frame_00001.jpg");
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {(dir / "frame_00000.jpg").string(), "file not found", "frame_00000.json"});
}

TEST(Scanner3d, MalformedFramesNameTheFile) {
  sftest::scene::Written<Scanner3dFixture> written("sf-3dscanner");
  auto& [dir, fx] = written;
  const auto js = dir / "frame_00001.json";
  auto open = [&] { open_capture(dir.path()); };
  const std::string k = "[45, 0, 23.199999999999999, 0, 44, 17.899999999999999, 0, 0, 1]";
  const std::string good = fx.frame_json(1);
  ASSERT_NE(good.find(k), std::string::npos) << good;
  using sftest::scene::edit;
  sftest::scene::expect_bad_files(
      dir.path(), js,
      {{"{\"intrinsics\": [1, 2,,]}", "invalid JSON", "line 1"},
       {edit(good, "\"intrinsics\"", "\"intrinsic\""), "missing key \"intrinsics\"", "cameraPoseARFrame"},
       {edit(good, k, "[45, 0, 23.2, 0, 44, 17.9, 0, 0]"), "9 numbers", "found 8"},
       {edit(good, k, "[45, 0, 0, 0, 44, 0, 23.2, 17.9, 1]"), "\"intrinsics\"", "row-major"},  // column-major
       {edit(good, k, "[null, 0, 23.2, 0, 44, 17.9, 0, 0, 1]"), "\"intrinsics\"", "value 0 is null"},
       {edit(good, k, "\"45 0 23.2\""), "\"intrinsics\"", "found string"},
       {edit(good, "\"cameraPoseARFrame\": [", "\"cameraPoseARFrame\": [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12], \"x\": ["),
        "16 numbers", "found 12"}});
  // A JPG of another size than the others', one that is no JPEG, one cut in its headers.
  const std::string jpg = sftest::scene::jpeg_header(48, 36);
  sftest::scene::expect_bad_files(dir.path(), dir / "frame_00002.jpg",
                                  {{sftest::scene::jpeg_header(96, 72), "wrong image size: 96x72", "is 48x36"},
                                   {"GIF89a", "not a readable JPEG", "start-of-image"},
                                   {jpg.substr(0, 30), "not a readable JPEG", "truncated"}});
  // JPG in portrait while the depth maps are landscape.
  for (int i = 0; i < 3; ++i)
    sftest::write_text(dir / ("frame_0000" + std::to_string(i) + ".jpg"), sftest::scene::jpeg_header(36, 48));
  expect_error(open, ErrorKind::invalid_input, {"depth_00000.png", "wrong image size", "36x48", "aspect ratio"});
  for (int i = 0; i < 3; ++i) sftest::write_text(dir / ("frame_0000" + std::to_string(i) + ".jpg"), jpg);
  // A null pose value: skipped and counted as non-finite; a column-major pose: not rigid.
  {
    std::string s = good;
    const auto at = s.find("\"cameraPoseARFrame\": [") + 22;
    s.replace(at, s.find(',', at) - at, "null");
    sftest::write_text(js, s);
  }
  auto src = open_capture(dir.path());
  EXPECT_EQ(src->info().skipped.at(SkipReason::non_finite_pose), 1u);
  sftest::write_text(js, good);
  // Missing JSON: no pose for that depth map.
  std::filesystem::remove(js);
  auto src2 = open_capture(dir.path());
  EXPECT_EQ(src2->info().frames_usable, 2u);
  EXPECT_EQ(src2->info().skipped.at(SkipReason::missing_pose), 1u);
}

TEST(Scanner3d, ColumnMajorPosesAreNotRigid) {
  sftest::scene::Written<Scanner3dFixture> written("sf-3dscanner");
  auto& [dir, fx] = written;
  // Transposed 4x4 (a column-major writer): the translation lands in the bottom row.
  for (std::size_t i = 0; i < 3; ++i) {
    std::string s = fx.frame_json(i);
    const auto a = s.find('[') + 1, b = s.find(']');
    std::vector<std::string> v;
    for (std::size_t p = a; p < b;) {
      const auto q = std::min(s.find(',', p), b);
      v.push_back(s.substr(p, q - p));
      p = q + 1;
    }
    ASSERT_EQ(v.size(), 16u);
    std::string t;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) t += (t.empty() ? "" : ",") + v[std::size_t(4 * c + r)];
    sftest::write_text(dir / ("frame_" + Scanner3dFixture::pad5(i) + ".json"), s.replace(a, b - a, t));
  }
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string(), "no usable frame", "non_rigid_rotation: 3"});
}

TEST(Scanner3d, LimitsAreEnforced) {
  sftest::scene::Written<Scanner3dFixture> written("sf-3dscanner");
  auto& [dir, fx] = written;
  sftest::scene::expect_limits(
      dir.path(),
      {{[](Limits& l) { l.max_text_bytes = 200; }, ErrorKind::limit_exceeded, "frame_00000.json", "max_text_bytes"},
       // The arrays are at depth 2, the JPGs 48x36, the depth maps 16x12.
       {[](Limits& l) { l.max_json_depth = 1; }, ErrorKind::limit_exceeded, "frame_00000.json", "max_json_depth"},
       {[](Limits& l) { l.max_image_side = 40; }, ErrorKind::invalid_input, "frame_00000.jpg", "48x36"},
       {[](Limits& l) { l.max_image_pixels = 100; }, ErrorKind::limit_exceeded, "depth_00000.png", "max_image_pixels"},
       {[](Limits& l) { l.max_frames = 2; }, ErrorKind::limit_exceeded, dir.path().string(), "max_frames"}});
}

TEST(Scanner3d, ColourOnlyExportHasNoDepth) {
  sftest::TempDir dir("sf-3dscanner");
  Scanner3dFixture fx;
  sftest::write_text(dir / "frame_00000.json", fx.frame_json(0));
  sftest::write_text(dir / "frame_00000.jpg", sftest::scene::jpeg_header(48, 36));
  expect_error([&] { open_capture(dir.path()); }, ErrorKind::invalid_input,
               {dir.path().string() + ": this capture has no depth maps"});
}

}  // namespace
