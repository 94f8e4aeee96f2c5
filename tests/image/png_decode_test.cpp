// PNG decoder tests: round trips against images written by libpng itself, and every way a
// capture's PNG can be wrong (truncated, corrupt, wrong format, absurd header).
#include <gtest/gtest.h>

#include <random>

#include "common/test_util.hpp"
#include "image/image_io.hpp"
#include "image/test_writers.hpp"
#include "scanforge/error.hpp"

namespace {
using namespace scanforge;
using sftest::encode_png_reference;
using sftest::PngSpec;

std::span<const std::uint8_t> span_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

std::vector<std::uint32_t> random_samples(std::size_t n, std::uint32_t max, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<std::uint32_t> d(0, max);
  std::vector<std::uint32_t> v(n);
  for (auto& x : v) x = d(rng);
  return v;
}

// Expects an Error of `kind` whose message contains every needle.
template <class F>
void expect_error(F&& f, ErrorKind kind, std::initializer_list<std::string> needles) {
  try {
    f();
    ADD_FAILURE() << "no error thrown";
  } catch (const Error& e) {
    EXPECT_EQ(int(e.kind()), int(kind)) << e.what();
    for (const auto& n : needles) EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << e.what() << " lacks " << n;
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "message must be one line";
  }
}

TEST(PngDecode, U16RoundTripKeepsEveryValueIncludingExtremes) {
  const int w = 7, h = 5;  // odd sizes: no accidental row alignment
  auto samples = random_samples(w * h, 65535, 1);
  samples[0] = 0;
  samples[1] = 65535;
  samples[2] = 0x0102;  // byte order check: big-endian in the file
  samples[3] = 0x0201;
  const std::string png = encode_png_reference({w, h, 16, PNG_COLOR_TYPE_GRAY, false}, samples);
  auto img = image::decode_png_u16(span_of(png), "mem.png", default_limits());
  ASSERT_EQ(img.width, w);
  ASSERT_EQ(img.height, h);
  ASSERT_EQ(img.pixels.size(), std::size_t(w * h));
  for (int i = 0; i < w * h; ++i) EXPECT_EQ(img.pixels[i], samples[i]) << "pixel " << i;
}

TEST(PngDecode, U16InterlacedRoundTrip) {
  const int w = 13, h = 11;
  auto samples = random_samples(w * h, 65535, 2);
  const std::string png = encode_png_reference({w, h, 16, PNG_COLOR_TYPE_GRAY, true}, samples);
  auto img = image::decode_png_u16(span_of(png), "adam7.png", default_limits());
  ASSERT_EQ(img.pixels.size(), samples.size());
  for (std::size_t i = 0; i < samples.size(); ++i) EXPECT_EQ(img.pixels[i], samples[i]);
}

TEST(PngDecode, U8RoundTrip) {
  const int w = 9, h = 4;
  auto samples = random_samples(w * h, 255, 3);
  const std::string png = encode_png_reference({w, h, 8, PNG_COLOR_TYPE_GRAY, false}, samples);
  auto img = image::decode_png_u8(span_of(png), "conf.png", default_limits());
  ASSERT_EQ(img.width, w);
  ASSERT_EQ(img.height, h);
  for (std::size_t i = 0; i < samples.size(); ++i) EXPECT_EQ(img.pixels[i], samples[i]);
}

TEST(PngDecode, ReadFromFileNamesThePath) {
  sftest::TempDir dir("sf-png");
  const std::vector<std::uint16_t> v = {1, 2, 3, 4, 5, 6};
  sftest::write_bytes(dir / "d.png", sftest::png_u16(3, 2, v));
  auto img = image::read_png_u16(dir / "d.png", default_limits());
  EXPECT_EQ(img.width, 3);
  EXPECT_EQ(img.height, 2);
  EXPECT_EQ(img.pixels, v);
  const std::string missing = (dir / "missing.png").string();
  expect_error([&] { image::read_png_u16(missing, default_limits()); }, ErrorKind::invalid_input, {missing});
  // An 8-bit file given to the 16-bit reader: the message names the file and its format.
  sftest::write_bytes(dir / "c.png", sftest::png_u8(3, 2, {0, 1, 2, 0, 1, 2}));
  const std::string c = (dir / "c.png").string();
  expect_error([&] { image::read_png_u16(c, default_limits()); }, ErrorKind::invalid_input, {c, "8-bit", "16-bit"});
}

TEST(PngDecode, RejectsEveryOtherFormatWithWhatTheFileIs) {
  struct Case {
    PngSpec spec;
    std::string what;
  };
  const std::vector<Case> cases = {
      {{4, 3, 8, PNG_COLOR_TYPE_GRAY}, "8-bit grayscale"},
      {{4, 3, 16, PNG_COLOR_TYPE_RGB}, "RGB"},
      {{4, 3, 8, PNG_COLOR_TYPE_RGB_ALPHA}, "RGBA"},
      {{4, 3, 8, PNG_COLOR_TYPE_GRAY_ALPHA}, "grayscale+alpha"},
      {{4, 3, 8, PNG_COLOR_TYPE_PALETTE}, "palette"},
      {{4, 3, 4, PNG_COLOR_TYPE_GRAY}, "4-bit"},
  };
  for (const auto& c : cases) {
    int ch = c.spec.color_type == PNG_COLOR_TYPE_RGB         ? 3
             : c.spec.color_type == PNG_COLOR_TYPE_RGB_ALPHA  ? 4
             : c.spec.color_type == PNG_COLOR_TYPE_GRAY_ALPHA ? 2
                                                              : 1;
    auto s = random_samples(std::size_t(c.spec.width * c.spec.height * ch), (1u << c.spec.bit_depth) - 1, 4);
    const std::string png = encode_png_reference(c.spec, s);
    expect_error([&] { image::decode_png_u16(span_of(png), "f16.png", default_limits()); }, ErrorKind::invalid_input,
                 {"f16.png", c.what});
  }
  // The 8-bit reader accepts only 8-bit single channel.
  for (const auto& c : std::vector<Case>{{{4, 3, 16, PNG_COLOR_TYPE_GRAY}, "16-bit grayscale"},
                                         {{4, 3, 8, PNG_COLOR_TYPE_PALETTE}, "palette"},
                                         {{4, 3, 8, PNG_COLOR_TYPE_GRAY_ALPHA}, "grayscale+alpha"},
                                         {{4, 3, 2, PNG_COLOR_TYPE_GRAY}, "2-bit"},
                                         {{4, 3, 8, PNG_COLOR_TYPE_RGB}, "RGB"}}) {
    int ch = c.spec.color_type == PNG_COLOR_TYPE_RGB ? 3 : c.spec.color_type == PNG_COLOR_TYPE_GRAY_ALPHA ? 2 : 1;
    auto s = random_samples(std::size_t(c.spec.width * c.spec.height * ch), (1u << c.spec.bit_depth) - 1, 5);
    const std::string png = encode_png_reference(c.spec, s);
    expect_error([&] { image::decode_png_u8(span_of(png), "f8.png", default_limits()); }, ErrorKind::invalid_input,
                 {"f8.png", c.what});
  }
}

TEST(PngDecode, EveryTruncationIsAnErrorNamingTheFile) {
  const int w = 16, h = 12;
  auto samples = random_samples(w * h, 65535, 6);
  const std::string png = encode_png_reference({w, h, 16, PNG_COLOR_TYPE_GRAY, false}, samples);
  for (std::size_t len = 0; len < png.size(); ++len) {
    const std::string cut = png.substr(0, len);
    expect_error([&] { image::decode_png_u16(span_of(cut), "cut.png", default_limits()); }, ErrorKind::invalid_input,
                 {"cut.png", "corrupt or truncated PNG"});
  }
}

TEST(PngDecode, CorruptBytesAreAnErrorNeverACrash) {
  const int w = 16, h = 12;
  auto samples = random_samples(w * h, 65535, 7);
  const std::string png = encode_png_reference({w, h, 16, PNG_COLOR_TYPE_GRAY, false}, samples);
  // Flip one byte at every position past the signature: a critical-chunk CRC (or the IHDR
  // checks) must catch each one, except in the ancillary/IEND trailer where libpng may ignore it.
  std::size_t errors = 0;
  for (std::size_t at = 8; at < png.size(); ++at) {
    std::string bad = png;
    bad[at] = char(bad[at] ^ 0x5a);
    try {
      auto img = image::decode_png_u16(span_of(bad), "bad.png", default_limits());
      // If accepted, it must at least be a well-formed image of the right format.
      EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * img.height);
    } catch (const Error& e) {
      ++errors;
      EXPECT_NE(std::string(e.what()).find("bad.png"), std::string::npos);
    }
  }
  EXPECT_GT(errors, (png.size() - 8) * 9 / 10);
  // Not a PNG at all.
  const std::string text = "this is not an image, just text of some length";
  expect_error([&] { image::decode_png_u16(span_of(text), "text.png", default_limits()); }, ErrorKind::invalid_input,
               {"text.png", "not a PNG"});
}

