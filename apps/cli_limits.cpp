#include "apps/cli_limits.hpp"

#include "apps/cli_util.hpp"
#include "scanforge/error.hpp"

namespace scanforge::cli {

void LimitCliOptions::add_to(CLI::App* sub, bool captures, bool meshes) {
  const Limits d;  // the compiled-in defaults (max_volume_bytes aside, which --max-memory sets)
  const std::string g = "Limits";
  if (captures) {
    sub->add_option("--max-image-pixels", max_image_pixels,
                    "Largest depth/confidence image, in pixels (default " + std::to_string(d.max_image_pixels) + ")")
        ->group(g);
    sub->add_option("--max-image-side", max_image_side,
                    "Largest image width or height, in pixels (default " + std::to_string(d.max_image_side) + ")")
        ->group(g);
    sub->add_option("--max-frames", max_frames,
                    "Most frames a capture may list (default " + std::to_string(d.max_frames) + ")")
        ->group(g);
    sub->add_option("--max-json-depth", max_json_depth,
                    "Deepest JSON nesting accepted (default " + std::to_string(d.max_json_depth) + ")")
        ->group(g);
    sub->add_option("--max-text-bytes", max_text_bytes,
                    "Largest pose/CSV/JSON file, e.g. 512M (default " + std::to_string(d.max_text_bytes >> 20) + "M)")
        ->group(g);
  }
  if (meshes) {
    sub->add_option("--max-mesh-vertices", max_mesh_vertices,
                    "Most vertices a mesh file may hold (default " + std::to_string(d.max_mesh_vertices) + ")")
        ->group(g);
    sub->add_option("--max-mesh-triangles", max_mesh_triangles,
                    "Most triangles a mesh file may hold (default " + std::to_string(d.max_mesh_triangles) + ")")
        ->group(g);
  }
}

void LimitCliOptions::apply(Limits& l) const {
  if (max_image_pixels) l.max_image_pixels = max_image_pixels;
  if (max_image_side < 0 || max_json_depth < 0)
    throw Error(ErrorKind::invalid_input, "--max-image-side and --max-json-depth must be positive");
  if (max_image_side) l.max_image_side = max_image_side;
  if (max_frames) l.max_frames = max_frames;
  if (max_json_depth) l.max_json_depth = max_json_depth;
  if (!max_text_bytes.empty()) {
    try {
      l.max_text_bytes = parse_bytes(max_text_bytes);
    } catch (const Error&) {
      throw Error(ErrorKind::invalid_input, "--max-text-bytes: '" + max_text_bytes + "' is not a size (e.g. 64M)");
    }
  }
  if (max_mesh_vertices) l.max_mesh_vertices = max_mesh_vertices;
  if (max_mesh_triangles) l.max_mesh_triangles = max_mesh_triangles;
}

}  // namespace scanforge::cli
