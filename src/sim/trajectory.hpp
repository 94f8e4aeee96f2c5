#pragma once
// Camera trajectories for simulated captures: an ARKit-like hand-held orbit.
#include <array>
#include <cstdint>
#include <vector>

#include "scanforge/geometry.hpp"

namespace scanforge::sim {

/// One camera pose of a capture.
struct CameraPose {
  double timestamp_s = 0;   ///< capture clock (seconds)
  Rigid3d T_world_camera;   ///< c2w, CV camera axes (x right, y down, z forward), ARKit world (+Y up)
};

/// A hand-held orbit around a target: one full turn at a steady rate, the camera held a
/// little above the target looking down at it, with a slow swing of height and distance and a
/// small smooth tremor (a few millimetres, about a degree), all deterministic for the seed.
/// The camera keeps its distance to the target whatever the viewing angle (arm's length), so
/// a steeper turn is higher and closer to the axis, not farther away.
struct OrbitParams {
  Vec3d target_world;                ///< the point the camera aims at (metres, world)
  double radius_m = 0.5;             ///< mean distance from the camera to the target (metres)
  int frames = 150;                  ///< poses over one full orbit (the last is not the first again)
  double rate_hz = 10;               ///< pose rate
  double start_time_s = 100.0;       ///< timestamp of the first pose
  double pitch_deg = 27;             ///< mean downward viewing angle
  double pitch_swing_deg = 4;        ///< slow swing of the viewing angle over the orbit
  double radius_swing = 0.03;        ///< slow relative swing of the distance over the orbit
  double tremor_position_m = 0.003;  ///< hand tremor bound per axis (metres)
  double tremor_rotation_deg = 1.0;  ///< hand tremor bound (degrees)
  std::uint64_t seed = 1;
  /// Several heights: one full turn per entry at that mean viewing angle (degrees down),
  /// moving smoothly to the next over the last 15 % of each turn. Empty: one turn at pitch_deg.
  std::vector<double> ring_pitch_deg;
  /// Relative swing of the walking speed around the orbit (0 = steady; below 1). The angle
  /// still advances monotonically and the turns still close.
  double speed_wobble = 0;
  /// The part of the way round each turn covers (degrees, 0-360], from the target's +Z side:
  /// an object against a wall or on a shelf is scanned from one side only. Below 360 the turns
  /// sweep back and forth (the second turn returns from where the first ended, and so on).
  double arc_deg = 360;
};

/// The orbit's poses (frames of them, spread over all turns), starting on the target's +Z side.
/// Throws Error(invalid_input) for an arc outside (0, 360] degrees.
std::vector<CameraPose> orbit_trajectory(const OrbitParams& params);

/// The mean viewing angle of each turn (degrees down): ring_pitch_deg, or pitch_deg alone.
std::vector<double> turn_pitches_deg(const OrbitParams& params);

/// The smallest distance (metres) from the camera's nominal path (no tremor, the mean distance
/// radius_m) to an axis-aligned box of half extents `box_half` centred on the target, over
/// every direction of the orbit and every viewing angle its turns reach (each turn's angle
/// plus or minus pitch_swing_deg). Grows with radius_m (the box is convex and holds the target).
double orbit_clearance_m(const OrbitParams& params, const Vec3d& box_half);

/// The smallest radius_m (to a millimetre, at most 4 m) at which orbit_clearance_m is at least
/// `clearance_m`: every other field of `params` as given.
double radius_for_clearance(OrbitParams params, const Vec3d& box_half, double clearance_m);

/// c2w pose with CV axes at `eye` aiming at `target`, with image "up" (-y) towards world `up`.
Rigid3d look_at_cv(Vec3d eye, Vec3d target, Vec3d up = {0, 1, 0});

/// Rodrigues' formula (geometry.hpp), also reachable as sim::rotation_from_vector.
using scanforge::rotation_from_vector;

/// Unit quaternion (x, y, z, w = scalar last, w >= 0) of a rotation matrix; the inverse of
/// quat_to_matrix in geometry.hpp.
std::array<double, 4> quaternion_xyzw(const Mat3d& R);

}  // namespace scanforge::sim
