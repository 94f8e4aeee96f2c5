#pragma once
// The resource-limit options (--max-image-pixels, --max-frames, --max-mesh-triangles, ...):
// one flag per field of scanforge::Limits, so that every "over the limit" error can name the
// flag that raises it. A command adds the group it needs and applies it to its Limits.
#include <CLI/CLI.hpp>
#include <string>

#include "scanforge/limits.hpp"

namespace scanforge::cli {

struct LimitCliOptions {
  std::size_t max_image_pixels = 0, max_frames = 0, max_mesh_vertices = 0, max_mesh_triangles = 0;
  int max_image_side = 0, max_json_depth = 0;
  std::string max_text_bytes;  // "512M" style
  /// Adds the options; `captures` adds the capture ones (images, frames, text, JSON),
  /// `meshes` the mesh ones. Defaults shown are those of default_limits().
  void add_to(CLI::App* sub, bool captures, bool meshes);
  /// Overrides the fields given on the command line.
  void apply(Limits& limits) const;
};

}  // namespace scanforge::cli
