#pragma once
// Per-voxel TSDF math, written once for the CPU loop and the CUDA kernel.
//
// A voxel centre p_w is moved into the camera (p_c = R_cw p_w + t_cw), projected with the
// pinhole model to the nearest pixel, and compared with the depth measured there:
//   sdf = depth(u, v) - z_c          (positive in front of the surface, i.e. outside)
// Voxels with sdf < -mu are hidden behind the surface and left alone. Otherwise the voxel
// takes the weighted running average of clamp(sdf / mu, -1, 1) with the pixel's weight, and
// its weight grows by that weight up to the cap (paper section 2.1).
#include <cstdint>

#include "core/hd.hpp"

namespace scanforge::core {

/// Camera parameters in float, flattened for kernels. T_cw is world-to-camera, row-major 3x4.
struct CameraF {
  float T_cw[12];
  float fx, fy, cx, cy;
  int width, height;
};

struct IntegrateParamsF {
  float trunc_m;        // mu
  float inv_trunc;      // 1 / mu
  float max_weight;
  float min_depth_m, max_depth_m;
  float conf_weight[3]; // low, medium, high
};

SF_HD void transform_point(const float* T, float x, float y, float z, float& ox, float& oy,
                           float& oz) {
  ox = T[0] * x + T[1] * y + T[2] * z + T[3];
  oy = T[4] * x + T[5] * y + T[6] * z + T[7];
  oz = T[8] * x + T[9] * y + T[10] * z + T[11];
}

/// Projects a camera-frame point to the nearest pixel. Returns false outside the image or
/// behind the camera.
SF_HD bool project_nearest(const CameraF& cam, float xc, float yc, float zc, int& u, int& v) {
  if (!(zc > 0.0f)) return false;
  const float inv_z = 1.0f / zc;
  const float fu = cam.fx * xc * inv_z + cam.cx;
  const float fv = cam.fy * yc * inv_z + cam.cy;
  // Nearest pixel centre; pixel u covers [u - 0.5, u + 0.5).
  const float ru = fu + 0.5f, rv = fv + 0.5f;
  if (!(ru >= 0.0f) || !(rv >= 0.0f)) return false;
  u = int(ru);
  v = int(rv);
  return u < cam.width && v < cam.height;
}

/// The running-average update of one voxel with one observation (paper eq. in 2.1).
SF_HD void tsdf_update(float& tsdf, float& weight, float sdf_m, float w_obs,
                       const IntegrateParamsF& p) {
  float d = sdf_m * p.inv_trunc;
  d = d > 1.0f ? 1.0f : (d < -1.0f ? -1.0f : d);
  const float W = weight;
  const float Wn = W + w_obs;
  tsdf = (W * tsdf + w_obs * d) / Wn;
  weight = Wn < p.max_weight ? Wn : p.max_weight;
}

/// Integrates one voxel at world position (xw, yw, zw). Returns true when it was updated.
SF_HD bool integrate_voxel(float& tsdf, float& weight, float xw, float yw, float zw,
                           const CameraF& cam, const float* depth_m, const std::uint8_t* conf,
                           const IntegrateParamsF& p) {
  float xc, yc, zc;
  transform_point(cam.T_cw, xw, yw, zw, xc, yc, zc);
  int u, v;
  if (!project_nearest(cam, xc, yc, zc, u, v)) return false;
  const int pix = v * cam.width + u;
  const float d = depth_m[pix];
  if (!(d >= p.min_depth_m) || !(d <= p.max_depth_m)) return false;  // also rejects 0 / NaN
  const float sdf = d - zc;
  if (sdf < -p.trunc_m) return false;
  const float w = conf ? p.conf_weight[conf[pix] > 2 ? 2 : conf[pix]] : p.conf_weight[2];
  if (!(w > 0.0f)) return false;
  tsdf_update(tsdf, weight, sdf, w, p);
  return true;
}

}  // namespace scanforge::core
