// Colour images (Record3D rgb/N.jpg, 7-Scenes frame-N.color.jpg|png, ...): JPEG or PNG by
// signature, decoded to 8-bit RGB, at full size and scaled down (the colour pass asks for about
// twice the depth map's width; the first byte picks the width asked for here).
#include <span>

#include "fuzz/fuzz_common.hpp"
#include "image/image_io.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  static const scanforge::Limits limits = [] {
    scanforge::Limits l = scanforge::default_limits();
    l.max_image_pixels = std::size_t(4096) * 4096;  // keep each run's allocation small
    return l;
  }();
  const std::string name = "fuzz/color.jpg";
  const int min_width = size ? int(data[0] % 4) * 64 : 0;  // 0 = full size, else 64, 128, 192
  sffuzz::run_parser(name, [&] {
    const auto bytes = std::span(data, size);
    double scale = 0;
    const auto img = scanforge::image::decode_color_image(bytes, name, limits, min_width, &scale);
    if (img.width <= 0 || img.height <= 0 || img.pixels.size() != std::size_t(img.width) * std::size_t(img.height))
      sffuzz::finding("decoded image size does not match its pixels", std::to_string(img.width));
    if (!(scale > 0 && scale <= 1)) sffuzz::finding("decode scale outside (0, 1]", std::to_string(scale));
  });
  return 0;
}
