// Polycam raw data (developer mode export): keyframes/depth/<us>.png (uint16 mm, 0 = no reading,
// smaller than the images), keyframes/confidence/<us>.png (0 / 127 / 255, normalised to 0/1/2
// by the common frame reader, FORMATS.md pitfall 3) and one camera JSON per keyframe,
// keyframes/cameras/<us>.json: fx, fy, cx, cy at the image size width x height, and t_00 .. t_23,
// the rows of a 3x4 camera-to-world matrix with GL camera axes in a gravity-aligned world
// (+Y up). <us> is the keyframe's timestamp in microseconds.
//
// When keyframes/corrected_cameras/ exists (poses refined by Polycam's own bundle adjustment)
// it is used for every frame instead of cameras/: mixing refined and raw poses would put frames
// in two slightly different worlds, so a frame without a corrected camera is skipped as
// missing_pose rather than given its raw pose. Intrinsics are rescaled from width x height to
// the depth maps' actual size (pitfall 1) by finalize(); poses are converted to CV axes with
// T_cv = T_gl * diag(1, -1, -1, 1).
#include <cmath>

#include "capture/capture_internal.hpp"
#include "capture/json_fields.hpp"

namespace scanforge::capture_detail {

CameraJson parse_polycam_camera_text(std::string_view text, const fs::path& path, const Limits& limits) {
  using namespace json_fields;
  const char* needs = "a Polycam camera needs fx, fy, cx, cy, width, height and t_00 .. t_23";
  const auto j = parse_object(text, path, limits);
  CameraJson c;
  c.K = {positive_number(j, "fx", path, needs), positive_number(j, "fy", path, needs),
         positive_number(j, "cx", path, needs), positive_number(j, "cy", path, needs)};
  c.width = image_side(j, "width", path, needs, limits);
  c.height = image_side(j, "height", path, needs, limits);
  // t_RC = row R, column C of the 3x4 c2w; the 4x4's bottom row is implied.
  double m[16] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1};
  for (int i = 0; i < 12; ++i) {
    const char key[] = {'t', '_', char('0' + i / 4), char('0' + i % 4), '\0'};
    m[i] = pose_number(j, key, path, needs);
  }
  c.pose = pose_from_gl_matrix(m);
  return c;
}

CaptureData open_polycam(const fs::path& folder, const Limits& limits) {
  CaptureData d = png_capture("polycam", folder, Vec3d{0, 1, 0});
  const fs::path keyframes = folder / "keyframes";
  std::error_code ec;
  if (!fs::is_directory(keyframes / "depth", ec)) throw_no_depth(folder);
  const auto depth = list_numbered(keyframes / "depth", "", ".png", limits, 0, folder);
  if (depth.empty()) throw_no_depth(folder);

  const fs::path corrected = keyframes / "corrected_cameras";
  const fs::path cameras = fs::is_directory(corrected, ec) ? corrected : keyframes / "cameras";
  if (!fs::is_directory(cameras, ec))
    throw Error(ErrorKind::invalid_input, cameras.string() + ": folder not found: a Polycam capture needs one camera "
                                                             "JSON per keyframe (keyframes/cameras/<timestamp>.json)");
  for (const NumberedFile& nf : depth) {
    ListedFrame f = listed_frame(d, nf.id, nf.path, nf.stem, keyframes / "confidence" / (nf.stem + ".png"));
    f.timestamp_s = double(nf.id) * 1e-6;
    const fs::path cam_path = cameras / (nf.stem + ".json");
    if (fs::exists(cam_path, ec)) {
      const CameraJson cam = parse_polycam_camera_text(read_text(cam_path, limits), cam_path, limits);
      note_source_size(d, cam.width, cam.height, cam_path);
      apply_camera(f, cam);
    } else {
      f.skip = SkipReason::missing_pose;
    }
    d.frames.push_back(std::move(f));
  }
  return d;
}

}  // namespace scanforge::capture_detail
