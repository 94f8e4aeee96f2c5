// Record3D depth EXR (one HALF or FLOAT channel, any compression OpenEXR reads).
#include "fuzz/fuzz_common.hpp"
#include "image/image_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // Lower image limits than the defaults (8192 x 8192): a few-KB file whose header claims
  // 8000 x 8000 pixels is a valid "within the limits" case, but decoding it costs ~0.1 s of
  // filling 256 MB, which starves the campaign (91 exec/s). The limit checks are the same code
  // and stay reachable with small inputs.
  static const scanforge::Limits limits = [] {
    scanforge::Limits l = scanforge::default_limits();
    l.max_image_side = 4096;
    l.max_image_pixels = std::size_t(1) << 20;
    return l;
  }();
  const std::string name = "fuzz/0.exr";
  sffuzz::run_parser(name, [&] {
    auto img = scanforge::image::decode_exr_depth(std::span(data, size), name, limits);
    if (img.width <= 0 || img.height <= 0 || img.pixels.size() != std::size_t(img.width) * std::size_t(img.height))
      sffuzz::finding("decoded image size does not match its pixels", std::to_string(img.width));
  });
  return 0;
}
