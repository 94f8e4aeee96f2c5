// The size of a JPEG image from its frame header (SOFn), without decoding it: 3D Scanner App's
// intrinsics refer to the JPG's size, which its JSON does not state. Only the marker segments
// before the frame header are walked (each bounded by its own 16-bit length), so a hostile file
// can claim nothing that is allocated; the file is read in growing pieces up to 1 MiB, which
// holds any real JPEG's headers (APPn segments are at most 64 KiB each).
#include <fstream>
#include <string>

#include "capture/capture_internal.hpp"

namespace scanforge::capture_detail {
namespace {

constexpr std::size_t kMaxHeaderBytes = std::size_t(1) << 20;

bool is_sof(unsigned m) {
  // SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC).
  return m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
}

[[noreturn]] void not_jpeg(const fs::path& path, const std::string& why) {
  throw Error(ErrorKind::invalid_input, path.string() + ": not a readable JPEG: " + why);
}

}  // namespace

std::optional<std::pair<int, int>> parse_jpeg_size(std::string_view bytes, const fs::path& path, bool whole_file,
                                                   const Limits& limits) {
  auto byte = [&](std::size_t i) { return unsigned(static_cast<unsigned char>(bytes[i])); };
  auto need = [&](std::size_t end) -> bool {  // false: read more; throws when the file ends there
    if (end <= bytes.size()) return true;
    if (whole_file) not_jpeg(path, "the file ends inside its headers (truncated)");
    return false;
  };
  if (!need(2)) return std::nullopt;
  if (byte(0) != 0xFF || byte(1) != 0xD8) not_jpeg(path, "no start-of-image marker (FF D8)");
  std::size_t pos = 2;
  while (true) {
    if (!need(pos + 1)) return std::nullopt;
    if (byte(pos) != 0xFF) not_jpeg(path, "no marker at byte " + std::to_string(pos) + " (corrupt headers)");
    while (true) {  // fill bytes: any number of FF before the marker code
      if (!need(pos + 2)) return std::nullopt;
      if (byte(pos + 1) != 0xFF) break;
      ++pos;
    }
    const unsigned marker = byte(pos + 1);
    pos += 2;
    if (marker == 0x01 || (marker >= 0xD0 && marker <= 0xD8)) continue;  // no length field
    if (marker == 0xD9 || marker == 0xDA)
      not_jpeg(path, "no frame header (SOF marker) before the image data");
    if (!need(pos + 2)) return std::nullopt;
    const std::size_t length = (byte(pos) << 8) | byte(pos + 1);
    if (length < 2) not_jpeg(path, "segment length " + std::to_string(length) + " at byte " + std::to_string(pos));
    if (is_sof(marker)) {
      if (length < 8) not_jpeg(path, "frame header too short");
      if (!need(pos + 7)) return std::nullopt;
      const int h = int((byte(pos + 3) << 8) | byte(pos + 4)), w = int((byte(pos + 5) << 8) | byte(pos + 6));
      if (w < 1 || h < 1 || w > limits.max_image_side || h > limits.max_image_side)
        not_jpeg(path, "image size " + std::to_string(w) + "x" + std::to_string(h) +
                           " is not a positive size of at most " + std::to_string(limits.max_image_side) +
                           " a side");
      return std::make_pair(w, h);
    }
    pos += length;
  }
}

std::pair<int, int> read_jpeg_size(const fs::path& path, const Limits& limits) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorKind::invalid_input, path.string() + ": cannot open for reading");
  std::string bytes;
  for (std::size_t want = 4096;; want *= 4) {
    want = want < kMaxHeaderBytes ? want : kMaxHeaderBytes;
    const std::size_t have = bytes.size();
    bytes.resize(want);
    in.read(bytes.data() + have, std::streamsize(want - have));
    bytes.resize(have + std::size_t(in.gcount()));
    const bool whole = bytes.size() < want;
    if (auto size = parse_jpeg_size(bytes, path, whole, limits)) return *size;
    if (want == kMaxHeaderBytes)
      not_jpeg(path, "no frame header (SOF marker) in the first " + std::to_string(kMaxHeaderBytes) + " bytes");
  }
}

}  // namespace scanforge::capture_detail
