// A simulated hand-held orbit. Real object captures are a person walking once around a table
// with the phone aimed at the object: the path is a circle, but the height and distance drift
// slowly and the hand adds a small tremor. Reconstruction code that only works for a perfect
// circle (or for poses that exactly hit the target) is caught by this; the tremor is smooth
// (a few low-frequency sinusoids, 0.2-1.5 Hz) because ARKit's poses are visual-inertially
// filtered, not jittery. Poses are never the all-zero "tracking not ready" poses that real
// Stray captures start with: those are a separate concern of the capture reader.
#include "sim/trajectory.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "scanforge/error.hpp"
#include "sim/rng.hpp"

namespace scanforge::sim {
namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr std::uint64_t kTrajectoryStream = 0x7472616Aull;  // "traj"

// A smooth bounded signal: three sinusoids whose amplitudes sum to `bound`.
struct Tremor {
  double freq_hz[3], phase[3];
  double eval(double t, double bound) const {
    double s = 0;
    for (int k = 0; k < 3; ++k) s += std::sin(2 * kPi * freq_hz[k] * t + phase[k]);
    return bound * s / 3.0;
  }
};
}  // namespace


Rigid3d look_at_cv(Vec3d eye, Vec3d target, Vec3d up) {
  const Vec3d z = normalized(target - eye);      // forward
  Vec3d x = cross(z, up);                        // right
  if (!(norm(x) > 1e-12)) x = cross(z, Vec3d{0, 0, 1});  // looking straight along `up`
  x = normalized(x);
  const Vec3d y = cross(z, x);                   // down
  Rigid3d T;
  for (int r = 0; r < 3; ++r) {
    T.R.m[r][0] = x[r];
    T.R.m[r][1] = y[r];
    T.R.m[r][2] = z[r];
  }
  T.t = eye;
  return T;
}

std::array<double, 4> quaternion_xyzw(const Mat3d& R) {
  const auto& m = R.m;
  double x, y, z, w;
  const double tr = m[0][0] + m[1][1] + m[2][2];
  if (tr > 0) {
    const double s = std::sqrt(tr + 1.0) * 2;
    w = 0.25 * s;
    x = (m[2][1] - m[1][2]) / s;
    y = (m[0][2] - m[2][0]) / s;
    z = (m[1][0] - m[0][1]) / s;
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    const double s = std::sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2;
    w = (m[2][1] - m[1][2]) / s;
    x = 0.25 * s;
    y = (m[0][1] + m[1][0]) / s;
    z = (m[0][2] + m[2][0]) / s;
  } else if (m[1][1] > m[2][2]) {
    const double s = std::sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2;
    w = (m[0][2] - m[2][0]) / s;
    x = (m[0][1] + m[1][0]) / s;
    y = 0.25 * s;
    z = (m[1][2] + m[2][1]) / s;
  } else {
    const double s = std::sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2;
    w = (m[1][0] - m[0][1]) / s;
    x = (m[0][2] + m[2][0]) / s;
    y = (m[1][2] + m[2][1]) / s;
    z = 0.25 * s;
  }
  const double n = std::sqrt(x * x + y * y + z * z + w * w);
  const double sign = w < 0 ? -1.0 : 1.0;
  return {sign * x / n, sign * y / n, sign * z / n, sign * w / n};
}

