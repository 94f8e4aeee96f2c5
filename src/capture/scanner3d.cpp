// 3D Scanner App "All Data" export (low-res mode): per frame depth_NNNNN.png (uint16 mm, 0 = no
// reading), conf_NNNNN.png (ARKit 0/1/2), frame_NNNNN.jpg and frame_NNNNN.json with
// "intrinsics" (9 numbers, a row-major 3x3 K at the JPG's size) and "cameraPoseARFrame" (16
// numbers, a row-major 4x4 camera-to-world with GL camera axes in ARKit's gravity-aligned world,
// +Y up), plus an optional "time" in seconds. All files sit in the export folder itself.
//
// The JSON does not state the JPG's size, so it is read from each JPG's frame header (the JPG
// is not decoded); finalize() rescales K from that size to the depth maps' actual size
// (FORMATS.md pitfall 1). A depth map without its JSON is skipped as missing_pose; one whose JSON
// has no JPG beside it uses the size of the capture's other JPGs (one capture, one image size);
// a capture with no JPG at all is refused, since K cannot be rescaled without it. Poses are
// converted to CV axes with T_cv = T_gl * diag(1, -1, -1, 1).
#include <cmath>

#include "capture/capture_internal.hpp"
#include "capture/json_fields.hpp"

namespace scanforge::capture_detail {

CameraJson parse_scanner3d_frame_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const char* needs = "a 3D Scanner App frame needs \"intrinsics\" and \"cameraPoseARFrame\"";
  const auto j = json_fields::parse_object(text, path, limits);
  const auto k = json_fields::number_array(j, "intrinsics", 9, "3x3 K, row-major", path, needs, false);
  for (double v : k)
    if (!std::isfinite(v))
      throw Error(ErrorKind::invalid_input, path.string() + ": key \"intrinsics\" has a non-finite value");
  // Row-major: [fx, 0, cx, 0, fy, cy, 0, 0, 1]. A column-major K puts cx, cy in the bottom row.
  if (!(k[0] > 0) || !(k[4] > 0) || !(k[2] > 0) || !(k[5] > 0) || std::abs(k[1]) > 1e-9 || std::abs(k[3]) > 1e-9 ||
      std::abs(k[6]) > 1e-9 || std::abs(k[7]) > 1e-9 || std::abs(k[8] - 1.0) > 1e-6)
    throw Error(ErrorKind::invalid_input, path.string() + ": key \"intrinsics\" is not a row-major pinhole matrix "
                                                          "[fx,0,cx, 0,fy,cy, 0,0,1] with fx, fy, cx, cy > 0");
  CameraJson c;
  c.K = {k[0], k[4], k[2], k[5]};
  const auto m = json_fields::number_array(j, "cameraPoseARFrame", 16, "4x4 camera-to-world, row-major", path, needs,
                                           true);
  c.pose = pose_from_gl_matrix(m.data());
  if (j.contains("time") && j["time"].is_number()) c.timestamp_s = j["time"].get<double>();
  return c;
}

CaptureData open_scanner3d(const fs::path& folder, const Limits& limits) {
  CaptureData d = png_capture("scanner3d", folder, Vec3d{0, 1, 0});
  const auto depth = list_numbered(folder, "depth_", ".png", limits, 0, folder);
  if (depth.empty()) throw_no_depth(folder);

  std::error_code ec;
  fs::path first_json;  // a frame whose JSON was read: names the missing JPG if none is found
  for (const NumberedFile& nf : depth) {
    const std::string digits = nf.stem.substr(6);  // "depth_00012" -> "00012"
    ListedFrame f = listed_frame(d, nf.id, nf.path, "frame_" + digits, folder / ("conf_" + digits + ".png"));
    const fs::path json_path = folder / ("frame_" + digits + ".json"), jpg = folder / ("frame_" + digits + ".jpg");
    if (!fs::exists(json_path, ec)) {
      f.skip = SkipReason::missing_pose;
      d.frames.push_back(std::move(f));
      continue;
    }
    apply_camera(f, parse_scanner3d_frame_text(read_text(json_path, limits), json_path, limits));
    if (first_json.empty()) first_json = json_path;
    if (fs::exists(jpg, ec)) {
      const auto [w, h] = read_jpeg_size(jpg, limits);
      note_source_size(d, w, h, jpg);
    }
    d.frames.push_back(std::move(f));
  }
  if (!first_json.empty() && d.source_size_path.empty()) {
    fs::path jpg = first_json;
    jpg.replace_extension(".jpg");
    throw Error(ErrorKind::invalid_input,
                jpg.string() + ": file not found: the intrinsics in " + first_json.filename().string() +
                    " are at the size of the frame's JPG, and no frame_NNNNN.jpg in the export gives that size");
  }
  return d;
}

}  // namespace scanforge::capture_detail
