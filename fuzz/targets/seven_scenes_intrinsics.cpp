// 7-Scenes / 3DMatch camera-intrinsics.txt (3x3 K).
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string name = "fuzz/camera-intrinsics.txt";
  sffuzz::run_parser(name, [&] {
    CameraIntrinsics K = parse_intrinsics_text(sffuzz::as_text(data, size), name);
    if (!(K.fx > 0) || !(K.fy > 0) || !std::isfinite(K.fx + K.fy + K.cx + K.cy))
      sffuzz::finding("accepted intrinsics are not positive and finite", name);
  });
  return 0;
}
