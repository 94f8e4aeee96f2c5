// Confidence maps (Stray confidence/*.png): 8-bit grayscale PNG.
#include <span>

#include "fuzz/fuzz_common.hpp"
#include "image/image_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const scanforge::Limits limits = scanforge::default_limits();
  const std::string name = "fuzz/confidence.png";
  sffuzz::run_parser(name, [&] {
    auto img = scanforge::image::decode_png_u8(std::span(data, size), name, limits);
    if (img.width <= 0 || img.height <= 0 || img.pixels.size() != std::size_t(img.width) * std::size_t(img.height))
      sffuzz::finding("decoded image size does not match its pixels", std::to_string(img.width));
  });
  return 0;
}
