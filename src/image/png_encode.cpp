// PNG encoding to memory with libpng. Simulated captures and exported depth maps are written
// as single-channel grayscale PNGs exactly as the capture apps write them: 16-bit (big-endian,
// as the PNG specification stores samples) for depth in millimetres, 8-bit for confidence.
//
// libpng reports errors by longjmp. To keep that safe in C++, every C++ object the encoder
// needs (the output string, the row buffer, the row pointers) is created before setjmp, the
// code between setjmp and the last libpng call creates none, and the write callback never
// lets a C++ exception cross libpng: it records the failure and calls png_error afterwards.
// Warnings are swallowed (the library never prints).
#include <png.h>

#include <csetjmp>
#include <cstring>
#include <string>
#include <vector>

#include "image/image_io.hpp"
#include "scanforge/error.hpp"

namespace scanforge::image {
namespace {

struct WriteContext {
  std::string* out = nullptr;
  bool out_of_memory = false;
  char message[256] = {};
};

extern "C" void sf_png_write(png_structp png, png_bytep data, png_size_t length) {
  auto* ctx = static_cast<WriteContext*>(png_get_io_ptr(png));
  bool failed = false;
  try {
    ctx->out->append(reinterpret_cast<const char*>(data), length);
  } catch (...) {
    failed = true;
  }
  if (failed) {
    ctx->out_of_memory = true;
    png_error(png, "out of memory while encoding");
  }
}

extern "C" void sf_png_flush(png_structp) {}

extern "C" void sf_png_error(png_structp png, png_const_charp message) {
  auto* ctx = static_cast<WriteContext*>(png_get_error_ptr(png));
  if (ctx && message) {
    std::strncpy(ctx->message, message, sizeof(ctx->message) - 1);
    ctx->message[sizeof(ctx->message) - 1] = '\0';
  }
  png_longjmp(png, 1);
}

extern "C" void sf_png_warning(png_structp, png_const_charp) {}

// Encodes `rows` (height rows of `row_bytes` bytes, already in PNG sample byte order).
// Returns false and fills ctx.message on a libpng error.
bool encode_rows(WriteContext& ctx, png_bytep* rows, int width, int height, int bit_depth,
                 int color_type = PNG_COLOR_TYPE_GRAY) {
  png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &ctx, sf_png_error, sf_png_warning);
  if (!png) {
    std::strncpy(ctx.message, "cannot create the PNG writer", sizeof(ctx.message) - 1);
    return false;
  }
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_write_struct(&png, nullptr);
    std::strncpy(ctx.message, "cannot create the PNG info", sizeof(ctx.message) - 1);
    return false;
  }
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_write_struct(&png, &info);
    return false;
  }
  png_set_write_fn(png, &ctx, sf_png_write, sf_png_flush);
  png_set_IHDR(png, info, png_uint_32(width), png_uint_32(height), bit_depth, color_type,
               PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
  png_set_compression_level(png, 6);
  png_write_info(png, info);
  png_write_image(png, rows);
  png_write_end(png, info);
  png_destroy_write_struct(&png, &info);
  return true;
}

template <class T>
void check_image(const Image<T>& image, const char* what) {
  if (image.width <= 0 || image.height <= 0 || image.width > 1'000'000 || image.height > 1'000'000)
    throw Error(ErrorKind::invalid_input, std::string(what) + ": cannot encode an image of " +
                                              std::to_string(image.width) + "x" +
                                              std::to_string(image.height) + " pixels");
  if (image.pixels.size() != std::size_t(image.width) * std::size_t(image.height))
    throw Error(ErrorKind::invalid_input,
                std::string(what) + ": image is " + std::to_string(image.width) + "x" +
                    std::to_string(image.height) + " but holds " + std::to_string(image.pixels.size()) +
                    " pixels");
}

std::string finish(WriteContext& ctx, bool ok, std::string& out, const char* what) {
  if (!ok) {
    if (ctx.out_of_memory) throw std::bad_alloc();
    throw Error(ErrorKind::internal, std::string(what) + ": libpng failed: " + ctx.message);
  }
  return std::move(out);
}

}  // namespace

std::string encode_png_u16(const ImageU16& image) {
  check_image(image, "encode_png_u16");
  const std::size_t w = std::size_t(image.width), h = std::size_t(image.height);
  std::vector<png_byte> bytes(w * h * 2);
  for (std::size_t i = 0; i < w * h; ++i) {  // PNG stores 16-bit samples big-endian
    bytes[2 * i] = png_byte(image.pixels[i] >> 8);
    bytes[2 * i + 1] = png_byte(image.pixels[i] & 0xFF);
  }
  std::vector<png_bytep> rows(h);
  for (std::size_t y = 0; y < h; ++y) rows[y] = bytes.data() + y * w * 2;
  std::string out;
  out.reserve(w * h);
  WriteContext ctx;
  ctx.out = &out;
  bool ok = encode_rows(ctx, rows.data(), image.width, image.height, 16);
  return finish(ctx, ok, out, "encode_png_u16");
}

std::string encode_png_u8(const ImageU8& image) {
  check_image(image, "encode_png_u8");
  const std::size_t w = std::size_t(image.width), h = std::size_t(image.height);
  std::vector<png_byte> bytes(image.pixels.begin(), image.pixels.end());
  std::vector<png_bytep> rows(h);
  for (std::size_t y = 0; y < h; ++y) rows[y] = bytes.data() + y * w;
  std::string out;
  out.reserve(w * h / 2);
  WriteContext ctx;
  ctx.out = &out;
  bool ok = encode_rows(ctx, rows.data(), image.width, image.height, 8);
  return finish(ctx, ok, out, "encode_png_u8");
}

std::string encode_png_rgb8(const ImageRgb8& image) {
  check_image(image, "encode_png_rgb8");
  const std::size_t w = std::size_t(image.width), h = std::size_t(image.height);
  std::vector<png_byte> bytes(w * h * 3);
  std::memcpy(bytes.data(), image.pixels.data(), bytes.size());
  std::vector<png_bytep> rows(h);
  for (std::size_t y = 0; y < h; ++y) rows[y] = bytes.data() + y * w * 3;
  std::string out;
  out.reserve(w * h);
  WriteContext ctx;
  ctx.out = &out;
  bool ok = encode_rows(ctx, rows.data(), image.width, image.height, 8, PNG_COLOR_TYPE_RGB);
  return finish(ctx, ok, out, "encode_png_rgb8");
}

}  // namespace scanforge::image
