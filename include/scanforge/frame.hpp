#pragma once
/// \file frame.hpp
/// One depth observation: plain data, units in the names.
#include <cstdint>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "scanforge/geometry.hpp"

namespace scanforge {

/// Pinhole intrinsics at the depth image's resolution (pixels). Pixel (u, v) has its
/// centre at (u, v); a camera point (x, y, z) projects to (fx x/z + cx, fy y/z + cy).
struct CameraIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
};

/// ARKit-style confidence, normalised from whatever scale the source uses.
enum class Confidence : std::uint8_t { low = 0, medium = 1, high = 2 };

struct Frame {
  std::size_t index = 0;           ///< position in the capture's frame order (0-based)
  std::string name;                ///< id used in messages, e.g. "000123" or the file name
  double timestamp_s = std::numeric_limits<double>::quiet_NaN();
  int width = 0, height = 0;       ///< depth image size
  std::vector<float> depth_m;      ///< row-major, width*height, metres; 0 = invalid
  std::vector<std::uint8_t> confidence;  ///< empty (= all high) or width*height values 0/1/2
  CameraIntrinsics K;              ///< at depth resolution
  Rigid3d T_world_camera;          ///< camera-to-world, CV camera axes (x right, y down, z fwd)
  /// The frame's colour image (JPEG or PNG) when the capture has one, else empty. It is taken
  /// by the same camera at the same instant: its intrinsics are K scaled by its size over the
  /// depth size (scanforge/color.hpp reads it; the depth path never does).
  std::filesystem::path color_path;
};

}  // namespace scanforge
