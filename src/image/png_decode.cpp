// PNG decoding for depth (16-bit) and confidence (8-bit) maps, and colour images (any type, to 8-bit RGB).
//
// Capture files come from phones and datasets we do not control, so the decoder is strict:
// it reads from memory (the caller bounded the file size), checks the header against Limits
// before the pixel buffer exists, accepts exactly one pixel format per entry point (a depth map
// stored as 8-bit or RGB is a different, unsupported product, not something to guess at), and
// turns libpng's longjmp error path into a scanforge::Error naming the file.
//
// setjmp discipline: every C++ object the decoder touches lives in a context struct owned by
// the calling (non-setjmp) frame; the setjmp frame holds only the libpng handles, which are
// assigned before setjmp and never modified afterwards. Nothing in that frame has a
// destructor that a longjmp could skip.
#include <png.h>

#include <bit>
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

/// Generous bound on an image file's size: far above any real depth map, small enough that a
/// wrong path (a video, a disk image) is refused before it is read into memory.
constexpr std::size_t kMaxImageFileBytes = std::size_t(256) << 20;

enum class PngWant { gray16, gray8, rgb8 };

struct PngContext {
  const std::uint8_t* data = nullptr;
  std::size_t size = 0;
  std::size_t pos = 0;
  // Outcome: 0 = ok; otherwise the error kind/message to throw once back in C++ land.
  bool failed = false;
  ErrorKind kind = ErrorKind::invalid_input;
  std::string message;  // without the file name prefix
  // Output.
  PngWant want = PngWant::gray16;
  const Limits* limits = nullptr;
  std::uint32_t width = 0, height = 0;
  std::vector<std::uint8_t> bytes;  // row-major, rowbytes * height
  std::vector<png_bytep> rows;
};

void on_png_error(png_structp png, png_const_charp msg) {
  auto* c = static_cast<PngContext*>(png_get_error_ptr(png));
  if (c && !c->failed) {
    c->failed = true;
    c->kind = ErrorKind::invalid_input;
    c->message = std::string("corrupt or truncated PNG (libpng: ") + (msg ? msg : "unknown error") + ")";
  }
  png_longjmp(png, 1);
}

void on_png_warning(png_structp, png_const_charp) {
  // The library never prints; benign warnings (e.g. an unknown ancillary chunk) are ignored.
}

void on_png_read(png_structp png, png_bytep out, png_size_t n) {
  auto* c = static_cast<PngContext*>(png_get_io_ptr(png));
  if (n > c->size - c->pos) png_error(png, "unexpected end of file");
  std::memcpy(out, c->data + c->pos, n);
  c->pos += n;
}

std::string describe_format(int color_type, int bit_depth) {
  const char* kind = "unknown colour type";
  switch (color_type) {
    case PNG_COLOR_TYPE_GRAY: kind = "grayscale (1 channel)"; break;
    case PNG_COLOR_TYPE_GRAY_ALPHA: kind = "grayscale+alpha (2 channels)"; break;
    case PNG_COLOR_TYPE_RGB: kind = "RGB (3 channels)"; break;
    case PNG_COLOR_TYPE_RGB_ALPHA: kind = "RGBA (4 channels)"; break;
    case PNG_COLOR_TYPE_PALETTE: kind = "palette (indexed colour)"; break;
    default: break;
  }
  return std::to_string(bit_depth) + "-bit " + kind;
}

void fail(PngContext* c, ErrorKind kind, std::string message) {
  c->failed = true;
  c->kind = kind;
  c->message = std::move(message);
}

