#pragma once
// Analytic object-on-table scenes for the session tests: exact ray casting of a table top (and
// optionally a floor) and one object (an upright box with a yaw, or a vertical cylinder), so
// that the box fit has a known answer independent of the simulator. ARKit-like world: +Y up.
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "scanforge/frame.hpp"
#include "scanforge/geometry.hpp"

namespace sftest {
using namespace scanforge;

constexpr double kPi = 3.14159265358979323846;

struct Scene {
  double table_y = 0.75;
  double table_half_x = 0.6, table_half_z = 0.45;  // table centred on x = z = 0
  bool floor = true;                               // y = 0
  bool cylinder = false;
  Vec3d base{0.0, 0.75, 0.0};                      // centre of the object's base (on the table)
  double half_x = 0.08, half_z = 0.05, height = 0.15;  // box object (in its own yawed frame)
  double yaw_rad = 0.3;                            // rotation about +Y
  double radius = 0.07;                            // cylinder
  double second_object_dx = 0;                     // >0: a second, smaller box this far along +x
};

/// World corners (8) of the box object, or a dense ring sample of the cylinder (for oracles).
inline std::vector<Vec3d> object_samples(const Scene& s) {
  std::vector<Vec3d> out;
  if (s.cylinder) {
    for (int k = 0; k < 360; ++k)
      for (double y : {0.0, s.height})
        out.push_back(s.base + Vec3d{s.radius * std::cos(k * kPi / 180), y, s.radius * std::sin(k * kPi / 180)});
    return out;
  }
  const double c = std::cos(s.yaw_rad), sn = std::sin(s.yaw_rad);
  for (int k = 0; k < 8; ++k) {
    const double x = (k & 1 ? 1 : -1) * s.half_x, z = (k & 2 ? 1 : -1) * s.half_z, y = k & 4 ? s.height : 0.0;
    out.push_back(s.base + Vec3d{c * x + sn * z, y, -sn * x + c * z});
  }
  return out;
}

inline double ray_box(const Vec3d& o, const Vec3d& d, const Vec3d& base, double hx, double hz, double h,
                      double yaw) {
  // Into the object's frame (inverse yaw about +Y).
  const double c = std::cos(yaw), s = std::sin(yaw);
  auto to_obj = [&](const Vec3d& v) { return Vec3d{c * v.x - s * v.z, v.y, s * v.x + c * v.z}; };
  const Vec3d ro = to_obj(o - base), rd = to_obj(d);
  double lo[3] = {-hx, 0, -hz}, hi[3] = {hx, h, hz};
  double t0 = 0, t1 = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (std::fabs(rd[a]) < 1e-15) {
      if (ro[a] < lo[a] || ro[a] > hi[a]) return -1;
      continue;
    }
    double ta = (lo[a] - ro[a]) / rd[a], tb = (hi[a] - ro[a]) / rd[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return -1;
  }
  return t0 > 0 ? t0 : -1;
}

inline double ray_cylinder(const Vec3d& o, const Vec3d& d, const Vec3d& base, double r, double h) {
  double best = -1;
  const double ox = o.x - base.x, oz = o.z - base.z;
  const double a = d.x * d.x + d.z * d.z, b = 2 * (ox * d.x + oz * d.z), c = ox * ox + oz * oz - r * r;
  const double disc = b * b - 4 * a * c;
  if (a > 1e-15 && disc >= 0) {
    const double t = (-b - std::sqrt(disc)) / (2 * a);
    const double y = o.y + t * d.y - base.y;
    if (t > 0 && y >= 0 && y <= h) best = t;
  }
  if (std::fabs(d.y) > 1e-15) {  // top cap
    const double t = (base.y + h - o.y) / d.y;
    const Vec3d p = o + d * t;
    if (t > 0 && (p.x - base.x) * (p.x - base.x) + (p.z - base.z) * (p.z - base.z) <= r * r && (best < 0 || t < best))
      best = t;
  }
  return best;
}

/// splitmix-based normal noise keyed by (frame, pixel).
inline double noise_normal(std::uint64_t key) {
  auto mix = [](std::uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  };
  const double u1 = (double(mix(key * 2 + 1) >> 11) + 1) * 0x1.0p-53, u2 = double(mix(key * 2 + 2) >> 11) * 0x1.0p-53;
  return std::sqrt(-2 * std::log(u1)) * std::cos(2 * kPi * u2);
}

/// c2w, CV axes, looking from `eye` at `target` with image up towards +Y.
inline Rigid3d look_at(const Vec3d& eye, const Vec3d& target) {
  const Vec3d z = normalized(target - eye);
  const Vec3d x = normalized(cross(z, Vec3d{0, 1, 0}));
  const Vec3d y = cross(z, x);
  Rigid3d T;
  for (int r = 0; r < 3; ++r) T.R.m[r][0] = x[r], T.R.m[r][1] = y[r], T.R.m[r][2] = z[r];
  T.t = eye;
  return T;
}

/// Poses of an orbit around `target`: `n` frames over `turn_deg` starting at `start_deg`
/// (bearing in the world XZ plane: eye = target + r (sin a, tan(elev), cos a)).
inline std::vector<Rigid3d> orbit(const Vec3d& target, double radius, double elevation_deg, int n,
                                  double start_deg = 0, double turn_deg = 360) {
  std::vector<Rigid3d> out;
  for (int i = 0; i < n; ++i) {
    const double a = (start_deg + turn_deg * i / n) * kPi / 180;
    const Vec3d eye = target + Vec3d{radius * std::sin(a), radius * std::tan(elevation_deg * kPi / 180),
                                     radius * std::cos(a)};
    out.push_back(look_at(eye, target));
  }
  return out;
}

inline CameraIntrinsics iphone_depth_K(int w = 256, int h = 192) {
  // 1445 px at 1920 wide, scaled to the depth size.
  const double s = w / 1920.0;
  return {1445.3 * s, 1445.3 * (h / 1440.0), 961.7 * s, 721.9 * (h / 1440.0), w, h};
}

/// LiDAR artefacts on top of the Gaussian noise, like the measured iPhone model
/// (docs/NOISE_MODEL.md): heavy-tailed blobs (a fraction of the image, in 16x16 px tiles drawn
/// per frame, is offset by a `tail_scale` times larger error, smooth within the tile as the
/// measured error is) and flying pixels at depth discontinuities
/// (with probability `flying` a pixel beside a jump takes a depth uniformly between the two
/// surfaces). No confidence maps: the fit must cope without them (Record3D has none).
struct Artefacts {
  double tail_fraction = 0, tail_scale = 14;
  double flying = 0;
};

inline Frame render(const Scene& s, const Rigid3d& T_world_camera, const CameraIntrinsics& K, std::size_t index,
                    double timestamp_s, double noise_scale = 1.0, const Artefacts& art = {}) {
  Frame f;
  f.index = index;
  f.name = std::to_string(index);
  f.timestamp_s = timestamp_s;
  f.width = K.width;
  f.height = K.height;
  f.K = K;
  f.T_world_camera = T_world_camera;
  f.depth_m.assign(std::size_t(K.width) * std::size_t(K.height), 0.0f);
  std::vector<double> exact(f.depth_m.size(), -1);
  for (int v = 0; v < K.height; ++v)
    for (int u = 0; u < K.width; ++u) {
      const Vec3d d = T_world_camera.R * Vec3d{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0};
      const Vec3d& o = T_world_camera.t;
      double best = -1;
      auto take = [&](double t) {
        if (t > 0 && (best < 0 || t < best)) best = t;
      };
      if (std::fabs(d.y) > 1e-12) {
        const double t = (s.table_y - o.y) / d.y;
        const Vec3d p = o + d * t;
        if (std::fabs(p.x) <= s.table_half_x && std::fabs(p.z) <= s.table_half_z) take(t);
        if (s.floor) take(-o.y / d.y);
      }
      if (s.cylinder)
        take(ray_cylinder(o, d, s.base, s.radius, s.height));
      else
        take(ray_box(o, d, s.base, s.half_x, s.half_z, s.height, s.yaw_rad));
      if (s.second_object_dx > 0)
        take(ray_box(o, d, s.base + Vec3d{s.second_object_dx, 0, 0}, 0.03, 0.03, 0.06, 0));
      if (best <= 0 || best > 5.0) continue;
      // The depth image stores z (along the optical axis), the ray parameter is along d with
      // d.z_camera = 1, so t is the depth.
      exact[std::size_t(v) * K.width + u] = best;
    }
  const std::uint64_t fkey = std::uint64_t(index) * 0x9E3779B97F4A7C15ull;
  for (int v = 0; v < K.height; ++v)
    for (int u = 0; u < K.width; ++u) {
      const std::size_t i = std::size_t(v) * K.width + u;
      double z = exact[i];
      if (z <= 0) continue;
      const std::uint64_t key = (std::uint64_t(index) << 32) ^ std::uint64_t(i);
      const double sigma = (0.001 + 0.002 * z * z) * noise_scale;
      if (art.tail_fraction > 0) {
        // Spatially smooth, as measured (not white): one error per tile, drawn per frame.
        const std::uint64_t tile = fkey ^ (std::uint64_t(v / 16) << 20) ^ std::uint64_t(u / 16);
        if (0.5 + 0.5 * std::erf(noise_normal(tile * 7 + 3) / std::sqrt(2.0)) < art.tail_fraction)
          z += art.tail_scale * sigma * noise_normal(tile * 7 + 4);
      }
      if (art.flying > 0) {
        double zn = z, zf = z;
        for (int dv = -1; dv <= 1; ++dv)
          for (int du = -1; du <= 1; ++du) {
            const int uu = u + du, vv = v + dv;
            if (uu < 0 || vv < 0 || uu >= K.width || vv >= K.height) continue;
            const double e = exact[std::size_t(vv) * K.width + uu];
            if (e <= 0) continue;
            zn = std::min(zn, e), zf = std::max(zf, e);
          }
        const double u1 = 0.5 + 0.5 * std::erf(noise_normal(key * 5 + 1) / std::sqrt(2.0));
        const double u2 = 0.5 + 0.5 * std::erf(noise_normal(key * 5 + 2) / std::sqrt(2.0));
        if (zf > zn + 0.02 + 0.02 * zn && u1 < art.flying) {
          f.depth_m[i] = float(zn + u2 * (zf - zn));
          continue;
        }
      }
      z += sigma * noise_normal(key);
      f.depth_m[i] = float(std::round(z * 1000) / 1000);  // mm, as stored
    }
  return f;
}

}  // namespace sftest
