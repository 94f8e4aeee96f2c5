// Depth maps (Stray depth/*.png, 7-Scenes frame-*.depth.png): 16-bit grayscale PNG.
#include <span>

#include "fuzz/fuzz_common.hpp"
#include "image/image_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const scanforge::Limits limits = scanforge::default_limits();
  const std::string name = "fuzz/depth.png";
  sffuzz::run_parser(name, [&] {
    auto img = scanforge::image::decode_png_u16(std::span(data, size), name, limits);
    if (img.width <= 0 || img.height <= 0 || img.pixels.size() != std::size_t(img.width) * std::size_t(img.height))
      sffuzz::finding("decoded image size does not match its pixels", std::to_string(img.width));
  });
  return 0;
}
