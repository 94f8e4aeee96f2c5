// EXR depth decoder tests: round trips against files written by OpenEXR itself (HALF and FLOAT,
// scanline and tiled, R / Y / single channel, offset data windows) and broken files.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "common/test_util.hpp"
#include "image/image_io.hpp"
#include "image/test_writers.hpp"
#include "scanforge/error.hpp"

namespace {
using namespace scanforge;
using sftest::ExrSpec;

std::span<const std::uint8_t> span_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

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

std::vector<float> depth_values(int w, int h, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> d(0.1f, 5.0f);
  std::vector<float> v(std::size_t(w) * h);
  for (auto& x : v) x = d(rng);
  return v;
}

TEST(ExrDecode, HalfAndFloatRoundTrip) {
  sftest::TempDir dir("sf-exr");
  const int w = 6, h = 9;  // portrait, like Record3D
  auto v = depth_values(w, h, 1);
  v[0] = std::numeric_limits<float>::quiet_NaN();  // Record3D's "no reading"
  v[1] = 0.0f;
  for (Imf::PixelType type : {Imf::HALF, Imf::FLOAT}) {
    for (Imf::Compression comp : {Imf::NO_COMPRESSION, Imf::ZIP_COMPRESSION, Imf::PIZ_COMPRESSION}) {
      ExrSpec s;
      s.width = w;
      s.height = h;
      s.type = type;
      s.compression = comp;
      const auto path = dir / ("d" + std::to_string(int(type)) + "_" + std::to_string(int(comp)) + ".exr");
      sftest::write_exr_reference(path, s, v);
      auto img = image::read_exr_depth(path, default_limits());
      ASSERT_EQ(img.width, w);
      ASSERT_EQ(img.height, h);
      ASSERT_EQ(img.pixels.size(), v.size());
      EXPECT_TRUE(std::isnan(img.pixels[0]));
      for (std::size_t i = 1; i < v.size(); ++i) {
        // HALF keeps 11 significant bits: relative error <= 2^-11.
        const float expect = type == Imf::HALF ? float(half(v[i])) : v[i];
        EXPECT_EQ(img.pixels[i], expect) << "pixel " << i;
        EXPECT_NEAR(img.pixels[i], v[i], std::abs(v[i]) * (1.0f / 2048));
      }
    }
  }
}

TEST(ExrDecode, ChannelChoiceAndOffsetDataWindowAndTiles) {
  sftest::TempDir dir("sf-exr");
  const int w = 5, h = 7;
  auto v = depth_values(w, h, 2);
  struct Case {
    std::vector<std::string> channels;
    bool tiled;
    int ox, oy;
  };
  for (const Case& c : std::vector<Case>{{{"R", "G", "B"}, false, 0, 0},
                                         {{"Y"}, false, -3, 10},
                                         {{"depth"}, true, 100, -50},
                                         {{"R"}, true, 0, 0}}) {
    ExrSpec s;
    s.width = w;
    s.height = h;
    s.channels = c.channels;
    s.type = Imf::FLOAT;
    s.tiled = c.tiled;
    s.origin_x = c.ox;
    s.origin_y = c.oy;
    const auto path = dir / (c.channels[0] + (c.tiled ? "_t" : "") + ".exr");
    sftest::write_exr_reference(path, s, v);
    auto img = image::read_exr_depth(path, default_limits());
    ASSERT_EQ(img.width, w);
    ASSERT_EQ(img.height, h);
    EXPECT_EQ(img.pixels, v) << path;
  }
}

TEST(ExrDecode, RejectsAmbiguousOrWrongChannels) {
  sftest::TempDir dir("sf-exr");
  auto v = depth_values(3, 3, 3);
  ExrSpec two;
  two.width = two.height = 3;
  two.channels = {"A", "B"};
  sftest::write_exr_reference(dir / "two.exr", two, v);
  const std::string p2 = (dir / "two.exr").string();
  expect_error([&] { image::read_exr_depth(p2, default_limits()); }, ErrorKind::invalid_input, {p2, "A, B"});
  ExrSpec u;
  u.width = u.height = 3;
  u.type = Imf::UINT;
  sftest::write_exr_reference(dir / "uint.exr", u, v);
  const std::string pu = (dir / "uint.exr").string();
  expect_error([&] { image::read_exr_depth(pu, default_limits()); }, ErrorKind::invalid_input, {pu, "UINT"});
}

TEST(ExrDecode, EveryTruncationIsAnErrorNamingTheFile) {
  sftest::TempDir dir("sf-exr");
  ExrSpec s;
  s.width = 8;
  s.height = 40;  // several ZIP chunks (16 lines each)
  sftest::write_exr_reference(dir / "d.exr", s, depth_values(8, 40, 4));
  const std::string bytes = sftest::read_bytes(dir / "d.exr");
  for (std::size_t len = 0; len < bytes.size(); ++len) {
    const std::string cut = bytes.substr(0, len);
    expect_error([&] { image::decode_exr_depth(span_of(cut), "cut.exr", default_limits()); }, ErrorKind::invalid_input,
                 {"cut.exr"});
  }
}

TEST(ExrDecode, CorruptBytesAreAnErrorNeverACrash) {
  sftest::TempDir dir("sf-exr");
  ExrSpec s;
  s.width = 8;
  s.height = 20;
  sftest::write_exr_reference(dir / "d.exr", s, depth_values(8, 20, 5));
  const std::string bytes = sftest::read_bytes(dir / "d.exr");
  // OpenEXR has no checksums, so some flips decode to other values; none may crash or
  // escape as anything but scanforge::Error.
  for (std::size_t at = 0; at < bytes.size(); ++at) {
    std::string bad = bytes;
    bad[at] = char(bad[at] ^ 0xff);
    try {
      auto img = image::decode_exr_depth(span_of(bad), "bad.exr", default_limits());
      EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * img.height);
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.exr"), std::string::npos) << e.what();
    }
  }
  const std::string text = "not an exr file at all";
  expect_error([&] { image::decode_exr_depth(span_of(text), "text.exr", default_limits()); }, ErrorKind::invalid_input,
               {"text.exr", "not an OpenEXR"});
}

