#pragma once
// Per-voxel TSDF math, written once for the CPU loop and the CUDA kernel.
//
// A voxel centre p_w is moved into the camera (p_c = R_cw p_w + t_cw), projected with the
// pinhole model to the nearest pixel, and compared with the depth measured there:
//   sdf = depth(u, v) - z_c          (positive in front of the surface, i.e. outside)
// Voxels with sdf >= -mu take the weighted running average of clamp(sdf / mu, -1, 1) with the
// pixel's weight, and their weight grows by that weight up to the cap (paper section 2.1).
// Voxels a little further behind the surface, -(mu + behind) <= sdf < -mu, are inside the
// object as far as this pixel can tell: they take the value -1 at a reduced weight
// (behind_weight times the pixel's weight); with behind_max_weight > 0 they raise the voxel's
// weight at most to that (band_capped_weight). Without this, nothing but outliers ever reaches
// the interior of a solid object: a heavy-tailed depth that reads too far writes free space
// (+1) there, and with no observation to contradict it the object comes out as a thin,
// perforated shell. Voxels further behind are left alone (thin parts stay thin).
#include <cstddef>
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
  float front_m;        // free-space band in front of the truncation band (0 = none)
  float behind_m;       // occupied band behind the truncation band (0 = none)
  float behind_weight;  // its weight, relative to the pixel's
  float behind_max_weight;  // the band raises a voxel's weight at most to this (0 = no limit)
  int behind_limit_free;    // 1: that limit also where the voxel's average says free (tsdf > 0)
  int carve_frames;     // frames that must see a block empty before it is carved (>= 1)
};

/// The segment of a pixel's ray whose blocks a depth d visits: [d - mu - front, d + mu + behind].
/// Voxels in front of the truncation band take +1 (seen empty) by the ordinary update.
SF_HD float segment_near(const IntegrateParamsF& p, float d) { return d - p.trunc_m - p.front_m; }
SF_HD float segment_length(const IntegrateParamsF& p) { return 2.0f * p.trunc_m + p.front_m + p.behind_m; }
/// Depth of sample s of n along that segment: segment_near + segment_sample_offset (both
/// backends use these exact expressions; the offsets are the same for every pixel).
SF_HD float segment_sample_offset(const IntegrateParamsF& p, int s, int n) {
  return segment_length(p) * float(s) / float(n - 1);
}
SF_HD float segment_sample_z(const IntegrateParamsF& p, float d, int s, int n) {
  return segment_near(p, d) + segment_sample_offset(p, s, n);
}

SF_HD void transform_point(const float* T, float x, float y, float z, float& ox, float& oy,
                           float& oz) {
  ox = T[0] * x + T[1] * y + T[2] * z + T[3];
  oy = T[4] * x + T[5] * y + T[6] * z + T[7];
  oz = T[8] * x + T[9] * y + T[10] * z + T[11];
}

/// Nearest pixel of a camera-frame point, without branches (so that a loop over a row of
/// voxels vectorises): (u, v) lies in [0, width) x [0, height) when the point is in front of
/// the camera and projects into the image, and outside that range otherwise. Pixel u covers
/// [u - 0.5, u + 0.5).
SF_HD void project_pixel(const CameraF& cam, float xc, float yc, float zc, int& u, int& v) {
  const float inv_z = 1.0f / zc;
  const float ru = cam.fx * xc * inv_z + cam.cx + 0.5f;
  const float rv = cam.fy * yc * inv_z + cam.cy + 0.5f;
  const bool ok = (zc > 0.0f) & (ru >= 0.0f) & (rv >= 0.0f);  // false for NaN too
  // Clamped before the conversion, which is undefined for floats beyond int's range.
  float cu = ok ? ru : -1.0f, cv = ok ? rv : -1.0f;
  const float W = float(cam.width), H = float(cam.height);
  cu = cu < W ? cu : W;
  cv = cv < H ? cv : H;
  u = int(cu);
  v = int(cv);
}

SF_HD bool in_image(const CameraF& cam, int u, int v) {
  return u >= 0 && v >= 0 && u < cam.width && v < cam.height;
}

