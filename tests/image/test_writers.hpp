#pragma once
// Test-only image writers: PNG through libpng directly and EXR through OpenEXR directly, so the
// decoders are checked against the reference libraries, never against our own encoders.
// Header-only so that tests/image and tests/capture can both use it.
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfOutputFile.h>
#include <ImfTiledOutputFile.h>
#include <ImfTileDescription.h>
#include <half.h>
#include <png.h>

#include <cstdio>  // jpeglib.h needs FILE and size_t first
#include <jpeglib.h>

#include <array>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

namespace sftest {

struct PngSpec {
  int width = 0, height = 0;
  int bit_depth = 16;                     // 1, 2, 4, 8, 16
  int color_type = PNG_COLOR_TYPE_GRAY;   // PNG_COLOR_TYPE_*
  bool interlaced = false;
};

inline int png_channels(int color_type) {
  switch (color_type) {
    case PNG_COLOR_TYPE_GRAY_ALPHA: return 2;
    case PNG_COLOR_TYPE_RGB: return 3;
    case PNG_COLOR_TYPE_RGB_ALPHA: return 4;
    default: return 1;
  }
}

/// The libpng part alone (setjmp frame with no C++ objects of its own). False on failure.
inline bool png_write_rows(const PngSpec& s, png_bytep* rows, std::string* out) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(
      png, out,
      [](png_structp p, png_bytep data, png_size_t n) {
        static_cast<std::string*>(png_get_io_ptr(p))->append(reinterpret_cast<const char*>(data), n);
      },
      [](png_structp) {});
  png_set_IHDR(png, info, png_uint_32(s.width), png_uint_32(s.height), s.bit_depth, s.color_type,
               s.interlaced ? PNG_INTERLACE_ADAM7 : PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
               PNG_FILTER_TYPE_DEFAULT);
  png_color palette[256];
  if (s.color_type == PNG_COLOR_TYPE_PALETTE) {
    const int n = 1 << s.bit_depth;
    for (int i = 0; i < n; ++i) {
      const png_byte g = png_byte(i * 255 / (n - 1));
      palette[i] = {g, g, g};
    }
    png_set_PLTE(png, info, palette, n);
  }
  png_write_info(png, info);
  png_write_image(png, rows);
  png_write_end(png, nullptr);
  png_destroy_write_struct(&png, &info);
  return true;
}

/// Encodes `samples` (row-major, channels * width * height values, each < 2^bit_depth) as PNG.
/// For palette images the samples are indices and a grey palette is written.
inline std::string encode_png_reference(const PngSpec& s, const std::vector<std::uint32_t>& samples) {
  const int channels = png_channels(s.color_type);
  if (samples.size() != std::size_t(s.width) * s.height * channels) throw std::runtime_error("bad sample count");
  // Pack rows by hand (big-endian 16-bit, MSB-first sub-byte), as the PNG spec stores them.
  const std::size_t bits_per_row = std::size_t(s.width) * channels * s.bit_depth;
  const std::size_t rowbytes = (bits_per_row + 7) / 8;
  std::vector<std::vector<png_byte>> rows(std::size_t(s.height), std::vector<png_byte>(rowbytes, 0));
  for (int y = 0; y < s.height; ++y) {
    for (int i = 0; i < s.width * channels; ++i) {
      std::uint32_t v = samples[std::size_t(y) * s.width * channels + i];
      auto& row = rows[std::size_t(y)];
      if (s.bit_depth == 16) {
        row[2 * i] = png_byte(v >> 8);
        row[2 * i + 1] = png_byte(v & 0xff);
      } else if (s.bit_depth == 8) {
        row[i] = png_byte(v);
      } else {
        std::size_t bit = std::size_t(i) * s.bit_depth;
        row[bit / 8] |= png_byte(v << (8 - s.bit_depth - bit % 8));
      }
    }
  }
  std::vector<png_bytep> ptrs;
  for (auto& r : rows) ptrs.push_back(r.data());
  std::string out;
  if (!png_write_rows(s, ptrs.data(), &out)) throw std::runtime_error("libpng write failed");
  return out;
}

/// A JPEG written by libjpeg's own compressor: `components` 3 (RGB) or 1 (grey) samples
/// sample(x, y, channel), at `quality`, baseline or progressive.
inline std::string encode_jpeg_reference(int w, int h, int components, int quality, bool progressive,
                                         const std::function<std::uint8_t(int, int, int)>& sample) {
  jpeg_compress_struct c;
  jpeg_error_mgr err;
  c.err = jpeg_std_error(&err);
  jpeg_create_compress(&c);
  unsigned char* buf = nullptr;
  unsigned long size = 0;
  jpeg_mem_dest(&c, &buf, &size);
  c.image_width = unsigned(w);
  c.image_height = unsigned(h);
  c.input_components = components;
  c.in_color_space = components == 3 ? JCS_RGB : JCS_GRAYSCALE;
  jpeg_set_defaults(&c);
  jpeg_set_quality(&c, quality, TRUE);
  if (progressive) jpeg_simple_progression(&c);
  jpeg_start_compress(&c, TRUE);
  std::vector<unsigned char> row(std::size_t(w) * components);
  while (c.next_scanline < c.image_height) {
    const int y = int(c.next_scanline);
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < components; ++k) row[std::size_t(x) * components + k] = sample(x, y, k);
    JSAMPROW r = row.data();
    jpeg_write_scanlines(&c, &r, 1);
  }
  jpeg_finish_compress(&c);
  jpeg_destroy_compress(&c);
  std::string out(reinterpret_cast<const char*>(buf), size);
  std::free(buf);
  return out;
}