std::vector<CameraPose> orbit_trajectory(const OrbitParams& p) {
  SplitMix64 rng = SplitMix64::keyed(p.seed, kTrajectoryStream);
  Tremor tremor[6];  // position x, y, z; rotation x, y, z (camera frame)
  for (auto& tr : tremor)
    for (int k = 0; k < 3; ++k) {
      tr.freq_hz[k] = rng.uniform(0.2, 1.5);
      tr.phase[k] = rng.uniform(0, 2 * kPi);
    }
  const double pitch_phase = rng.uniform(0, 2 * kPi);
  const double radius_phase = rng.uniform(0, 2 * kPi);
  const double speed_phase = rng.uniform(0, 2 * kPi);
  const double deg = kPi / 180;
  const std::vector<double> rings = turn_pitches_deg(p);
  const int turns = int(rings.size());
  const double wobble = std::clamp(p.speed_wobble, 0.0, 0.9);
  const int wobble_cycles = 2 * turns + 1;
  if (!(p.arc_deg > 0 && p.arc_deg <= 360))
    throw Error(ErrorKind::invalid_input, "the orbit's arc must be more than 0 and at most 360 degrees");
  const bool full_turn = p.arc_deg == 360;
  const double arc = p.arc_deg * deg;

  std::vector<CameraPose> poses(std::size_t(std::max(0, p.frames)));
  for (int i = 0; i < p.frames; ++i) {
    const double t = double(i) / p.rate_hz;
    // Progress over the whole path, warped by the walking-speed swing (g(0) = 0, g(1) = 1).
    double s = double(i) / double(p.frames);
    if (wobble > 0)
      s += wobble * (std::sin(2 * kPi * wobble_cycles * s + speed_phase) - std::sin(speed_phase)) /
           (2 * kPi * wobble_cycles);
    const double q = s * turns;  // turns done so far
    const int ring = std::clamp(int(q), 0, turns - 1);
    double ring_pitch = rings[std::size_t(ring)];
    const double frac = q - ring;
    // A full turn keeps going round; a partial one sweeps forth on even turns and back on odd.
    const double theta = full_turn ? 2 * kPi * q : arc * (ring % 2 == 0 ? frac : 1 - frac);
    if (ring + 1 < turns && frac > 0.85) {
      const double a = (frac - 0.85) / 0.15, smooth = a * a * (3 - 2 * a);
      ring_pitch += smooth * (rings[std::size_t(ring + 1)] - ring_pitch);
    }
    const double pitch = (ring_pitch + p.pitch_swing_deg * std::sin(theta + pitch_phase)) * deg;
    // The distance to the target, not its horizontal part, is what a hand holds: a higher turn
    // moves the phone up and in, at the same arm's length.
    const double dist = p.radius_m * (1 + p.radius_swing * std::sin(2 * theta + radius_phase));
    const double horiz = dist * std::cos(pitch);
    Vec3d eye = p.target_world + Vec3d{horiz * std::sin(theta), dist * std::sin(pitch), horiz * std::cos(theta)};
    eye = eye + Vec3d{tremor[0].eval(t, p.tremor_position_m), tremor[1].eval(t, p.tremor_position_m),
                      tremor[2].eval(t, p.tremor_position_m)};
    Rigid3d T = look_at_cv(eye, p.target_world);
    // Rotation tremor, split over three axes so its total stays within the bound.
    const double rb = p.tremor_rotation_deg * deg / std::sqrt(3.0);
    const Mat3d wobble = rotation_from_vector(
        {tremor[3].eval(t, rb), tremor[4].eval(t, rb), tremor[5].eval(t, rb)});
    T.R = T.R * wobble;
    poses[std::size_t(i)] = {p.start_time_s + t, T};
  }
  return poses;
}

std::vector<double> turn_pitches_deg(const OrbitParams& p) {
  return p.ring_pitch_deg.empty() ? std::vector<double>{p.pitch_deg} : p.ring_pitch_deg;
}

double orbit_clearance_m(const OrbitParams& p, const Vec3d& h) {
  const double deg = kPi / 180;
  const std::vector<double> rings = turn_pitches_deg(p);
  const auto [lo, hi] = std::minmax_element(rings.begin(), rings.end());
  const double swing = std::abs(p.pitch_swing_deg);
  const double pitch_lo = std::max(-90.0, *lo - swing), pitch_hi = std::min(90.0, *hi + swing);
  // Sampled every half degree of viewing angle (both ends included) and of direction; the box
  // is symmetric, so a quarter turn of directions covers them all.
  const int n_pitch = std::max(1, int(std::ceil((pitch_hi - pitch_lo) * 2)));
  double best = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= n_pitch; ++i) {
    const double pitch = (pitch_lo + (pitch_hi - pitch_lo) * i / n_pitch) * deg;
    const double horiz = p.radius_m * std::cos(pitch), up = std::abs(p.radius_m * std::sin(pitch));
    for (int k = 0; k <= 180; ++k) {
      const double theta = k * 0.5 * deg;
      const double dx = std::max(0.0, horiz * std::sin(theta) - h.x);
      const double dy = std::max(0.0, up - h.y);
      const double dz = std::max(0.0, horiz * std::cos(theta) - h.z);
      best = std::min(best, std::sqrt(dx * dx + dy * dy + dz * dz));
    }
  }
  return best;
}

double radius_for_clearance(OrbitParams p, const Vec3d& box_half, double clearance_m) {
  double lo = 0, hi = 4.0;
  p.radius_m = hi;
  if (orbit_clearance_m(p, box_half) < clearance_m) return hi;
  while (hi - lo > 0.0005) {
    p.radius_m = 0.5 * (lo + hi);
    (orbit_clearance_m(p, box_half) >= clearance_m ? hi : lo) = p.radius_m;
  }
  return std::ceil(hi * 1000) / 1000;
}

}  // namespace scanforge::sim
