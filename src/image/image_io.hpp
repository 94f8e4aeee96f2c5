#pragma once
// Image decoding/encoding for capture files: PNG (libpng) and OpenEXR depth.
// Every reader checks the header against Limits before allocating and throws
// scanforge::Error(invalid_input) with a message that names the file.
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <vector>

#include "scanforge/limits.hpp"

namespace scanforge::image {

template <class T>
struct Image {
  int width = 0, height = 0;
  std::vector<T> pixels;  // row-major
};
using ImageU8 = Image<std::uint8_t>;
using ImageU16 = Image<std::uint16_t>;
using ImageF32 = Image<float>;

/// Single-channel PNG of bit depth 16 (depth maps in millimetres). 8-bit grayscale PNGs are
/// rejected. `name` is used in messages.
ImageU16 decode_png_u16(std::span<const std::uint8_t> bytes, const std::string& name,
                        const Limits& limits);
/// Single-channel 8-bit PNG (confidence maps).
ImageU8 decode_png_u8(std::span<const std::uint8_t> bytes, const std::string& name,
                      const Limits& limits);
ImageU16 read_png_u16(const std::filesystem::path& path, const Limits& limits);
ImageU8 read_png_u8(const std::filesystem::path& path, const Limits& limits);

std::string encode_png_u16(const ImageU16& image);
std::string encode_png_u8(const ImageU8& image);

/// OpenEXR depth: channel "R" (else "Y", else the only channel), half or float, in metres.
ImageF32 read_exr_depth(const std::filesystem::path& path, const Limits& limits);
ImageF32 decode_exr_depth(std::span<const std::uint8_t> bytes, const std::string& name,
                          const Limits& limits);

}  // namespace scanforge::image
