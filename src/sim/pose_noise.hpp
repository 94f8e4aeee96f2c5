#pragma once
// Pose error of the reported trajectory (docs/NOISE_MODEL.md, parameters step 4): what ARKit's
// visual-inertial odometry adds to the true camera path. The simulator renders depth from the
// true poses and writes the perturbed ones to odometry.csv, so a reconstruction that trusts
// the poses blindly sees the drift, and one that aligns each frame to its model can undo it.
// All errors are zero at the first frame (ARKit's world is defined by where tracking starts),
// so the ground truth stays in the reported world frame.
#include <cstdint>
#include <vector>

#include "sim/trajectory.hpp"

namespace scanforge::sim {

struct PoseNoiseParams {
  double scale_mismatch = 0.014;              ///< beta: t_rep = t0 + (t - t0) / (1 + beta)
  double translation_walk_m_per_sqrt_s = 0.005;  ///< random walk per axis
  double translation_jitter_m = 0.0003;       ///< white, per axis, per frame
  double rotation_jitter_deg = 0.01;          ///< white, per axis, per frame
  double rotation_walk_deg_per_sqrt_s = 0.08; ///< random walk per axis
};

/// The reported poses: `truth` with the pose error above, every term multiplied by `scale`
/// (0 returns `truth` unchanged). Deterministic for the seed.
std::vector<CameraPose> perturb_poses(const std::vector<CameraPose>& truth, const PoseNoiseParams& params,
                                      double scale, std::uint64_t seed);

}  // namespace scanforge::sim
