#pragma once
// Removal of small connected components from an extracted mesh (components.cpp).
#include <cstddef>
#include <cstdint>
#include <vector>

#include "scanforge/extract.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::extract_detail {

struct CleanupCounts {
  std::size_t kept = 0, dropped = 0, triangles_dropped = 0;
};

/// Drops the components (triangles joined through shared vertices) with fewer triangles than
/// max(params.min_component_triangles, params.min_component_fraction * largest), unless
/// params.keep_all; never drops all of them (the largest, first in triangle order among
/// equals, stays). Vertices are compacted keeping their order; `vertex_flags` (one per vertex)
/// and mesh.normals (when present) follow the positions.
CleanupCounts drop_small_components(Mesh& mesh, std::vector<std::uint8_t>& vertex_flags,
                                    const ExtractParams& params);

}  // namespace scanforge::extract_detail
