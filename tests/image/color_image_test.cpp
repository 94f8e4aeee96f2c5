// Colour image decoding: PNG of every colour type to 8-bit RGB, and JPEG (libjpeg-turbo), checked
// against images written by the reference libraries (libpng through test_writers.hpp, libjpeg's
// own compressor here), never against our own encoder alone.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "common/test_util.hpp"
#include "image/image_io.hpp"
#include "image/test_writers.hpp"
#include "scanforge/error.hpp"

using namespace scanforge;
using namespace scanforge::image;

namespace {

std::span<const std::uint8_t> bytes_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

/// A smooth test picture of w x h pixels at (x, y): red along x, green along y, blue a diagonal wave.
std::array<double, 3> picture_at(double x, double y, int w, int h) {
  return {255.0 * x / std::max(1, w - 1), 255.0 * y / std::max(1, h - 1), 127.5 + 127 * std::sin(0.05 * (x + y))};
}
std::array<std::uint8_t, 3> picture(int x, int y, int w, int h) {
  const auto p = picture_at(x, y, w, h);
  return {std::uint8_t(p[0]), std::uint8_t(p[1]), std::uint8_t(p[2])};
}

/// A JPEG of the test picture written by libjpeg's own compressor (`components` 3: RGB, 1: grey).
std::string reference_jpeg(int w, int h, int quality, int components = 3, bool progressive = false) {
  return sftest::encode_jpeg_reference(w, h, components, quality, progressive,
                                       [&](int x, int y, int k) { return picture(x, y, w, h)[std::size_t(k)]; });
}

/// Mean absolute difference from the picture of `stored_w` x `stored_h` that `img` decodes,
/// possibly scaled down (a decoded pixel's centre maps back to (x + 0.5) / s - 0.5).
double mean_abs_error(const ImageRgb8& img, int channels = 3, int stored_w = 0, int stored_h = 0) {
  if (!stored_w) stored_w = img.width, stored_h = img.height;
  const double s = double(img.width) / stored_w;
  double sum = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) {
      const auto p = picture_at((x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5, stored_w, stored_h);
      for (int k = 0; k < channels; ++k) sum += std::abs(double(img.pixels[std::size_t(y) * img.width + x][k]) - p[k]);
    }
  return sum / (double(img.width) * img.height * channels);
}

using sftest::error_of;

}  // namespace

TEST(ColorImage, RgbPngRoundTripIsExact) {
  std::mt19937 rng(7);
  ImageRgb8 img;
  img.width = 37;
  img.height = 23;
  img.pixels.resize(std::size_t(img.width) * img.height);
  for (auto& p : img.pixels)
    for (auto& c : p) c = std::uint8_t(rng() & 0xFF);
  const std::string png = encode_png_rgb8(img);
  const ImageRgb8 back = decode_png_rgb8(bytes_of(png), "x.png", default_limits());
  ASSERT_EQ(back.width, img.width);
  ASSERT_EQ(back.height, img.height);
  EXPECT_EQ(back.pixels, img.pixels);
}

TEST(ColorImage, EveryPngColourTypeDecodesToRgb) {
  const int w = 9, h = 5;
  struct Case {
    int color_type, bit_depth;
  };
  for (Case c : {Case{PNG_COLOR_TYPE_GRAY, 8}, Case{PNG_COLOR_TYPE_GRAY, 16}, Case{PNG_COLOR_TYPE_GRAY, 4},
                 Case{PNG_COLOR_TYPE_GRAY_ALPHA, 8}, Case{PNG_COLOR_TYPE_RGB, 8}, Case{PNG_COLOR_TYPE_RGB, 16},
                 Case{PNG_COLOR_TYPE_RGB_ALPHA, 8}, Case{PNG_COLOR_TYPE_PALETTE, 8}}) {
    SCOPED_TRACE("colour type " + std::to_string(c.color_type) + ", " + std::to_string(c.bit_depth) + " bits");
    const int ch = sftest::png_channels(c.color_type);
    const std::uint32_t maxv = (1u << c.bit_depth) - 1;
    std::vector<std::uint32_t> samples(std::size_t(w) * h * ch);
    for (std::size_t i = 0; i < samples.size(); ++i) samples[i] = std::uint32_t((i * 37) % (maxv + 1));
    const std::string png = sftest::encode_png_reference({w, h, c.bit_depth, c.color_type, false}, samples);
    const ImageRgb8 img = decode_png_rgb8(bytes_of(png), "c.png", default_limits());
    ASSERT_EQ(img.width, w);
    ASSERT_EQ(img.height, h);
    for (std::size_t px = 0; px < img.pixels.size(); ++px) {
      // The expected 8-bit value of sample s (a grey palette maps index i to grey level i).
      auto to8 = [&](std::uint32_t s) {
        if (c.bit_depth == 16) return std::uint32_t(s >> 8);
        if (c.bit_depth < 8 && c.color_type != PNG_COLOR_TYPE_PALETTE) return s * 255 / maxv;
        return s;
      };
      const bool grey = c.color_type == PNG_COLOR_TYPE_GRAY || c.color_type == PNG_COLOR_TYPE_GRAY_ALPHA ||
                        c.color_type == PNG_COLOR_TYPE_PALETTE;
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t s = samples[px * ch + (grey ? 0 : k)];
        ASSERT_EQ(img.pixels[px][k], to8(s)) << "pixel " << px << " channel " << k;
      }
    }
  }
}

