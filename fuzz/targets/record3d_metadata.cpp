// Record3D metadata.json applied to a listing of depth files (ids 0-7 plus a far one, as
// exports with dropped frames have).
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = default_limits();
  static const std::vector<NumberedFile> depth = [] {
    std::vector<NumberedFile> v;
    for (long long id : {0LL, 1LL, 2LL, 3LL, 5LL, 7LL, 1000000LL})
      v.push_back({id, std::to_string(id), fs::path("fuzz/depth") / (std::to_string(id) + ".exr")});
    return v;
  }();
  const std::string name = "fuzz/metadata.json";
  sffuzz::run_parser(name, [&] {
    CaptureData d;
    apply_record3d_metadata(sffuzz::as_text(data, size), name, depth, limits, d);
    if (d.frames.size() != depth.size()) sffuzz::finding("frame count differs from the listing", name);
    if (!(d.source_width >= 1) || !(d.source_height >= 1)) sffuzz::finding("accepted a non-positive w/h", name);
    for (const ListedFrame& f : d.frames)
      if (!f.skip && (!std::isfinite(f.T_world_camera.t.x) || !(f.K.fx > 0)))
        sffuzz::finding("usable frame with a non-finite pose or bad K", name);
  });
  return 0;
}
