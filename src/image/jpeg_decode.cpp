// JPEG decoding (libjpeg-turbo's libjpeg API) for the colour images of a capture, and the
// signature dispatch between JPEG and PNG colour files.
//
// Like the PNG decoder: from memory (the caller bounded the file size), the header checked
// against Limits before the pixel buffer exists, and libjpeg's error exit (which would call
// exit()) replaced by a longjmp back into a frame that owns no C++ object; every C++ object
// lives in the caller's context struct. Warnings (a corrupt but decodable entropy segment) are
// counted and turned into an error: a colour image that decodes to garbage must not colour a
// mesh silently.
#include <cstddef>
#include <cstdio>  // jpeglib.h needs FILE and size_t declared first
#include <jpeglib.h>

#include <csetjmp>
#include <cstring>
#include <new>
#include <string>
#include <vector>

#include "image/image_io.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"

namespace scanforge::image {
namespace {

constexpr std::size_t kMaxImageFileBytes = std::size_t(256) << 20;

struct JpegContext {
  const std::uint8_t* data = nullptr;
  std::size_t size = 0;
  const Limits* limits = nullptr;
  int min_width = 0;
  bool failed = false;
  ErrorKind kind = ErrorKind::invalid_input;
  std::string message;
  int stored_width = 0, stored_height = 0;
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;  // width * height * 3
};

struct ErrorMgr {
  jpeg_error_mgr pub;
  std::jmp_buf jump;
  char text[JMSG_LENGTH_MAX];
};

void on_error_exit(j_common_ptr cinfo) {
  auto* e = reinterpret_cast<ErrorMgr*>(cinfo->err);
  (*cinfo->err->format_message)(cinfo, e->text);
  std::longjmp(e->jump, 1);
}

void on_emit_message(j_common_ptr cinfo, int level) {
  // level -1: a warning (corrupt data that libjpeg would decode anyway). Made fatal below.
  if (level < 0) {
    auto* e = reinterpret_cast<ErrorMgr*>(cinfo->err);
    (*cinfo->err->format_message)(cinfo, e->text);
    cinfo->err->num_warnings++;
    std::longjmp(e->jump, 2);
  }
}

void fail(JpegContext* c, ErrorKind kind, std::string message) {
  c->failed = true;
  c->kind = kind;
  c->message = std::move(message);
}

// The setjmp frame: only the libjpeg structs (plain C data) and scalars live here.
void decode_raw(JpegContext* c) {
  jpeg_decompress_struct cinfo;
  ErrorMgr err;
  std::memset(&cinfo, 0, sizeof cinfo);
  cinfo.err = jpeg_std_error(&err.pub);
  err.pub.error_exit = on_error_exit;
  err.pub.emit_message = on_emit_message;
  err.text[0] = '\0';
  const int jumped = setjmp(err.jump);
  if (jumped) {
    jpeg_destroy_decompress(&cinfo);
    if (!c->failed)
      fail(c, ErrorKind::invalid_input, std::string("corrupt or truncated JPEG (libjpeg: ") + err.text + ")");
    return;
  }
  jpeg_create_decompress(&cinfo);
  jpeg_mem_src(&cinfo, c->data, static_cast<unsigned long>(c->size));
  jpeg_read_header(&cinfo, TRUE);
  c->stored_width = int(cinfo.image_width);
  c->stored_height = int(cinfo.image_height);
  const Limits& L = *c->limits;
  const std::uint64_t w = cinfo.image_width, h = cinfo.image_height;
  if (w > std::uint64_t(L.max_image_side) || h > std::uint64_t(L.max_image_side)) {
    fail(c, ErrorKind::limit_exceeded,
         "image is " + std::to_string(w) + "x" + std::to_string(h) + " pixels, a side over the limit max_image_side = " +
             std::to_string(L.max_image_side) + " (Limits::max_image_side; raise it with --max-image-side)");
  } else if (w * h > std::uint64_t(L.max_image_pixels)) {
    fail(c, ErrorKind::limit_exceeded,
         "image is " + std::to_string(w) + "x" + std::to_string(h) + " = " + std::to_string(w * h) +
             " pixels, over the limit max_image_pixels = " + std::to_string(L.max_image_pixels) +
             " (Limits::max_image_pixels; raise it with --max-image-pixels)");
  } else if (cinfo.jpeg_color_space == JCS_CMYK || cinfo.jpeg_color_space == JCS_YCCK) {
    fail(c, ErrorKind::invalid_input, "CMYK JPEGs are not supported as colour images (expected RGB or greyscale)");
  } else if (w * h > std::uint64_t(c->size) * 4096 + (1u << 20)) {
    // A baseline JPEG needs well over a bit per 64-pixel block per channel; a header claiming
    // far more pixels than the file could code is refused before the buffer exists.
    fail(c, ErrorKind::invalid_input,
         "corrupt or truncated JPEG (the header claims " + std::to_string(w) + "x" + std::to_string(h) +
             " pixels, which cannot be stored in a " + std::to_string(c->size) + "-byte file)");
  }
  if (c->failed) {
    jpeg_destroy_decompress(&cinfo);
    return;
  }
  cinfo.out_color_space = JCS_RGB;
  cinfo.scale_num = 1;
  cinfo.scale_denom = 1;
  if (c->min_width > 0)
    for (unsigned d : {8u, 4u, 2u})
      if ((cinfo.image_width + d - 1) / d >= unsigned(c->min_width)) {
        cinfo.scale_denom = d;
        break;
      }
  jpeg_start_decompress(&cinfo);
  if (cinfo.output_components != 3) {
    jpeg_destroy_decompress(&cinfo);
    fail(c, ErrorKind::internal, "libjpeg gave " + std::to_string(cinfo.output_components) + " channels, not 3");
    return;
  }
  c->width = int(cinfo.output_width);
  c->height = int(cinfo.output_height);
  bool allocated = true;
  try {
    c->rgb.resize(std::size_t(c->width) * std::size_t(c->height) * 3);
  } catch (const std::bad_alloc&) {
    allocated = false;
  }
  if (!allocated) {
    jpeg_destroy_decompress(&cinfo);
    fail(c, ErrorKind::limit_exceeded, "out of memory allocating the image");
    return;
  }
  while (cinfo.output_scanline < cinfo.output_height) {
    JSAMPROW row = c->rgb.data() + std::size_t(cinfo.output_scanline) * std::size_t(c->width) * 3;
    jpeg_read_scanlines(&cinfo, &row, 1);
  }
  jpeg_finish_decompress(&cinfo);
  jpeg_destroy_decompress(&cinfo);
}

std::span<const std::uint8_t> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

bool is_jpeg(std::span<const std::uint8_t> b) { return b.size() >= 3 && b[0] == 0xFF && b[1] == 0xD8 && b[2] == 0xFF; }
bool is_png(std::span<const std::uint8_t> b) {
  static const std::uint8_t sig[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  return b.size() >= 8 && std::memcmp(b.data(), sig, 8) == 0;
}

}  // namespace

ImageRgb8 decode_jpeg_rgb8(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits,
                           int min_width, double* scale) {
  if (!is_jpeg(bytes))
    throw Error(ErrorKind::invalid_input, name + ": corrupt or truncated JPEG (not a JPEG file: no start-of-image marker)");
  JpegContext c;
  c.data = bytes.data();
  c.size = bytes.size();
  c.limits = &limits;
  c.min_width = min_width;
  decode_raw(&c);
  if (c.failed) throw Error(c.kind, name + ": " + c.message);
  ImageRgb8 out;
  out.width = c.width;
  out.height = c.height;
  out.pixels.resize(std::size_t(c.width) * std::size_t(c.height));
  std::memcpy(out.pixels.data(), c.rgb.data(), c.rgb.size());
  if (scale) *scale = double(c.width) / double(c.stored_width);
  return out;
}

ImageRgb8 decode_color_image(std::span<const std::uint8_t> b, const std::string& name, const Limits& limits,
                             int min_width, double* scale) {
  if (is_jpeg(b)) return decode_jpeg_rgb8(b, name, limits, min_width, scale);
  if (is_png(b)) {
    if (scale) *scale = 1.0;
    return decode_png_rgb8(b, name, limits);
  }
  throw Error(ErrorKind::invalid_input,
              name + ": not a colour image ScanForge reads (expected a JPEG or PNG file; the first bytes are "
                     "neither signature)");
}

ImageRgb8 read_color_image(const std::filesystem::path& path, const Limits& limits, int min_width, double* scale) {
  const std::string data = io::read_file(path, kMaxImageFileBytes);
  return decode_color_image(as_bytes(data), path.string(), limits, min_width, scale);
}

}  // namespace scanforge::image
