// Per-frame camera files of the Polycam, 3D Scanner App and ARKitScenes readers, one target per
// file kind chosen by SF_FUZZ_CAMERA_FILE: 0 Polycam keyframes/cameras/<us>.json, 1 3D Scanner
// App frame_NNNNN.json, 2 the JPEG header walk giving frame_NNNNN.jpg's size, 3 ARKitScenes
// .pincam, 4 ARKitScenes lowres_wide.traj. Whatever parses must hold positive finite intrinsics,
// sizes within the limits and finite accepted poses; the JPEG walk fed half the file must ask for
// more or agree; the trajectory must come back sorted.
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

namespace {

const char* kNames[] = {"fuzz/1700000000100000.json", "fuzz/frame_00000.json", "fuzz/frame_00000.jpg",
                        "fuzz/41069025_6845.759.pincam", "fuzz/lowres_wide.traj"};

Limits fuzz_limits() {
  Limits l = default_limits();
  l.max_frames = 20000;  // the trajectory's limit path is reachable with small inputs
  return l;
}

void check_intrinsics(const CameraIntrinsics& K, int w, int h, const Limits& limits, const std::string& name) {
  if (!(K.fx > 0) || !(K.fy > 0) || !(K.cx > 0) || !(K.cy > 0) || !std::isfinite(K.fx + K.fy + K.cx + K.cy))
    sffuzz::finding("accepted intrinsics are not positive and finite", name);
  if (w < 0 || h < 0 || w > limits.max_image_side || h > limits.max_image_side)
    sffuzz::finding("accepted an image size outside the limits", std::to_string(w) + "x" + std::to_string(h));
}

void check_pose(const PoseResult& p, const std::string& name) {
  if (p.bad) return;
  double sum = p.T.t.x + p.T.t.y + p.T.t.z;
  for (const auto& row : p.T.R.m) sum += row[0] + row[1] + row[2];
  if (!std::isfinite(sum)) sffuzz::finding("accepted pose has a non-finite entry", name);
}

void parse(std::string_view text, const std::string& name, const Limits& limits) {
  switch (SF_FUZZ_CAMERA_FILE) {
    case 0:
    case 1: {
      const CameraJson c = SF_FUZZ_CAMERA_FILE == 0 ? parse_polycam_camera_text(text, name, limits)
                                                    : parse_scanner3d_frame_text(text, name, limits);
      check_intrinsics(c.K, c.width, c.height, limits, name);
      check_pose(c.pose, name);
      break;
    }
    case 2: {
      const auto wh = parse_jpeg_size(text, name, true, limits);
      if (!wh) sffuzz::finding("no answer for a whole file", name);
      if (wh->first < 1 || wh->second < 1) sffuzz::finding("accepted an empty JPEG size", name);
      check_intrinsics({1, 1, 1, 1}, wh->first, wh->second, limits, name);
      const auto part = parse_jpeg_size(text.substr(0, text.size() / 2), name, false, limits);
      if (part && *part != *wh) sffuzz::finding("half of the file gave another size", name);
      break;
    }
    case 3: {
      const Pincam p = parse_pincam_text(text, name, limits);
      if (p.width < 1 || p.height < 1) sffuzz::finding("accepted an empty pincam size", name);
      check_intrinsics(p.K, p.width, p.height, limits, name);
      break;
    }
    default: {
      const auto traj = parse_arkit_traj_text(text, name, limits);
      if (traj.size() > limits.max_frames) sffuzz::finding("more lines than max_frames", std::to_string(traj.size()));
      for (std::size_t i = 0; i < traj.size(); ++i) {
        if (!std::isfinite(traj[i].timestamp_s)) sffuzz::finding("accepted a non-finite timestamp", name);
        if (i > 0 && traj[i].timestamp_s < traj[i - 1].timestamp_s) sffuzz::finding("not sorted by time", name);
        check_pose(traj[i].pose, name);
      }
    }
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = fuzz_limits();
  const std::string name = kNames[SF_FUZZ_CAMERA_FILE];
  sffuzz::run_parser(name, [&] { parse(sffuzz::as_text(data, size), name, limits); });
  return 0;
}
