#pragma once
/// \file extract.hpp
/// Surface extraction: Marching Cubes with one vertex per intersected grid edge, made
/// watertight and 2-manifold for any volume content (see src/extract/marching_cubes.cpp for
/// the method and docs/WATERTIGHT.md for the policy on unobserved space).
#include <array>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "scanforge/device.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {

struct ExtractParams {
  /// Voxels with weight below this are "unobserved" and get their sign from the policy.
  float min_weight = 1.0f;
  /// Drop connected components with fewer triangles than this fraction of the largest.
  double min_component_fraction = 0.05;
  /// Also drop components with fewer triangles than this.
  std::size_t min_component_triangles = 100;
  bool keep_all = false;  ///< keep every component
  /// Volume face that rests on a support plane (the object's flat base), reported separately:
  /// 0 = -x, 1 = +x, 2 = -y, 3 = +y, 4 = -z, 5 = +z; -1 = none.
  int support_face = -1;
  bool compute_normals = true;
  /// Also say, for every vertex, what placed it (ExtractResult::vertex_evidence).
  bool vertex_evidence = false;
};

/// What placed a vertex of the extracted surface: how far a user can trust that part of a scan.
enum class VertexEvidence : std::uint8_t {
  measured = 0,    ///< between observed voxels: where the depth measurements put the surface
  unobserved = 1,  ///< next to a voxel no frame observed: closed there by the unobserved-space
                   ///< policy (docs/WATERTIGHT.md), a guess rather than a measurement
  box = 2,         ///< on the volume's boundary: the surface cut by the box (the flat base)
  inferred = 3,    ///< next to an observed voxel holding a clamped value (+-1), which every frame
                   ///< saw a truncation distance or more from its depth, so no depth put the
                   ///< surface one voxel from it: typically the far side of a part seen from one
                   ///< side, where the occupied band (IntegrationParams::behind_trunc) meets
                   ///< free space, its thickness assumed rather than measured
};

/// The colour `--evidence-colors` gives each kind: light grey, orange, blue, yellow.
std::array<std::uint8_t, 3> evidence_color(VertexEvidence e);

struct ExtractStats {
  std::size_t cells_visited = 0;
  std::size_t vertices = 0, triangles = 0;
  std::size_t components_kept = 0, components_dropped = 0, triangles_dropped = 0;
  double area_m2 = 0;
  double area_closed_unobserved_m2 = 0;  ///< surface placed against unobserved space
  /// Surface next to a voxel holding a clamped value (VertexEvidence::inferred), away from
  /// unobserved space and the box: assumed (the back of a part seen from one side), not measured.
  double area_inferred_m2 = 0;
  double area_closed_box_m2 = 0;         ///< surface lying on the volume's boundary faces
  double area_base_m2 = 0;               ///< of which on the support (bottom) face
  std::size_t ambiguous_faces = 0;       ///< faces resolved by the asymptotic decider
};

struct ExtractResult {
  Mesh mesh;  ///< metres, world frame, outward normals
  ExtractStats stats;
  /// One entry per mesh vertex when ExtractParams::vertex_evidence is set, else empty.
  std::vector<VertexEvidence> vertex_evidence;
};

/// Extracts the closed surface. Throws Error(no_surface) when the volume is all inside or
/// all outside (after the unobserved-space policy).
ExtractResult extract_surface(const TsdfVolume& volume, const ExtractParams& params,
                              Device device = Device::auto_select);

}  // namespace scanforge
