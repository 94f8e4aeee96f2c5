#pragma once
/// \file color.hpp
/// Vertex colours from a capture's colour images (the white paper's "future work"): every
/// vertex takes the weighted mean of the colour it shows in the frames that see it.
///
/// A frame sees a vertex when the vertex projects into its depth map and lies on the measured
/// surface there (its distance along the ray within a tolerance of the measured depth, so that
/// occluded vertices are not painted with the occluder's colour) and faces the camera. Each
/// view's weight is cos^2(angle between the vertex normal and the view ray) / range^2: frontal,
/// close views dominate. Vertices no frame sees (closed against unobserved space, inferred
/// backs) take the mean colour of their nearest coloured neighbours on the mesh, ring by ring;
/// a component that no frame sees at all stays light grey.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "scanforge/capture.hpp"
#include "scanforge/geometry.hpp"
#include "scanforge/limits.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge {

struct ColorOptions {
  /// A vertex is on a frame's measured surface when |its range - the measured depth| is at most
  /// max(surface_tolerance_m, 2 % of the range). 0 = 6 mm.
  double surface_tolerance_m = 0;
  /// Views more oblique than this (cosine between normal and view ray) are not used.
  double min_cos = 0.2;
  /// Called with the fraction of the colour images read, in [0, 1].
  std::function<void(double)> progress;
  Limits limits = default_limits();  ///< image size limits for the colour images
  /// Poses to use instead of the capture's, by Frame::index (for example the ones
  /// `reconstruct --refine-poses` fused the frames with); frames not listed keep their own.
  std::map<std::size_t, Rigid3d> poses;
};

struct ColorStats {
  std::size_t frames_with_color = 0;  ///< frames of the capture with a colour image
  std::size_t frames_used = 0;        ///< of those, frames that saw at least one vertex
  std::size_t vertices = 0;
  std::size_t vertices_seen = 0;      ///< coloured from the images
  std::size_t vertices_filled = 0;    ///< coloured from their neighbours on the mesh
  std::size_t vertices_default = 0;   ///< in components no frame sees: light grey
  /// Per vertex: 1 when its colour came from the images, 0 when from its neighbours or grey.
  std::vector<std::uint8_t> vertex_seen;
  double seconds = 0;
};

/// The surface tolerance `reconstruct --color` and `scan --color` use for a volume of
/// `voxel_size_m`: max(3 voxels, 6 mm), the spread of a fused surface about the depths.
double color_tolerance_for_voxel(double voxel_size_m);

/// Why `info`'s capture cannot be coloured (it has no colour image), naming its folder, the
/// capture's color_note when it has one, and where the capture apps keep colour images.
std::string no_color_images_message(const CaptureInfo& info);

/// Sets mesh.colors (one per vertex). Vertex positions and normals are in the mesh's own frame,
/// T_world_mesh maps them into the capture's world. Reads every usable frame of `capture` that
/// has a colour image, from its start (CaptureSource::next_with_color; the source is rewound
/// first and left at its end). Throws Error(invalid_input)
/// when the capture has no colour image (naming the folder and, where there is one, the
/// capture's colour_note), or naming the file for a corrupt colour image or one whose aspect
/// ratio differs from the depth map's.
ColorStats color_mesh_from_capture(Mesh& mesh, const Rigid3d& T_world_mesh, CaptureSource& capture,
                                   const ColorOptions& options = {});

}  // namespace scanforge
