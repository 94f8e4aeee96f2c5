// How much of the box a scanning frame sees, and from where.
//
// A frame only counts for coverage when it actually looked at the object: the camera's bearing
// alone would credit a frame aimed at the ceiling. The measure is the number of pixels whose
// depth lands inside the box above its base (a sparse pixel grid), over the projected area of
// the object's seen extent (the convex hull of its eight projected corners, not clipped to the
// image, so an object half out of view scores half). The object's extent rather than the box:
// a box extended over the hidden back of the object, or a generous --box, would otherwise make
// every view look empty. The table inside the box footprint does not count: those points lie
// within base_exclusion of the bottom face.
#include <algorithm>
#include <cmath>

#include "session/session_internal.hpp"

namespace scanforge::session_detail {

ViewMeasure measure_view(const Frame& f, const Rigid3d& T_box_camera, const Vec3d& size, double base_excl,
                         const Rigid3d& T_box_ref, const Vec3d& ref_size, const CoverageOptions& cov,
                         const IntegrationParams& ip) {
  constexpr double kPi = 3.14159265358979323846;
  ViewMeasure m;
  const Vec3d c = T_box_camera.t;
  m.bearing_rad = std::atan2(c.y, c.x);
  m.elevation_deg = std::atan2(c.z - 0.5 * size.z, std::hypot(c.x, c.y)) * 180 / kPi;

  // Projected reference-box area in pixels.
  const Rigid3d T_camera_ref = T_box_camera.inverse() * T_box_ref;
  std::vector<Vec2d> corners;
  bool behind = false;
  for (int k = 0; k < 8; ++k) {
    const Vec3d pr{(k & 1 ? 0.5 : -0.5) * ref_size.x, (k & 2 ? 0.5 : -0.5) * ref_size.y, k & 4 ? ref_size.z : 0.0};
    const Vec3d pc = T_camera_ref * pr;
    if (pc.z < 0.02) {
      behind = true;
      break;
    }
    corners.push_back({f.K.fx * pc.x / pc.z + f.K.cx, f.K.fy * pc.y / pc.z + f.K.cy});
  }
  const double image_area = double(f.width) * double(f.height);
  m.projected_area_px = behind ? image_area : polygon_area(convex_hull(corners));
  if (!(m.projected_area_px > 0)) return m;

  const int s = std::max(1, cov.sample_stride_px);
  const float* depth = f.depth_m.data();
  const float w[3] = {ip.weight_low, ip.weight_medium, ip.weight_high};
  const Mat3d& R = T_box_camera.R;
  const double hx = 0.5 * size.x, hy = 0.5 * size.y;
  std::size_t inside = 0;
  for (int v = s / 2; v < f.height; v += s)
    for (int u = s / 2; u < f.width; u += s) {
      const std::size_t i = std::size_t(v) * std::size_t(f.width) + std::size_t(u);
      const double d = depth[i];
      if (!(d >= ip.min_depth_m) || !(d <= ip.max_depth_m)) continue;
      if (!f.confidence.empty() && !(w[std::min<int>(f.confidence[i], 2)] > 0)) continue;
      const Vec3d pc{(u - f.K.cx) / f.K.fx * d, (v - f.K.cy) / f.K.fy * d, d};
      const Vec3d pb = R * pc + c;
      if (std::fabs(pb.x) <= hx && std::fabs(pb.y) <= hy && pb.z > base_excl && pb.z <= size.z) ++inside;
    }
  m.box_points = inside;
  m.seen_fraction = double(inside) * double(s) * double(s) / m.projected_area_px;
  return m;
}

}  // namespace scanforge::session_detail
