#pragma once
// The simulated world: the object scaled and placed on a table in an ARKit-like world
// (+Y up, gravity aligned, metres), and exact depth rendering of it.
#include <cstdint>
#include <vector>

#include "scanforge/geometry.hpp"
#include "scanforge/mesh.hpp"
#include "sim/bvh.hpp"
#include "sim/noise_model.hpp"

namespace scanforge::sim {

/// Pinhole intrinsics in pixels; pixel centres at integer coordinates (OpenCV convention), so a
/// depth pixel (u, v) with depth z back-projects to ((u - cx) z / fx, (v - cy) z / fy, z).
struct PinholeK {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  /// The intrinsics scaled to another image size (fx, cx by sx; fy, cy by sy), as capture
  /// readers rescale Stray's RGB-size camera_matrix.csv to the depth size.
  PinholeK scaled(double sx, double sy) const { return {fx * sx, fy * sy, cx * sx, cy * sy}; }
};

/// Intrinsics of the simulated iPhone at the RGB size 1920x1440 (what camera_matrix.csv holds).
PinholeK iphone_rgb_intrinsics();
constexpr int kRgbWidth = 1920, kRgbHeight = 1440;

struct SceneParams {
  double size_m = 0.2;           ///< largest dimension of the placed object
  double table_height_m = 0.75;  ///< world y of the table top = the object's lowest point
  bool table = true;             ///< render the table top (a finite rectangle at table_height_m)
  bool floor = false;            ///< render a floor at y = 0 (6 x 6 m)
};

struct Scene {
  Mesh object_world;             ///< the placed object (metres, world), as written to ground_truth.ply
  Box3d object_box_world;        ///< its bounds
  double scale = 1;              ///< world = scale * input + offset
  Vec3d offset;
  double table_height_m = 0;
  double table_half_x_m = 0, table_half_z_m = 0;  ///< table top extent (0 when no table)
  TriangleBvh bvh;               ///< object + table (+ floor)
  std::uint32_t object_triangles = 0;  ///< scene triangles below this index are the object's
};

/// Scales `mesh` uniformly so its largest dimension (over the vertices its triangles use) is
/// size_m, stands it with its lowest point on the table top and centres it over x = z = 0
/// (the mesh's +Y stays up). Throws Error(invalid_input) for an empty or flat-to-a-point mesh.
Scene place_on_table(const Mesh& mesh, const SceneParams& params);

/// Exact depth (camera z, metres) and incidence cosine of the scene for one camera.
ExactDepth render_exact(const Scene& scene, const PinholeK& K, int width, int height,
                        const Rigid3d& T_world_camera, double max_range_m);

}  // namespace scanforge::sim