TEST(ColorImage, JpegDecodesCloseToTheReferencePicture) {
  for (bool progressive : {false, true}) {
    const std::string jpg = reference_jpeg(160, 120, 95, 3, progressive);
    const ImageRgb8 img = decode_jpeg_rgb8(bytes_of(jpg), "a.jpg", default_limits());
    ASSERT_EQ(img.width, 160);
    ASSERT_EQ(img.height, 120);
    EXPECT_LT(mean_abs_error(img), 3.0) << (progressive ? "progressive" : "baseline");
  }
  // Greyscale JPEGs come back as grey RGB.
  const std::string grey = reference_jpeg(64, 48, 95, 1);
  const ImageRgb8 g = decode_jpeg_rgb8(bytes_of(grey), "g.jpg", default_limits());
  for (const auto& p : g.pixels) ASSERT_TRUE(p[0] == p[1] && p[1] == p[2]);
  EXPECT_LT(mean_abs_error(g, 1), 3.0);
}

TEST(ColorImage, JpegScaledDecodeKeepsAtLeastTheWidthAsked) {
  const std::string jpg = reference_jpeg(640, 480, 92);
  struct Case {
    int min_width, expect_width;
  };
  for (Case c : {Case{0, 640}, Case{600, 640}, Case{320, 320}, Case{300, 320}, Case{160, 160}, Case{81, 160},
                 Case{80, 80}, Case{10, 80}}) {
    double scale = 0;
    const ImageRgb8 img = decode_jpeg_rgb8(bytes_of(jpg), "s.jpg", default_limits(), c.min_width, &scale);
    EXPECT_EQ(img.width, c.expect_width) << "min width " << c.min_width;
    EXPECT_EQ(img.height, c.expect_width * 3 / 4);
    EXPECT_DOUBLE_EQ(scale, c.expect_width / 640.0);
    EXPECT_LT(mean_abs_error(img, 3, 640, 480), 4.0) << "min width " << c.min_width;
  }
}

TEST(ColorImage, BadJpegsAreRefusedNamingTheFile) {
  const std::string jpg = reference_jpeg(96, 64, 90);
  // Cut anywhere past the header: truncation must be an error, not a grey bottom half.
  for (std::size_t keep : {std::size_t(2), std::size_t(40), jpg.size() / 2, jpg.size() - 3}) {
    const std::string cut = jpg.substr(0, keep);
    const std::string msg = error_of([&] { decode_jpeg_rgb8(bytes_of(cut), "cut.jpg", default_limits()); });
    EXPECT_NE(msg.find("cut.jpg: corrupt or truncated JPEG"), std::string::npos) << keep << " bytes: " << msg;
  }
  // A header whose frame size is over the limits: refused before any pixel buffer exists.
  Limits small = default_limits();
  small.max_image_pixels = 1000;
  const std::string msg = error_of([&] { decode_jpeg_rgb8(bytes_of(jpg), "big.jpg", small); });
  EXPECT_NE(msg.find("big.jpg: image is 96x64"), std::string::npos) << msg;
  EXPECT_NE(msg.find("max_image_pixels"), std::string::npos) << msg;
}

TEST(ColorImage, ReadColorImageGoesBySignatureNotExtension) {
  sftest::TempDir dir("colorimg");
  const std::string jpg = reference_jpeg(40, 30, 90);
  sftest::write_bytes(dir / "looks-like.png", jpg);  // a JPEG with the wrong extension
  const ImageRgb8 a = read_color_image(dir / "looks-like.png", default_limits());
  EXPECT_EQ(a.width, 40);
  ImageRgb8 rgb;
  rgb.width = 4;
  rgb.height = 2;
  rgb.pixels.assign(8, {1, 2, 3});
  sftest::write_bytes(dir / "p.jpg", encode_png_rgb8(rgb));  // a PNG named .jpg
  double scale = 0;
  const ImageRgb8 b = read_color_image(dir / "p.jpg", default_limits(), 100, &scale);
  EXPECT_EQ(b.pixels, rgb.pixels);
  EXPECT_EQ(scale, 1.0);
  sftest::write_bytes(dir / "text.jpg", "hello, not an image");
  const std::string msg = error_of([&] { read_color_image(dir / "text.jpg", default_limits()); });
  EXPECT_NE(msg.find("text.jpg: not a colour image"), std::string::npos) << msg;
  const std::string missing = error_of([&] { read_color_image(dir / "none.jpg", default_limits()); });
  EXPECT_NE(missing.find("none.jpg"), std::string::npos) << missing;
}
