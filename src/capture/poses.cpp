// Pose validation shared by every layout.
//
// A bad pose integrates depth into the wrong place and silently ruins a mesh, so poses are
// checked when the capture is opened (they are small) and bad frames are skipped and counted
// rather than returned. Quaternions are normalised first, but one far from unit length is a
// sign of a corrupt row, not of rounding, so it is rejected. ARKit emits poses before its
// position tracking is ready: a leading run of exactly-zero translations with a changing
// rotation. Those frames are skipped as a block; a single identity first pose (Record3D uses
// one to define its world) is a genuine pose and is kept.
#include <cmath>

#include "capture/capture_internal.hpp"

namespace scanforge::capture_detail {
namespace {

constexpr double kRigidTolerance = 1e-3;      // |R^T R - I| max entry
constexpr double kQuatNormTolerance = 1e-2;   // | |q| - 1 |

bool all_finite(const double* v, int n) {
  for (int i = 0; i < n; ++i)
    if (!std::isfinite(v[i])) return false;
  return true;
}

double det3(const Mat3d& R) {
  const auto& m = R.m;
  return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
         m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

bool is_rigid(const Mat3d& R) {
  Mat3d RtR = transpose(R) * R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      if (std::abs(RtR.m[r][c] - (r == c ? 1.0 : 0.0)) > kRigidTolerance) return false;
  return det3(R) > 0;
}

}  // namespace

PoseResult pose_from_quaternion(double qx, double qy, double qz, double qw, double tx, double ty, double tz) {
  PoseResult out;
  const double v[7] = {qx, qy, qz, qw, tx, ty, tz};
  if (!all_finite(v, 7)) {
    out.bad = SkipReason::non_finite_pose;
    return out;
  }
  const double n = std::sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
  if (!(n > 0) || std::abs(n - 1.0) > kQuatNormTolerance) {
    out.bad = SkipReason::non_rigid_rotation;
    return out;
  }
  out.T.R = quat_to_matrix(qx / n, qy / n, qz / n, qw / n);
  out.T.t = {tx, ty, tz};
  return out;
}

PoseResult pose_from_matrix(const double m[16]) {
  PoseResult out;
  if (!all_finite(m, 16)) {
    out.bad = SkipReason::non_finite_pose;
    return out;
  }
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) out.T.R.m[r][c] = m[r * 4 + c];
  out.T.t = {m[3], m[7], m[11]};
  // The bottom row of a rigid transform is (0, 0, 0, 1); anything else is a projective or
  // scaled matrix that the rotation test alone would not catch.
  const bool bottom_ok = std::abs(m[12]) <= 1e-6 && std::abs(m[13]) <= 1e-6 && std::abs(m[14]) <= 1e-6 &&
                         std::abs(m[15] - 1.0) <= 1e-6;
  if (!bottom_ok || !is_rigid(out.T.R)) out.bad = SkipReason::non_rigid_rotation;
  return out;
}

PoseResult checked_pose(const Rigid3d& T) {
  PoseResult out;
  out.T = T;
  const double v[12] = {T.R.m[0][0], T.R.m[0][1], T.R.m[0][2], T.R.m[1][0], T.R.m[1][1], T.R.m[1][2],
                        T.R.m[2][0], T.R.m[2][1], T.R.m[2][2], T.t.x,       T.t.y,       T.t.z};
  if (!all_finite(v, 12))
    out.bad = SkipReason::non_finite_pose;
  else if (!is_rigid(T.R))
    out.bad = SkipReason::non_rigid_rotation;
  return out;
}

Rigid3d gl_to_cv(const Rigid3d& T) {
  // Right-multiplying by diag(1, -1, -1) negates the camera's y and z axes (columns 1 and 2).
  Rigid3d out = T;
  for (int r = 0; r < 3; ++r) {
    out.R.m[r][1] = -T.R.m[r][1];
    out.R.m[r][2] = -T.R.m[r][2];
  }
  return out;
}

void mark_tracking_not_started(std::vector<ListedFrame>& frames) {
  // The run: frames from the start (ignoring frames already skipped for another reason)
  // whose translation is exactly zero. It ends at the first valid pose with t != 0.
  std::vector<std::size_t> run;
  for (std::size_t i = 0; i < frames.size(); ++i) {
    if (frames[i].skip) continue;
    const Vec3d& t = frames[i].T_world_camera.t;
    if (t.x == 0.0 && t.y == 0.0 && t.z == 0.0)
      run.push_back(i);
    else
      break;
  }
  if (run.size() < 2) return;
  const Mat3d& R0 = frames[run.front()].T_world_camera.R;
  bool rotation_changes = false;
  for (std::size_t k = 1; k < run.size() && !rotation_changes; ++k) {
    const Mat3d& R = frames[run[k]].T_world_camera.R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c)
        if (R.m[r][c] != R0.m[r][c]) rotation_changes = true;
  }
  if (!rotation_changes) return;  // a camera genuinely resting at the origin
  for (std::size_t i : run) frames[i].skip = SkipReason::tracking_not_started;
}

}  // namespace scanforge::capture_detail
