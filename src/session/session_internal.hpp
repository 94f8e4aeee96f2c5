#pragma once
// Internals of the scan session shared by its files and its tests: the sampled view a box is
// fitted from, the fit over such views, the per-frame "how much of the box does it see"
// measurement and the few bits of linear algebra they need.
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "scanforge/frame.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/session.hpp"

namespace scanforge::session_detail {

/// Throws Error(invalid_input) "frame NAME: ..." for a frame the session cannot use (sizes,
/// intrinsics, non-finite pose).
void check_frame(const Frame& frame);
/// "frame 000123" (the name, or the index when unnamed), for messages.
std::string frame_label(const Frame& frame);

/// One frame reduced to what box fitting needs: a subsample of its points (world frame) and
/// its camera. Low-confidence pixels are left out (they are the flying pixels at silhouettes).
struct FitView {
  /// Sampled points (world frame): medium and high confidence (high only with
  /// BoxFitOptions::high_confidence_only), within the fit's depth range.
  std::vector<Vec3d> points_world;
  /// The frame's depth (metres, 0 = none, out of range or low confidence) at full
  /// resolution, for the multi-view consistency test.
  std::vector<float> depth_grid;
  int grid_w = 0, grid_h = 0;
  double fx = 1, fy = 1, cx = 0, cy = 0;  ///< intrinsics (full-resolution pixels)
  Rigid3d T_camera_world;    ///< world -> camera (CV axes)
  Vec3d camera_world;        ///< camera centre
  Vec3d forward_world;       ///< optical axis (+z of the CV camera)
  Vec3d up_world;            ///< image up (-y of the CV camera)
  Vec3d center_ray_world;    ///< unit ray through the image centre
  double point_spacing_m = 0.005;  ///< sample spacing at the median depth
  std::string label;
};

FitView make_fit_view(const Frame& frame, const BoxFitOptions& options);

/// Multi-view consistency: which of view `i`'s points the other views agree with. A point is
/// supported by view j when some depth sample of j around its projection lies within
/// `tolerance` of its depth in j, contradicted when every valid sample there lies beyond it
/// (j sees through it: it is not a surface). Kept: supported by at least one other view and
/// by at least as many as contradict it. A single view keeps everything.
std::vector<char> consistent_points(std::span<const FitView> views, std::size_t i, double tol_abs_m,
                                    double tol_rel);

/// fit_box over prepared views (the session keeps a sliding window of them). `first_frames`
/// only words the failure messages: "in the first N frames" or "in the last N frames".
BoxFit fit_box_views(std::span<const FitView> views, const std::optional<Vec3d>& world_up,
                     const BoxFitOptions& options, bool first_frames = true);

/// What one scanning frame sees of the box.
struct ViewMeasure {
  double seen_fraction = 0;   ///< box points seen * stride^2 / projected box area (pixels)
  double bearing_rad = 0;     ///< camera bearing about the box's +Z, from +X
  double elevation_deg = 0;   ///< camera elevation over the box centre
  std::size_t box_points = 0; ///< sampled pixels whose point lies in the box above the base
  double projected_area_px = 0;
};

/// `T_box_camera` is the frame's pose in the box frame; points within `base_exclusion_m` of the
/// box bottom (the table) do not count as box points. The fraction is taken of the projected
/// area of the reference box (`T_box_ref`, `ref_size_m`: the object's seen extent when the box
/// was fitted, else the box itself), so that a box extended over the object's hidden back does
/// not make the object look small.
ViewMeasure measure_view(const Frame& frame, const Rigid3d& T_box_camera, const Vec3d& size_m,
                         double base_exclusion_m, const Rigid3d& T_box_ref, const Vec3d& ref_size_m,
                         const CoverageOptions& coverage, const IntegrationParams& integration);

/// Deterministic splitmix64 sequence.
class Rng {
 public:
  explicit Rng(std::uint64_t seed) : state_(seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull) {}
  std::uint64_t next() {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  std::size_t below(std::size_t n) { return n ? std::size_t(next() % n) : 0; }

 private:
  std::uint64_t state_;
};

/// Eigen-decomposition of a symmetric 3x3 matrix (Jacobi): eigenvalues ascending, eigenvectors
/// as the matching columns of `vectors`.
void symmetric_eigen(const double A[3][3], double values[3], Vec3d vectors[3]);

/// Least-squares plane through points: unit normal (smallest-variance direction) and centroid.
/// Returns false for fewer than 3 points.
bool fit_plane_lsq(std::span<const Vec3d> points, Vec3d& normal, Vec3d& centroid);

struct Vec2d {
  double x = 0, y = 0;
};
/// Convex hull (counter-clockwise, no collinear points) of 2-D points.
std::vector<Vec2d> convex_hull(std::vector<Vec2d> points);
/// Area of a simple polygon (absolute).
double polygon_area(std::span<const Vec2d> polygon);
/// Direction (unit) of the minimum-area enclosing rectangle's first axis of a convex polygon.
Vec2d min_area_rectangle_axis(std::span<const Vec2d> hull);

/// A rotation with columns x, y, z (box axes in world).
Mat3d from_columns(const Vec3d& x, const Vec3d& y, const Vec3d& z);

}  // namespace scanforge::session_detail
