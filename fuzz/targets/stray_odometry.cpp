// Stray Scanner odometry.csv, parsed and turned into poses as open_stray does.
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = [] {
    Limits l = default_limits();
    l.max_frames = 100000;  // the limit path is reachable with small inputs
    return l;
  }();
  const std::string name = "fuzz/odometry.csv";
  sffuzz::run_parser(name, [&] {
    auto rows = parse_odometry_text(sffuzz::as_text(data, size), name, limits);
    if (rows.size() > limits.max_frames) sffuzz::finding("more rows than max_frames", std::to_string(rows.size()));
    for (const OdometryRow& r : rows) {
      PoseResult p = pose_from_quaternion(r.qx, r.qy, r.qz, r.qw, r.x, r.y, r.z);
      if (!p.bad) {
        for (int i = 0; i < 3; ++i)
          for (int j = 0; j < 3; ++j)
            if (!std::isfinite(p.T.R.m[i][j])) sffuzz::finding("accepted pose has a non-finite rotation", name);
      }
    }
  });
  return 0;
}
