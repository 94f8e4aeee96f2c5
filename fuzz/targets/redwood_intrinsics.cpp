// Redwood / Open3D camera intrinsics JSON ("intrinsic_matrix" column-major, "width", "height").
#include "capture/capture_internal.hpp"
#include "fuzz/fuzz_common.hpp"

using namespace scanforge;
using namespace scanforge::capture_detail;

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const Limits limits = default_limits();
  const std::string name = "fuzz/camera_primesense.json";
  sffuzz::run_parser(name, [&] {
    RedwoodIntrinsics r = parse_redwood_intrinsics_text(sffuzz::as_text(data, size), name, limits);
    if (!(r.K.fx > 0) || !(r.K.fy > 0) || !std::isfinite(r.K.fx + r.K.fy + r.K.cx + r.K.cy))
      sffuzz::finding("accepted intrinsics are not positive and finite", name);
    if (r.width < 0 || r.height < 0 || r.width > limits.max_image_side || r.height > limits.max_image_side)
      sffuzz::finding("accepted an image size outside the limits", std::to_string(r.width) + "x" + std::to_string(r.height));
  });
  return 0;
}
