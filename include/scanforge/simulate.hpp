#pragma once
/// \file simulate.hpp
/// Simulated LiDAR scans with known answers: renders an ARKit-like orbit around a mesh
/// (standing on a table unless disabled) into a Stray Scanner folder.
#include <cstdint>
#include <filesystem>

#include "scanforge/mesh.hpp"

namespace scanforge {

struct SimulateOptions {
  double size_m = 0.20;          ///< the mesh is scaled so its largest dimension is this
  int frames = 150;              ///< frames over one orbit (10 Hz)
  std::uint64_t seed = 1;        ///< deterministic for a seed
  bool table = true;             ///< a table plane under the object
  int width = 256, height = 192; ///< depth resolution (ARKit sceneDepth)
  double orbit_radius_m = 0;     ///< 0 = chosen from the size (30-60 cm for 10-50 cm objects)
  double noise_scale = 1.0;      ///< multiplies the range-dependent depth noise (0 = none)
};

struct SimulateReport {
  int frames_written = 0;
  Box3d object_box_world;        ///< the placed object's bounds, world frame (metres)
  double table_height_m = 0;     ///< world y of the table surface (ARKit world, +Y up)
};

/// Writes `out_dir` (must not exist or be empty) as a Stray Scanner capture: depth/NNNNNN.png
/// (uint16 mm), confidence/NNNNNN.png (0/1/2), odometry.csv (c2w, CV axes, ARKit +Y-up world),
/// camera_matrix.csv (at 1920x1440 RGB size), plus ground_truth.ply (the placed mesh, metres).
/// Written into a temporary sibling folder and renamed, so a failure leaves nothing.
SimulateReport simulate_capture(const Mesh& mesh, const std::filesystem::path& out_dir,
                                const SimulateOptions& options);

}  // namespace scanforge