TEST(ExrDecode, HugeDataWindowIsRefusedBeforeAllocating) {
  sftest::TempDir dir("sf-exr");
  // A header claiming 20000 x 300000 pixels; the file itself is only the header and offsets.
  {
    Imath::Box2i dw(Imath::V2i(0, 0), Imath::V2i(19999, 299999));
    Imf::Header header(dw, dw);
    header.channels().insert("R", Imf::Channel(Imf::HALF));
    header.compression() = Imf::ZIP_COMPRESSION;
    Imf::OutputFile out((dir / "huge.exr").c_str(), header);
  }
  const std::string p = (dir / "huge.exr").string();
  expect_error([&] { image::read_exr_depth(p, default_limits()); }, ErrorKind::limit_exceeded, {p, "max_image_side"});
  // Small real image against small limits.
  ExrSpec s;
  s.width = 6;
  s.height = 4;
  sftest::write_exr_reference(dir / "small.exr", s, depth_values(6, 4, 6));
  Limits L = default_limits();
  L.max_image_pixels = 23;
  const std::string ps = (dir / "small.exr").string();
  expect_error([&] { image::read_exr_depth(ps, L); }, ErrorKind::limit_exceeded, {ps, "max_image_pixels"});
}

TEST(ExrDecode, HugeAttributeSizeIsRefusedBeforeAllocating) {
  sftest::TempDir dir("sf-exr");
  ExrSpec s;
  s.width = 4;
  s.height = 4;
  sftest::write_exr_reference(dir / "d.exr", s, depth_values(4, 4, 7));
  std::string bytes = sftest::read_bytes(dir / "d.exr");
  // The "channels" attribute: name\0 type\0 then its int32 size, little-endian.
  const std::string key = std::string("channels") + '\0' + "chlist" + '\0';
  const std::size_t at = bytes.find(key);
  ASSERT_NE(at, std::string::npos);
  const std::size_t size_at = at + key.size();
  bytes[size_at] = char(0xff);
  bytes[size_at + 1] = char(0xff);
  bytes[size_at + 2] = char(0xff);
  bytes[size_at + 3] = char(0x7f);  // 2^31 - 1 bytes claimed by a 300-byte file
  expect_error([&] { image::decode_exr_depth(span_of(bytes), "attr.exr", default_limits()); }, ErrorKind::invalid_input,
               {"attr.exr", "channels"});
}

TEST(ExrDecode, IdManifestIsRefusedBeforeOpenExrUnpacksIt) {
  // The fuzzed 176-byte file (fuzz/regressions/exr_depth) that took 4 s and 275 MB under ASan:
  // a 4-byte ID manifest. Refused with its name, quickly.
  const std::string bytes =
      sftest::read_bytes(sftest::source_dir() / "fuzz/regressions/exr_depth/idmanifest-4s-275MB.exr");
  ASSERT_EQ(bytes.size(), 176u);
  expect_error([&] { image::decode_exr_depth(span_of(bytes), "manifest.exr", default_limits()); },
               ErrorKind::invalid_input, {"manifest.exr", "ID manifest"});
}

}  // namespace