// The setjmp frame. Returns normally in every case; c->failed tells the outcome.
void decode_raw(PngContext* c) {
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, c, on_png_error, on_png_warning);
  if (!png) {
    fail(c, ErrorKind::internal, "cannot create a libpng reader (out of memory?)");
    return;
  }
  png_infop info = png_create_info_struct(png);
  if (!info) {
    png_destroy_read_struct(&png, nullptr, nullptr);
    fail(c, ErrorKind::internal, "cannot create a libpng info struct (out of memory?)");
    return;
  }
  if (setjmp(png_jmpbuf(png))) {
    // c->failed was set by on_png_error before the jump.
    png_destroy_read_struct(&png, &info, nullptr);
    return;
  }
  png_set_read_fn(png, c, on_png_read);
  // Our own Limits decide the size; lift libpng's default 1e6 cap to the format maximum so
  // that an oversized header is reported as a limit, not as corruption.
  png_set_user_limits(png, 0x7fffffff, 0x7fffffff);
  // Only IHDR and IDAT matter for a depth or confidence map. Every ancillary chunk is skipped
  // unread (libpng would otherwise allocate what a chunk's length field claims: a 4 KB file
  // whose eXIf chunk claims 1.6 GB made it allocate 1.6 GB), and no chunk buffer may exceed
  // the file, which no honest chunk does.
  png_set_keep_unknown_chunks(png, PNG_HANDLE_CHUNK_NEVER, nullptr, 0);
  static const png_byte kAncillary[] =
      "bKGD\0cHRM\0cICP\0eXIf\0gAMA\0hIST\0iCCP\0iTXt\0oFFs\0pCAL\0pHYs\0sBIT\0sCAL\0sPLT\0sRGB\0tEXt\0tIME\0tRNS\0zTXt";
  png_set_keep_unknown_chunks(png, PNG_HANDLE_CHUNK_NEVER, kAncillary, int(sizeof(kAncillary) / 5));
  png_set_chunk_malloc_max(png, c->size < 4096 ? 4096 : c->size);
  png_read_info(png, info);

  png_uint_32 w = 0, h = 0;
  int bit_depth = 0, color_type = 0, interlace = 0;
  png_get_IHDR(png, info, &w, &h, &bit_depth, &color_type, &interlace, nullptr, nullptr);
  c->width = w;
  c->height = h;
  const Limits& L = *c->limits;
  if (std::uint64_t(w) > std::uint64_t(L.max_image_side) || std::uint64_t(h) > std::uint64_t(L.max_image_side)) {
    fail(c, ErrorKind::limit_exceeded,
         "image is " + std::to_string(w) + "x" + std::to_string(h) + " pixels, a side over the limit max_image_side = " +
             std::to_string(L.max_image_side) + " (Limits::max_image_side; raise it with --max-image-side)");
  } else if (std::uint64_t(w) * std::uint64_t(h) > std::uint64_t(L.max_image_pixels)) {
    fail(c, ErrorKind::limit_exceeded,
         "image is " + std::to_string(w) + "x" + std::to_string(h) + " = " +
             std::to_string(std::uint64_t(w) * h) + " pixels, over the limit max_image_pixels = " +
             std::to_string(L.max_image_pixels) + " (Limits::max_image_pixels; raise it with --max-image-pixels)");
  } else if (c->want == PngWant::gray16 && !(color_type == PNG_COLOR_TYPE_GRAY && bit_depth == 16)) {
    fail(c, ErrorKind::invalid_input,
         "expected a 16-bit single-channel (grayscale) PNG depth map in millimetres, but the file is " +
             describe_format(color_type, bit_depth));
  } else if (c->want == PngWant::gray8 && !(color_type == PNG_COLOR_TYPE_GRAY && bit_depth == 8)) {
    fail(c, ErrorKind::invalid_input,
         "expected an 8-bit single-channel (grayscale) PNG, but the file is " +
             describe_format(color_type, bit_depth));
  }
  if (c->failed) {
    png_destroy_read_struct(&png, &info, nullptr);
    return;
  }

  // Rows as stored, before any transform widens them (for the size check below).
  const std::size_t stored_rowbytes = png_get_rowbytes(png, info);
  if (c->want == PngWant::rgb8) {
    // Any colour type to 8-bit RGB: palettes and low-depth grey expanded, 16-bit samples
    // reduced, grey replicated, alpha dropped.
    if (color_type == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(png);
    if (color_type == PNG_COLOR_TYPE_GRAY && bit_depth < 8) png_set_expand_gray_1_2_4_to_8(png);
    if (bit_depth == 16) png_set_strip_16(png);
    if (color_type == PNG_COLOR_TYPE_GRAY || color_type == PNG_COLOR_TYPE_GRAY_ALPHA) png_set_gray_to_rgb(png);
    if (color_type & PNG_COLOR_MASK_ALPHA) png_set_strip_alpha(png);
  } else if (bit_depth == 16 && std::endian::native == std::endian::little) {
    png_set_swap(png);
  }
  png_set_interlace_handling(png);
  png_read_update_info(png, info);
  const std::size_t rowbytes = png_get_rowbytes(png, info);
  const std::size_t expect_rowbytes = std::size_t(w) * (c->want == PngWant::rgb8 ? 3 : bit_depth / 8);
  if (rowbytes != expect_rowbytes) {
    png_destroy_read_struct(&png, &info, nullptr);
    fail(c, ErrorKind::internal, "unexpected PNG row size " + std::to_string(rowbytes));
    return;
  }
  // The pixel buffer is sized from the header, so the header must be one the file can back:
  // deflate expands at most 1032:1 and every row carries a filter byte, so a file too small to
  // hold its own rows is refused before the buffer exists (a tiny file cannot cost gigabytes).
  // Transforms widen a stored row at most 24-fold (1-bit palette to RGB).
  if ((std::uint64_t(stored_rowbytes) + 1) * h > std::uint64_t(c->size) * 1032 + 65536 ||
      std::uint64_t(rowbytes) * h > (std::uint64_t(stored_rowbytes) + 1) * h * 24) {
    png_destroy_read_struct(&png, &info, nullptr);
    fail(c, ErrorKind::invalid_input,
         "corrupt or truncated PNG (the header claims " + std::to_string(w) + "x" + std::to_string(h) +
             " pixels, which cannot be stored in a " + std::to_string(c->size) + "-byte file)");
    return;
  }
  try {
    c->bytes.resize(rowbytes * h);
    c->rows.resize(h);
  } catch (const std::bad_alloc&) {
    png_destroy_read_struct(&png, &info, nullptr);
    fail(c, ErrorKind::limit_exceeded, "out of memory allocating the image");
    return;
  }
  for (png_uint_32 y = 0; y < h; ++y) c->rows[y] = c->bytes.data() + std::size_t(y) * rowbytes;
  png_read_image(png, c->rows.data());
  // Read the trailing chunks too: a file cut after its pixel data is still truncated.
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
}

