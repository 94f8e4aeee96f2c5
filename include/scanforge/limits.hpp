#pragma once
/// \file limits.hpp
/// Resource limits, checked before any allocation. Exceeding one throws
/// Error(ErrorKind::limit_exceeded) naming the limit and the option that raises it.
#include <cstddef>
#include <cstdint>

namespace scanforge {

struct Limits {
  /// Largest accepted image (depth or confidence), in pixels (width * height).
  std::size_t max_image_pixels = std::size_t(8192) * 8192;
  /// Largest accepted image side, in pixels.
  int max_image_side = 16384;
  /// Most frames a capture may list.
  std::size_t max_frames = 1'000'000;
  /// Largest TSDF volume, in bytes (0 = derive from the machine: half of physical memory).
  std::size_t max_volume_bytes = 0;
  /// Most vertices / triangles a mesh file may hold.
  std::size_t max_mesh_vertices = 50'000'000;
  std::size_t max_mesh_triangles = 100'000'000;
  /// Deepest JSON nesting accepted in capture metadata.
  int max_json_depth = 64;
  /// Largest text file (pose, csv, json) accepted, in bytes.
  std::size_t max_text_bytes = std::size_t(512) << 20;
};

/// Default limits; max_volume_bytes resolved from the machine's memory.
Limits default_limits();

/// Physical memory of this machine in bytes (0 if unknown).
std::size_t physical_memory_bytes();

}  // namespace scanforge
