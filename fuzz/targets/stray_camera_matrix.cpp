// Stray Scanner camera_matrix.csv (3x3 K).
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string name = "fuzz/camera_matrix.csv";
  sffuzz::run_parser(name, [&] {
    Mat3d K = parse_camera_matrix_text(sffuzz::as_text(data, size), name);
    if (!(K.m[0][0] > 0) || !(K.m[1][1] > 0) || !std::isfinite(K.m[0][2]) || !std::isfinite(K.m[1][2]))
      sffuzz::finding("accepted K is not a positive finite pinhole", name);
  });
  return 0;
}