void decode_into(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits,
                 PngWant want, PngContext& c) {
  if (bytes.size() < 8 || png_sig_cmp(bytes.data(), 0, 8) != 0)
    throw Error(ErrorKind::invalid_input,
                name + ": corrupt or truncated PNG (not a PNG file: the 8-byte PNG signature is missing)");
  c.data = bytes.data();
  c.size = bytes.size();
  c.want = want;
  c.limits = &limits;
  decode_raw(&c);
  if (c.failed) throw Error(c.kind, name + ": " + c.message);
}

std::span<const std::uint8_t> as_bytes(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

}  // namespace

ImageU16 decode_png_u16(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits) {
  PngContext c;
  decode_into(bytes, name, limits, PngWant::gray16, c);
  ImageU16 out;
  out.width = int(c.width);
  out.height = int(c.height);
  out.pixels.resize(std::size_t(c.width) * c.height);
  // Bytes are already in native order (png_set_swap on little-endian hosts).
  std::memcpy(out.pixels.data(), c.bytes.data(), out.pixels.size() * sizeof(std::uint16_t));
  return out;
}

ImageU8 decode_png_u8(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits) {
  PngContext c;
  decode_into(bytes, name, limits, PngWant::gray8, c);
  ImageU8 out;
  out.width = int(c.width);
  out.height = int(c.height);
  out.pixels = std::move(c.bytes);
  return out;
}

ImageRgb8 decode_png_rgb8(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits) {
  PngContext c;
  decode_into(bytes, name, limits, PngWant::rgb8, c);
  ImageRgb8 out;
  out.width = int(c.width);
  out.height = int(c.height);
  out.pixels.resize(std::size_t(c.width) * c.height);
  std::memcpy(out.pixels.data(), c.bytes.data(), out.pixels.size() * 3);
  return out;
}

ImageU16 read_png_u16(const std::filesystem::path& path, const Limits& limits) {
  std::string data = io::read_file(path, kMaxImageFileBytes);
  return decode_png_u16(as_bytes(data), path.string(), limits);
}

ImageU8 read_png_u8(const std::filesystem::path& path, const Limits& limits) {
  std::string data = io::read_file(path, kMaxImageFileBytes);
  return decode_png_u8(as_bytes(data), path.string(), limits);
}

}  // namespace scanforge::image
