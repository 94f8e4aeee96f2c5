// Redwood / Open3D trajectory .log (per entry "i j n" then a 4x4 camera-to-world matrix).
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = [] {
    Limits l = default_limits();
    l.max_frames = 20000;  // the limit path is reachable with small inputs
    return l;
  }();
  const std::string name = "fuzz/trajectory.log";
  sffuzz::run_parser(name, [&] {
    auto poses = parse_redwood_log_text(sffuzz::as_text(data, size), name, limits);
    if (poses.size() > limits.max_frames) sffuzz::finding("more entries than max_frames", std::to_string(poses.size()));
    for (const RedwoodPose& p : poses) {
      if (p.bad) continue;
      const Rigid3d& T = p.T_world_camera;
      if (!std::isfinite(T.t.x + T.t.y + T.t.z)) sffuzz::finding("accepted pose has a non-finite translation", name);
      for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j)
          if (!std::isfinite(T.R.m[i][j])) sffuzz::finding("accepted pose has a non-finite rotation", name);
    }
  });
  return 0;
}
