#pragma once
// How far a pose puts a frame's own depth points from where a reference pose puts them: the
// error that matters for fusion (a rotation about the object moves the camera much more than
// what it sees).
#include <cmath>
#include <cstddef>

#include "scanforge/frame.hpp"
#include "scanforge/geometry.hpp"

namespace sftest {

/// RMS over every 4th pixel in x and y with a depth whose point, placed by `reference`, passes
/// `keep(world point)`; `count` receives the number of points (0: the result is 0).
template <class Keep>
double point_rms_between(const scanforge::Frame& f, const scanforge::Rigid3d& pose,
                         const scanforge::Rigid3d& reference, const Keep& keep, std::size_t* count = nullptr) {
  using scanforge::Vec3d;
  double s2 = 0;
  std::size_t m = 0;
  for (int v = 0; v < f.height; v += 4)
    for (int u = 0; u < f.width; u += 4) {
      const float d = f.depth_m[std::size_t(v) * std::size_t(f.width) + std::size_t(u)];
      if (!(d > 0)) continue;
      const Vec3d p{(u - f.K.cx) / f.K.fx * d, (v - f.K.cy) / f.K.fy * d, double(d)};
      if (!keep(reference * p)) continue;
      const Vec3d e = pose * p - reference * p;
      s2 += dot(e, e);
      ++m;
    }
  if (count) *count = m;
  return m ? std::sqrt(s2 / double(m)) : 0.0;
}

}  // namespace sftest