inline std::string png_u16(int w, int h, const std::vector<std::uint16_t>& v) {
  return encode_png_reference({w, h, 16, PNG_COLOR_TYPE_GRAY, false}, std::vector<std::uint32_t>(v.begin(), v.end()));
}
inline std::string png_u8(int w, int h, const std::vector<std::uint8_t>& v) {
  return encode_png_reference({w, h, 8, PNG_COLOR_TYPE_GRAY, false}, std::vector<std::uint32_t>(v.begin(), v.end()));
}

inline void write_bytes(const std::filesystem::path& p, const std::string& bytes) {
  std::filesystem::create_directories(p.parent_path());
  std::ofstream f(p, std::ios::binary);
  f.write(bytes.data(), std::streamsize(bytes.size()));
  if (!f) throw std::runtime_error("cannot write " + p.string());
}
inline std::string read_bytes(const std::filesystem::path& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>());
}

struct ExrSpec {
  int width = 0, height = 0;
  int origin_x = 0, origin_y = 0;        // data window origin
  std::vector<std::string> channels = {"R"};
  Imf::PixelType type = Imf::HALF;
  Imf::Compression compression = Imf::ZIP_COMPRESSION;
  bool tiled = false;
};

/// Writes an EXR file whose every channel holds `values` (row-major, width*height).
inline void write_exr_reference(const std::filesystem::path& path, const ExrSpec& s, const std::vector<float>& values) {
  std::filesystem::create_directories(path.parent_path());
  Imath::Box2i dw(Imath::V2i(s.origin_x, s.origin_y), Imath::V2i(s.origin_x + s.width - 1, s.origin_y + s.height - 1));
  Imf::Header header(dw, dw);
  header.compression() = s.compression;
  for (const auto& c : s.channels) header.channels().insert(c, Imf::Channel(s.type));
  std::vector<half> hv(values.begin(), values.end());
  std::vector<float> fv = values;
  std::vector<std::uint32_t> uv(values.size());
  for (std::size_t i = 0; i < values.size(); ++i) uv[i] = std::uint32_t(values[i] < 0 ? 0 : values[i]);
  Imf::FrameBuffer fb;
  for (const auto& c : s.channels) {
    const void* base = s.type == Imf::HALF    ? static_cast<const void*>(hv.data())
                       : s.type == Imf::FLOAT ? static_cast<const void*>(fv.data())
                                              : static_cast<const void*>(uv.data());
    std::size_t elem = s.type == Imf::HALF ? sizeof(half) : 4;
    fb.insert(c, Imf::Slice::Make(s.type, base, dw, elem, elem * std::size_t(s.width)));
  }
  if (s.tiled) {
    header.setTileDescription(Imf::TileDescription(4, 4, Imf::ONE_LEVEL));
    Imf::TiledOutputFile out(path.c_str(), header);
    out.setFrameBuffer(fb);
    out.writeTiles(0, out.numXTiles() - 1, 0, out.numYTiles() - 1);
  } else {
    Imf::OutputFile out(path.c_str(), header);
    out.setFrameBuffer(fb);
    out.writePixels(s.height);
  }
}

/// PNG CRC-32 (ISO 3309), written here so tests can forge headers with valid checksums.
inline std::uint32_t crc32_png(const std::uint8_t* p, std::size_t n) {
  std::uint32_t c = 0xffffffffu;
  for (std::size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return c ^ 0xffffffffu;
}

/// Rewrites the IHDR width/height of a PNG (and its CRC): a "huge header" fixture.
inline std::string patch_png_size(std::string png, std::uint32_t w, std::uint32_t h) {
  // Signature (8) + length (4) + "IHDR" (4) + width (4) + height (4) ...; CRC covers type+data.
  auto put32 = [&](std::size_t at, std::uint32_t v) {
    png[at] = char(v >> 24);
    png[at + 1] = char(v >> 16);
    png[at + 2] = char(v >> 8);
    png[at + 3] = char(v);
  };
  put32(16, w);
  put32(20, h);
  std::uint32_t crc = crc32_png(reinterpret_cast<const std::uint8_t*>(png.data()) + 12, 4 + 13);
  put32(8 + 8 + 13, crc);
  return png;
}

}  // namespace sftest
