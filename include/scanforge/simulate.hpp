#pragma once
/// \file simulate.hpp
/// Simulated LiDAR scans with known answers: renders an ARKit-like orbit around a mesh
/// (standing on a table unless disabled) into a Stray Scanner folder.
#include <array>
#include <cstdint>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "scanforge/mesh.hpp"

namespace scanforge {

/// The depth sensor model. `measured` (the default) is fitted to real iPhone captures
/// (docs/NOISE_MODEL.md): range- and confidence-dependent, spatially and temporally correlated,
/// heavy-tailed noise, a per-frame bias, flying pixels at depth edges, confidence following the
/// real statistics, float16 storage. `plain` is the earlier simple model: independent Gaussian
/// noise growing with range, confidence from incidence and edges only.
enum class NoiseProfile { measured, plain };

struct SimulateOptions {
  double size_m = 0.20;          ///< the mesh is scaled so its largest dimension is this
  int frames = 150;              ///< frames over one orbit (10 Hz)
  std::uint64_t seed = 1;        ///< deterministic for a seed
  bool table = true;             ///< a table plane under the object
  int width = 256, height = 192; ///< depth resolution (ARKit sceneDepth)
  /// Camera-to-object-centre distance, kept at every height; 0 = chosen from the size (30-60 cm
  /// for 10-50 cm objects, more when the steepest turn would otherwise pass over the object).
  double orbit_radius_m = 0;
  double noise_scale = 1.0;      ///< multiplies the range-dependent depth noise (0 = none)
  NoiseProfile noise_profile = NoiseProfile::measured;
  /// Pose error of the written trajectory (depth is rendered from the true poses): 0 = exact
  /// poses, 1 = the measured ARKit error (1.4 % depth-vs-trajectory scale, translation random
  /// walk 5 mm/sqrt(s), rotation random walk 0.08 deg/sqrt(s), small jitter); scales all terms.
  double pose_noise_scale = 0;
  /// Mean viewing angles below horizontal, one full turn each (several heights); empty = one
  /// turn at 27 degrees.
  std::vector<double> pitch_deg;
  double speed_wobble = 0.2;     ///< relative swing of the walking speed around the orbit
  /// How far round the object each turn goes (degrees, 0-360]: below 360 a one-sided scan (an
  /// object against a wall), the turns sweeping back and forth.
  double arc_deg = 360;
  /// Overrides of single parameters of the measured model by name (see
  /// measured_noise_parameter_names()), e.g. {"tail_scale", 1} for ablations.
  std::vector<std::pair<std::string, double>> noise_overrides;
  /// Also write a colour image per frame (rgb/NNNNNN.png, the layout Stray frames extracted
  /// from rgb.mp4 take), rendered at color_width x color_height (0 = twice the depth size) by
  /// the same camera. The colour of a surface point p is a known function of p: simulated_color.
  bool color = false;
  int color_width = 0, color_height = 0;
};

/// The colour simulate_capture paints a world point with: red, green and blue rise linearly
/// from 0 to 255 across the placed object's box (object_box_world) along x, y and z, clamped
/// outside it (so the table takes the colours of the box's edges). A known answer for
/// reconstruct --color.
std::array<double, 3> simulated_color(const Vec3d& p_world, const Box3d& object_box_world);

/// Names accepted in SimulateOptions::noise_overrides (`simulate --noise-param NAME=VALUE`).
std::vector<std::string> measured_noise_parameter_names();

struct SimulateReport {
  int frames_written = 0;
  Box3d object_box_world;        ///< the placed object's bounds, world frame (metres)
  /// A volume box for reconstruction (`reconstruct --box`, ReconstructOptions::box): the object's
  /// box with 2 cm margins whose bottom face, with a table, sits 1 mm above the table top, so the
  /// mesh gets a flat base and none of the table (scanforge_sim.json's "suggested_box").
  Box3d suggested_box;
  double table_height_m = 0;     ///< world y of the table surface (ARKit world, +Y up)
  std::size_t triangles_seen = 0;  ///< object triangles hit by a depth ray in at least one frame
};

/// Writes `out_dir` (must not exist or be empty) as a Stray Scanner capture: depth/NNNNNN.png
/// (uint16 mm), confidence/NNNNNN.png (0/1/2), odometry.csv (c2w, CV axes, ARKit +Y-up world),
/// camera_matrix.csv (at 1920x1440 RGB size), plus ground_truth.ply (the placed mesh, metres),
/// ground_truth_visible.ply (its triangles that some depth pixel of some frame hit: the part a
/// reconstruction can be expected to recover), odometry_true.csv when pose noise is on, and
/// scanforge_sim.json (known answers and the settings used).
/// Written into a temporary sibling folder and renamed, so a failure leaves nothing.
SimulateReport simulate_capture(const Mesh& mesh, const std::filesystem::path& out_dir,
                                const SimulateOptions& options);

}  // namespace scanforge