TEST(PngDecode, HugeHeaderIsRefusedBeforeAllocating) {
  const std::string png = sftest::png_u16(4, 4, std::vector<std::uint16_t>(16, 7));
  // 1,000,000 x 1,000,000 16-bit would be 2 TB: the size check must come first.
  const std::string huge = sftest::patch_png_size(png, 1000000, 1000000);
  expect_error([&] { image::decode_png_u16(span_of(huge), "huge.png", default_limits()); }, ErrorKind::limit_exceeded,
               {"huge.png", "max_image_side"});
  // Within the side limit but over the pixel count.
  const std::string wide = sftest::patch_png_size(png, 16000, 16000);
  expect_error([&] { image::decode_png_u16(span_of(wide), "wide.png", default_limits()); }, ErrorKind::limit_exceeded,
               {"wide.png", "max_image_pixels"});
  // PNG's own format maximum (2^31 - 1) also comes back as our limit.
  const std::string max = sftest::patch_png_size(png, 0x7fffffff, 1);
  expect_error([&] { image::decode_png_u16(span_of(max), "max.png", default_limits()); }, ErrorKind::limit_exceeded,
               {"max.png"});
  // Custom limits apply to real images too.
  Limits small = default_limits();
  small.max_image_pixels = 15;
  expect_error([&] { image::decode_png_u16(span_of(png), "small.png", small); }, ErrorKind::limit_exceeded,
               {"small.png", "max_image_pixels"});
  small = default_limits();
  small.max_image_side = 3;
  expect_error([&] { image::decode_png_u16(span_of(png), "side.png", small); }, ErrorKind::limit_exceeded,
               {"side.png", "max_image_side"});
}

TEST(PngDecode, ZeroSizedHeaderIsCorrupt) {
  const std::string png = sftest::png_u16(4, 4, std::vector<std::uint16_t>(16, 7));
  const std::string zero = sftest::patch_png_size(png, 0, 4);
  expect_error([&] { image::decode_png_u16(span_of(zero), "zero.png", default_limits()); }, ErrorKind::invalid_input,
               {"zero.png"});
}

}  // namespace
