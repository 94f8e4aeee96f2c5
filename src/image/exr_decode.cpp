// OpenEXR depth decoding (Record3D exports one HALF or FLOAT channel, metres).
//
// The file is decoded from memory through a small Imf::IStream over the caller's bytes, so the
// read is bounded by the caller and nothing touches the file system twice. OpenEXR allocates
// line-offset tables proportional to the data window while it opens a file, so the header is
// parsed on its own first and its data window checked against Limits; only then is the full
// InputFile constructed. Every OpenEXR/Iex exception is turned into Error(invalid_input)
// naming the file; OpenEXR's own global limits are left alone (other code may share them).
#include <ImfChannelList.h>
#include <ImfFrameBuffer.h>
#include <ImfHeader.h>
#include <ImfIO.h>
#include <ImfInputFile.h>
#include <ImfThreading.h>
#include <ImfTileDescription.h>
#include <ImfVersion.h>
#include <Iex.h>

#include <cmath>
#include <cstring>
#include <new>
#include <string>

#include "image/image_io.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"

namespace scanforge::image {
namespace {

constexpr std::size_t kMaxImageFileBytes = std::size_t(256) << 20;

/// Read-only stream over a byte span. Reading past the end throws, as OpenEXR expects.
class SpanIStream final : public Imf::IStream {
 public:
  SpanIStream(std::span<const std::uint8_t> bytes, const std::string& name)
      : Imf::IStream(name.c_str()), bytes_(bytes) {}
  bool read(char c[], int n) override {
    if (n < 0 || pos_ > bytes_.size() || std::size_t(n) > bytes_.size() - pos_)
      throw IEX_NAMESPACE::InputExc("unexpected end of file");
    if (n > 0) std::memcpy(c, bytes_.data() + pos_, std::size_t(n));
    pos_ += std::size_t(n);
    return pos_ < bytes_.size();
  }
  uint64_t tellg() override { return pos_; }
  void seekg(uint64_t pos) override { pos_ = pos; }
  void clear() override {}