/// Projects a camera-frame point to the nearest pixel. Returns false outside the image or
/// behind the camera.
SF_HD bool project_nearest(const CameraF& cam, float xc, float yc, float zc, int& u, int& v) {
  project_pixel(cam, xc, yc, zc, u, v);
  return in_image(cam, u, v);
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

/// The weight a voxel keeps after a vote of the occupied band when behind_max_weight > 0: the
/// vote moves the average like any other, but raises the weight only up to behind_max_weight
/// (it never lowers it). The band alone then never makes a voxel as certain as a few direct
/// measurements, however many frames of one orbit vote. Without the limit the band's weight
/// grows with the frame count, and once it passes the outlier rejection's confidence
/// threshold (weight 3) a gap that views from one side fill with band votes (between the
/// bunny's ears) becomes a "confident surface": the later views that see through the gap are
/// then rejected as see-through outliers, their free-space evidence is lost and the gap comes
/// out solid (docs/ACCURACY.md). Past the limit the band's votes keep pulling the value toward
/// -1 at a fixed rate (a far-reading outlier inside a solid is still out-voted). Unless
/// behind_limit_free is set, voxels whose average says free space (tsdf > 0 with some weight)
/// are left to the plain average: there the fixed-rate pull would let many band votes wipe
/// out what another view saw. `W` is the weight before the vote, `updated` the capped weight
/// tsdf_update gave.
SF_HD float band_capped_weight(float W, float updated, const IntegrateParamsF& p) {
  const float lim = p.behind_max_weight > 0.0f ? (W > p.behind_max_weight ? W : p.behind_max_weight) : p.max_weight;
  return updated < lim ? updated : lim;
}

/// The voxel grid seen from the camera: voxel (x, y, z) sits at camera point
/// c0 + x a0 + y a1 + z a2. Computed once per frame on the host (in double), so that the CPU
/// loop and the CUDA kernel evaluate exactly the same float expressions per voxel.
struct GridInCameraF {
  float c0[3];
  float a0[3], a1[3], a2[3];
};

/// Camera point of the row (y, z) of the grid (x = 0); the voxel x of that row is
/// row + x a0. Both backends use these two functions, in this order, so they round alike.
SF_HD void grid_row_in_camera(const GridInCameraF& g, int y, int z, float r[3]) {
  for (int k = 0; k < 3; ++k) r[k] = (g.c0[k] + float(y) * g.a1[k]) + float(z) * g.a2[k];
}
SF_HD void grid_voxel_in_camera(const GridInCameraF& g, const float r[3], int x, float& xc, float& yc,
                                float& zc) {
  xc = r[0] + float(x) * g.a0[0];
  yc = r[1] + float(x) * g.a0[1];
  zc = r[2] + float(x) * g.a0[2];
}

/// The confidence weight of pixel `pix`: conf_weight[min(conf, 2)], or the high weight without
/// a confidence map.
SF_HD float pixel_conf_weight(const IntegrateParamsF& p, const std::uint8_t* conf, std::size_t pix) {
  return conf ? p.conf_weight[conf[pix] > 2 ? 2 : conf[pix]] : p.conf_weight[2];
}

/// Integrates one voxel at camera depth zc whose centre projects to pixel `pix` (the
/// per-voxel update after the projection). Returns true when it was updated.
SF_HD bool integrate_voxel_at(float& tsdf, float& weight, float zc, int pix, const float* depth_m,
                              const std::uint8_t* conf, const IntegrateParamsF& p) {
  const float d = depth_m[pix];
  if (!(d >= p.min_depth_m) || !(d <= p.max_depth_m)) return false;  // also rejects 0 / NaN
  const float sdf = d - zc;
  float w = pixel_conf_weight(p, conf, std::size_t(pix));
  const bool band = sdf < -p.trunc_m;
  if (band) {
    if (!(sdf >= -p.trunc_m - p.behind_m)) return false;
    w = w * p.behind_weight;
  }
  if (!(w > 0.0f)) return false;
  const float W = weight;
  const bool seen_free = (W > 0.0f) & (tsdf > 0.0f);  // before this vote
  tsdf_update(tsdf, weight, sdf, w, p);
  if (band && (p.behind_limit_free || !seen_free)) weight = band_capped_weight(W, weight, p);
  return true;
}

/// Integrates one voxel at camera position (xc, yc, zc). Returns true when it was updated.
SF_HD bool integrate_voxel_cam(float& tsdf, float& weight, float xc, float yc, float zc,
                               const CameraF& cam, const float* depth_m, const std::uint8_t* conf,
                               const IntegrateParamsF& p) {
  int u, v;
  if (!project_nearest(cam, xc, yc, zc, u, v)) return false;
  return integrate_voxel_at(tsdf, weight, zc, v * cam.width + u, depth_m, conf, p);
}

/// Integrates one voxel at world position (xw, yw, zw). Returns true when it was updated.
SF_HD bool integrate_voxel(float& tsdf, float& weight, float xw, float yw, float zw,
                           const CameraF& cam, const float* depth_m, const std::uint8_t* conf,
                           const IntegrateParamsF& p) {
  float xc, yc, zc;
  transform_point(cam.T_cw, xw, yw, zw, xc, yc, zc);
  return integrate_voxel_cam(tsdf, weight, xc, yc, zc, cam, depth_m, conf, p);
}

}  // namespace scanforge::core
