// Pose error: a depth-vs-trajectory scale mismatch, translation and rotation random walks, and
// a small white jitter (see pose_noise.hpp). Rotation errors are applied about the camera
// centre in the world frame (R_rep = dR R), so they do not move the camera.
#include "sim/pose_noise.hpp"

#include <cmath>

#include "sim/rng.hpp"

namespace scanforge::sim {
namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr std::uint64_t kPoseStream = 0x706F73656Eull;  // "posen"
}  // namespace

std::vector<CameraPose> perturb_poses(const std::vector<CameraPose>& truth, const PoseNoiseParams& p, double scale,
                                      std::uint64_t seed) {
  std::vector<CameraPose> out = truth;
  if (!(scale > 0) || truth.empty()) return out;
  const Vec3d t0 = truth[0].T_world_camera.t;
  const double deg = kPi / 180;
  Vec3d walk_t{0, 0, 0}, walk_r{0, 0, 0};
  for (std::size_t f = 1; f < truth.size(); ++f) {
    SplitMix64 rng = SplitMix64::keyed(seed, kPoseStream, f);
    const double dt = std::max(0.0, truth[f].timestamp_s - truth[f - 1].timestamp_s);
    const double st = scale * p.translation_walk_m_per_sqrt_s * std::sqrt(dt);
    const double sr = scale * p.rotation_walk_deg_per_sqrt_s * deg * std::sqrt(dt);
    for (int k = 0; k < 3; ++k) walk_t[k] += st * rng.normal();
    for (int k = 0; k < 3; ++k) walk_r[k] += sr * rng.normal();
    Vec3d jt, jr;
    for (int k = 0; k < 3; ++k) jt[k] = scale * p.translation_jitter_m * rng.normal();
    for (int k = 0; k < 3; ++k) jr[k] = scale * p.rotation_jitter_deg * deg * rng.normal();
    const Rigid3d& T = truth[f].T_world_camera;
    const double beta = scale * p.scale_mismatch;
    Rigid3d R;
    R.t = t0 + (T.t - t0) * (1.0 / (1.0 + beta)) + walk_t + jt;
    R.R = rotation_from_vector(walk_r + jr) * T.R;
    out[f].T_world_camera = R;
  }
  return out;
}

}  // namespace scanforge::sim
