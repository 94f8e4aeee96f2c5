// Small pieces the per-frame-file readers (Polycam, 3D Scanner App, ARKitScenes) share: a new
// PNG capture, a listed frame with its optional confidence map, a parsed camera applied to it.
#include <cmath>

#include "capture/capture_internal.hpp"

namespace scanforge::capture_detail {

CaptureData png_capture(const char* layout, const fs::path& folder, std::optional<Vec3d> world_up) {
  CaptureData d;
  d.info.layout = layout;
  d.info.root = folder;
  d.info.world_up = world_up;
  d.format = DepthFormat::png_u16_mm;
  return d;
}

ListedFrame listed_frame(CaptureData& d, long long id, const fs::path& depth, std::string name,
                         const fs::path& confidence) {
  ListedFrame f;
  f.id = id;
  f.name = std::move(name);
  f.depth_path = depth;
  std::error_code ec;
  if (fs::is_regular_file(confidence, ec)) {
    f.confidence_path = confidence;
    d.info.has_confidence = true;
  }
  return f;
}

void apply_camera(ListedFrame& f, const CameraJson& cam) {
  f.K = cam.K;
  f.T_world_camera = cam.pose.T;
  f.skip = cam.pose.bad;
  if (std::isfinite(cam.timestamp_s)) f.timestamp_s = cam.timestamp_s;
}

PoseResult pose_from_gl_matrix(const double m[16]) {
  PoseResult p = pose_from_matrix(m);
  p.T = gl_to_cv(p.T);
  return p;
}

}  // namespace scanforge::capture_detail
