#pragma once
// Image decoding/encoding for capture files: PNG (libpng), JPEG colour (libjpeg-turbo) and
// OpenEXR depth.
// Every reader checks the header against Limits before allocating and throws
// scanforge::Error(invalid_input) with a message that names the file.
#include <array>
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
using ImageRgb8 = Image<std::array<std::uint8_t, 3>>;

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
std::string encode_png_rgb8(const ImageRgb8& image);

/// A colour PNG of any colour type and bit depth (grey, palette, RGB, with or without alpha),
/// returned as 8-bit RGB (alpha dropped, 16-bit samples reduced).
ImageRgb8 decode_png_rgb8(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits);
/// A baseline or progressive JPEG (grey, YCbCr, RGB), as 8-bit RGB. With min_width > 0 the
/// decoder scales the image down by the largest factor of 1/2, 1/4 or 1/8 that keeps it at
/// least min_width pixels wide (libjpeg's DCT scaling: far cheaper than decoding in full);
/// `scale` then gives the factor (decoded width / stored width), else it is 1. CMYK JPEGs are
/// refused.
ImageRgb8 decode_jpeg_rgb8(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits,
                           int min_width = 0, double* scale = nullptr);
/// A colour image, JPEG or PNG by its signature (not its extension), as decode_jpeg_rgb8 /
/// decode_png_rgb8 (min_width applies to JPEGs). `scale` (optional) is the decoded width over
/// the stored width. Bytes with neither signature are refused, naming `name`.
ImageRgb8 decode_color_image(std::span<const std::uint8_t> bytes, const std::string& name, const Limits& limits,
                             int min_width = 0, double* scale = nullptr);
/// decode_color_image of a file's bytes.
ImageRgb8 read_color_image(const std::filesystem::path& path, const Limits& limits, int min_width = 0,
                           double* scale = nullptr);

/// OpenEXR depth: channel "R" (else "Y", else the only channel), half or float, in metres.
ImageF32 read_exr_depth(const std::filesystem::path& path, const Limits& limits);
ImageF32 decode_exr_depth(std::span<const std::uint8_t> bytes, const std::string& name,
                          const Limits& limits);

}  // namespace scanforge::image