 private:
  std::span<const std::uint8_t> bytes_;
  std::uint64_t pos_ = 0;
};

std::int32_t read_le32(const std::uint8_t* p) {
  return std::int32_t(std::uint32_t(p[0]) | (std::uint32_t(p[1]) << 8) | (std::uint32_t(p[2]) << 16) |
                      (std::uint32_t(p[3]) << 24));
}

/// True when an attribute value of `type` is exactly what OpenEXR's reader for that type will
/// consume. OpenEXR (3.1) reads known types by their structure, not by the declared size, so a
/// value of the wrong length desynchronises its header parse from ours, and the next
/// "attribute" it reads from the middle of the data can claim any size (a fuzzed 354-byte file
/// made it allocate 722 MB); structured values that allocate (preview, stringvector) must also
/// agree with their size before OpenEXR sees them.
bool attribute_value_ok(const std::string& type, std::span<const std::uint8_t> v) {
  static const std::pair<const char*, std::size_t> kFixed[] = {
      {"box2i", 16},   {"box2f", 16},   {"chromaticities", 32}, {"compression", 1}, {"double", 8},
      {"envmap", 1},   {"float", 4},    {"int", 4},             {"keycode", 28},    {"lineOrder", 1},
      {"m33f", 36},    {"m33d", 72},    {"m44f", 64},           {"m44d", 128},      {"rational", 8},
      {"tiledesc", 9}, {"timecode", 8}, {"v2i", 8},             {"v2f", 8},         {"v2d", 16},
      {"v3i", 12},     {"v3f", 12},     {"v3d", 24},            {"deepImageState", 1}};
  for (const auto& [name, n] : kFixed)
    if (type == name) return v.size() == n;
  if (type == "chlist") {
    // (name\0, int type, uchar pLinear, 3 reserved, int xSampling, int ySampling)*, then \0.
    std::size_t p = 0;
    while (true) {
      const std::size_t start = p;
      while (p < v.size() && v[p] != 0) ++p;
      if (p == v.size() || p - start > 255) return false;
      const bool last = p == start;
      ++p;
      if (last) return p == v.size();
      if (v.size() - p < 16) return false;
      p += 16;
    }
  }
  if (type == "preview") {
    if (v.size() < 8) return false;
    const std::int64_t w = read_le32(v.data()), h = read_le32(v.data() + 4);
    return w >= 0 && h >= 0 && std::uint64_t(v.size()) == 8 + 4 * std::uint64_t(w) * std::uint64_t(h);
  }
  if (type == "stringvector") {
    std::size_t p = 0;
    while (p < v.size()) {
      if (v.size() - p < 4) return false;
      const std::int32_t n = read_le32(v.data() + p);
      p += 4;
      if (n < 0 || std::size_t(n) > v.size() - p) return false;
      p += std::size_t(n);
    }
    return true;
  }
  if (type == "floatvector") return v.size() % 4 == 0;
  return true;  // "string" and unknown (opaque) types are read as exactly `size` bytes
}

/// Walks the header's attribute list (name\0 type\0 int32 size, data) without allocating, so a
/// corrupt size field is refused here instead of OpenEXR allocating that many bytes first.
void check_header_sizes(std::span<const std::uint8_t> bytes, const std::string& name) {
  std::size_t pos = 8;
  auto fail = [&](const std::string& what) {
    throw Error(ErrorKind::invalid_input, name + ": corrupt or truncated EXR (header: " + what + ")");
  };
  if (bytes.size() < 8) fail("unexpected end of file");
  // The version field: format version 2, and flags. OpenEXR reads names and types of at most
  // 31 bytes unless the long-names flag (0x400) is set, and stops there without looking for the
  // terminating zero: a longer name desynchronises its parse from this one (a fuzzed 291-byte
  // file made it allocate, and ASan then spend 10 s releasing, a 2 GB opaque attribute). A depth
  // map is one part of flat image data: multi-part (0x1000) and deep (0x800) files have more
  // headers than this walk checks, and are refused.
  const std::uint32_t version = std::uint32_t(read_le32(bytes.data() + 4));
  if ((version & 0xff) != 2) fail("format version " + std::to_string(version & 0xff) + ", expected 2");
  if (version & 0x1800) fail("a multi-part or deep-data EXR; expected a single-part depth image");
  const std::size_t max_name = (version & 0x400) ? 255 : 31;
  auto read_string = [&](std::string& out) {
    out.clear();
    while (true) {
      if (pos >= bytes.size()) fail("unexpected end of file");
      const char c = char(bytes[pos++]);
      if (c == 0) return;
      if (out.size() >= max_name)
        fail("attribute name or type longer than " + std::to_string(max_name) + " characters");
      out.push_back(c);
    }
  };
  std::string attr, type;
  for (int count = 0;; ++count) {
    if (count > 100000) fail("too many attributes");
    read_string(attr);
    if (attr.empty()) return;  // end of header
    read_string(type);
    if (bytes.size() - pos < 4) fail("unexpected end of file");
    const std::int32_t size = read_le32(bytes.data() + pos);
    pos += 4;
    if (size < 0 || std::size_t(size) > bytes.size() - pos)
      fail("attribute \"" + io::printable(attr, 40) + "\" claims " + std::to_string(size) + " bytes, the file has " +
           std::to_string(bytes.size() - pos) + " left");
    // OpenEXR 3.1 turns an ID manifest (object-ID names, never part of a depth map) into
    // hundreds of megabytes whatever its declared sizes: a fuzzed 176-byte file took 4 s and
    // 275 MB under ASan with a 4-byte manifest. Refused before OpenEXR sees it.
    if (type == "idmanifest")
      fail("attribute \"" + io::printable(attr, 40) + "\" is an ID manifest, which a depth map does not carry");
    if (!attribute_value_ok(type, bytes.subspan(pos, std::size_t(size))))
      fail("attribute \"" + io::printable(attr, 40) + "\" of type " + io::printable(type, 40) + " has a malformed " +
           std::to_string(size) + "-byte value");
    pos += std::size_t(size);
  }
}

const char* pixel_type_name(Imf::PixelType t) {
  switch (t) {
    case Imf::UINT: return "UINT";
    case Imf::HALF: return "HALF";
    case Imf::FLOAT: return "FLOAT";
    default: return "unknown";
  }
}

ImageF32 decode_exr(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& L) {
  if (bytes.size() < 8 || read_le32(bytes.data()) != Imf::MAGIC)
    throw Error(ErrorKind::invalid_input,
                name + ": corrupt or truncated EXR (not an OpenEXR file: the magic number is missing)");
  const int version = read_le32(bytes.data() + 4);
  if (Imf::isMultiPart(version) || Imf::isNonImage(version))
    throw Error(ErrorKind::invalid_input,
                name + ": multi-part or deep OpenEXR files are not supported; expected a single-part "
                       "scanline or tiled depth image");

  // Pass 1: the header alone, to check the data window before OpenEXR allocates anything
  // proportional to it.
  check_header_sizes(bytes, name);
  {
    SpanIStream is(bytes, name);
    is.seekg(8);
    Imf::Header header;
    int v = version;
    header.readFrom(is, v);
    const Imath::Box2i dw = header.dataWindow();
    const std::int64_t w = std::int64_t(dw.max.x) - dw.min.x + 1;
    const std::int64_t h = std::int64_t(dw.max.y) - dw.min.y + 1;
    if (w <= 0 || h <= 0)
      throw Error(ErrorKind::invalid_input, name + ": corrupt EXR: empty data window");
    if (w > L.max_image_side || h > L.max_image_side)
      throw Error(ErrorKind::limit_exceeded,
                  name + ": image is " + std::to_string(w) + "x" + std::to_string(h) +
                      " pixels, a side over the limit max_image_side = " + std::to_string(L.max_image_side) +
                      " (Limits::max_image_side; raise it with --max-image-side)");
    if (std::uint64_t(w) * std::uint64_t(h) > L.max_image_pixels)
      throw Error(ErrorKind::limit_exceeded,
                  name + ": image is " + std::to_string(w) + "x" + std::to_string(h) + " = " +
                      std::to_string(w * h) + " pixels, over the limit max_image_pixels = " +
                      std::to_string(L.max_image_pixels) + " (Limits::max_image_pixels; raise it with --max-image-pixels)");
    // Chunks (scanline blocks or tiles) the file must at least index: one 8-byte offset each,
    // and each chunk starts with an 8-byte header. A file too small for its own offset table
    // can never be read, so it is refused before OpenEXR sizes buffers from the header.
    std::uint64_t chunks = 0;
    if (Imf::isTiled(version) && header.hasTileDescription()) {
      // OpenEXR allocates one offset per tile: tiny tiles over a large image are a memory bomb;
      // and a tile buffer per tile size: huge tiles over a tiny image are one too.
      const Imf::TileDescription td = header.tileDescription();
      if (td.xSize < 1 || td.ySize < 1) throw Error(ErrorKind::invalid_input, name + ": corrupt EXR: empty tile size");
      if (td.xSize > unsigned(L.max_image_side) || td.ySize > unsigned(L.max_image_side) ||
          std::uint64_t(td.xSize) * td.ySize > L.max_image_pixels)
        throw Error(ErrorKind::limit_exceeded,
                    name + ": EXR tiles are " + std::to_string(td.xSize) + "x" + std::to_string(td.ySize) +
                        " pixels, over the image limits (Limits::max_image_side, max_image_pixels; raise them with "
                        "--max-image-side and --max-image-pixels)");
      const std::uint64_t tiles = ((std::uint64_t(w) + td.xSize - 1) / td.xSize) * ((std::uint64_t(h) + td.ySize - 1) / td.ySize);
      if (tiles > (std::uint64_t(1) << 20) || td.mode == Imf::RIPMAP_LEVELS)
        throw Error(ErrorKind::invalid_input,
                    name + ": unsupported EXR tiling (" + std::to_string(tiles) + " tiles" +
                        (td.mode == Imf::RIPMAP_LEVELS ? ", ripmap levels" : "") +
                        "); expected a scanline or plainly tiled depth image");
      chunks = tiles;
    } else {
      std::uint64_t lines_per_chunk = 256;  // the largest of any compression (DWAB)
      switch (header.compression()) {
        case Imf::NO_COMPRESSION: case Imf::RLE_COMPRESSION: case Imf::ZIPS_COMPRESSION: lines_per_chunk = 1; break;
        case Imf::ZIP_COMPRESSION: case Imf::PXR24_COMPRESSION: lines_per_chunk = 16; break;
        case Imf::PIZ_COMPRESSION: case Imf::B44_COMPRESSION: case Imf::B44A_COMPRESSION:
        case Imf::DWAA_COMPRESSION: lines_per_chunk = 32; break;
        default: break;
      }
      chunks = (std::uint64_t(h) + lines_per_chunk - 1) / lines_per_chunk;
    }
    if (chunks * 16 > bytes.size())
      throw Error(ErrorKind::invalid_input,
                  name + ": corrupt or truncated EXR (a " + std::to_string(w) + "x" + std::to_string(h) + " image needs " +
                      std::to_string(chunks) + " chunks, more than a " + std::to_string(bytes.size()) +
                      "-byte file can index)");
  }

  // Pass 2: the real read.
  SpanIStream is(bytes, name);
  Imf::InputFile file(is, Imf::globalThreadCount());
  const Imf::Header& header = file.header();
  const Imath::Box2i dw = header.dataWindow();
  const int w = dw.max.x - dw.min.x + 1;
  const int h = dw.max.y - dw.min.y + 1;

  const Imf::ChannelList& channels = header.channels();
  const char* chosen = nullptr;
  const Imf::Channel* ch = nullptr;
  if ((ch = channels.findChannel("R"))) {
    chosen = "R";
  } else if ((ch = channels.findChannel("Y"))) {
    chosen = "Y";
  } else {
    int count = 0;
    std::string names;
    for (auto it = channels.begin(); it != channels.end(); ++it) {
      ++count;
      if (!names.empty()) names += ", ";
      names += io::printable(it.name(), 40);
      chosen = it.name();
      ch = &it.channel();
    }
    if (count != 1)
      throw Error(ErrorKind::invalid_input,
                  name + ": EXR has no depth channel: expected a channel \"R\" or \"Y\" or a single channel, found " +
                      (count == 0 ? std::string("none") : names));
  }
  if (ch->type != Imf::HALF && ch->type != Imf::FLOAT)
    throw Error(ErrorKind::invalid_input, name + ": EXR channel \"" + io::printable(chosen, 40) + "\" is " + pixel_type_name(ch->type) +
                                              "; expected HALF or FLOAT depth in metres");
  if (ch->xSampling != 1 || ch->ySampling != 1)
    throw Error(ErrorKind::invalid_input,
                name + ": EXR channel \"" + io::printable(chosen, 40) + "\" is subsampled; expected one value per pixel");

  ImageF32 out;
  out.width = w;
  out.height = h;
  out.pixels.assign(std::size_t(w) * std::size_t(h), 0.0f);
  Imf::FrameBuffer fb;
  fb.insert(chosen, Imf::Slice::Make(Imf::FLOAT, out.pixels.data(), dw, sizeof(float),
                                     sizeof(float) * std::size_t(w)));
  file.setFrameBuffer(fb);
  file.readPixels(dw.min.y, dw.max.y);
  return out;
}

}  // namespace

ImageF32 decode_exr_depth(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits) {
  try {
    return decode_exr(bytes, name, limits);
  } catch (const Error&) {
    throw;
  } catch (const std::bad_alloc&) {
    throw Error(ErrorKind::limit_exceeded, name + ": out of memory decoding the EXR image");
  } catch (const std::exception& e) {
    const std::string what = io::printable(e.what(), 200);
    throw Error(ErrorKind::invalid_input, name + ": corrupt or truncated EXR (OpenEXR: " + what + ")");
  } catch (...) {
    throw Error(ErrorKind::invalid_input, name + ": corrupt or truncated EXR (OpenEXR: unknown error)");
  }
}

ImageF32 read_exr_depth(const std::filesystem::path& path, const Limits& limits) {
  std::string data = io::read_file(path, kMaxImageFileBytes);
  return decode_exr_depth({reinterpret_cast<const std::uint8_t*>(data.data()), data.size()}, path.string(),
                          limits);
}

}  // namespace scanforge::image
