#pragma once
// Conversions from the public, double-precision types to the float structs the per-voxel
// kernels take. Shared by the CPU and CUDA backends so both run on identical inputs.
#include <cmath>
#include <algorithm>
#include <string>
#include <vector>

#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "scanforge/error.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {

inline core::IntegrateParamsF core_params(const IntegrationParams& p) {
  if (!(p.truncation_m > 0) || !std::isfinite(p.truncation_m))
    throw Error(ErrorKind::invalid_input, "truncation distance must be a positive number of metres");
  if (!(p.max_weight > 0)) throw Error(ErrorKind::invalid_input, "the weight cap must be positive");
  core::IntegrateParamsF f{};
  f.trunc_m = float(p.truncation_m);
  f.inv_trunc = 1.0f / f.trunc_m;
  f.max_weight = p.max_weight;
  f.min_depth_m = float(p.min_depth_m);
  f.max_depth_m = float(p.max_depth_m);
  f.conf_weight[0] = p.weight_low;
  f.conf_weight[1] = p.weight_medium;
  f.conf_weight[2] = p.weight_high;
  if (!(p.behind_trunc >= 0) || !std::isfinite(p.behind_trunc))
    throw Error(ErrorKind::invalid_input, "the occupied band behind the surface must be >= 0 truncation distances");
  if (!(p.behind_weight >= 0) || !std::isfinite(p.behind_weight))
    throw Error(ErrorKind::invalid_input, "the weight of the band behind the surface must be >= 0");
  if (p.carve_min_frames < 1 || p.carve_min_frames > 255)
    throw Error(ErrorKind::invalid_input, "the frames needed to carve a block must be 1 to 255");
  if (!(p.front_trunc >= 0) || !std::isfinite(p.front_trunc))
    throw Error(ErrorKind::invalid_input, "the free-space band in front of the surface must be >= 0 truncation distances");
  f.front_m = float(p.front_trunc * p.truncation_m);
  f.behind_m = p.behind_weight > 0 ? float(p.behind_trunc * p.truncation_m) : 0.0f;
  f.behind_weight = p.behind_weight;
  if (!(p.behind_max_weight >= 0) || !std::isfinite(p.behind_max_weight))
    throw Error(ErrorKind::invalid_input, "the weight limit of the band behind the surface must be >= 0");
  f.behind_max_weight = p.behind_max_weight;
  f.behind_limit_free = p.behind_limit_free ? 1 : 0;
  f.carve_frames = p.carve_min_frames;
  return f;
}

inline core::BlockGridF block_grid(const VolumeGeometry& g) {
  core::BlockGridF b{};
  b.origin[0] = float(g.origin_m.x);
  b.origin[1] = float(g.origin_m.y);
  b.origin[2] = float(g.origin_m.z);
  b.voxel_size = float(g.voxel_size_m);
  b.inv_block_m = 1.0f / (b.voxel_size * kBlockSide);
  b.nbx = g.bx();
  b.nby = g.by();
  b.nbz = g.bz();
  return b;
}

inline void validate_frame(const Frame& f) {
  if (f.width <= 0 || f.height <= 0 || f.depth_m.size() != std::size_t(f.width) * f.height)
    throw Error(ErrorKind::invalid_input, "frame " + f.name + ": depth buffer does not match its size");
  if (!f.confidence.empty() && f.confidence.size() != f.depth_m.size())
    throw Error(ErrorKind::invalid_input, "frame " + f.name + ": confidence buffer does not match depth");
  if (!(f.K.fx > 0) || !(f.K.fy > 0) || !std::isfinite(f.K.cx) || !std::isfinite(f.K.cy))
    throw Error(ErrorKind::invalid_input, "frame " + f.name + ": invalid intrinsics");
}

/// The grid's voxel centres in the camera frame of `f` (computed in double, stored as float).
inline core::GridInCameraF grid_in_camera(const VolumeGeometry& g, const Frame& f) {
  const Rigid3d T_cw = f.T_world_camera.inverse();
  core::GridInCameraF out{};
  const Vec3d c0 = T_cw * g.origin_m;
  for (int k = 0; k < 3; ++k) {
    out.c0[k] = float(c0[k]);
    out.a0[k] = float(T_cw.R.m[k][0] * g.voxel_size_m);
    out.a1[k] = float(T_cw.R.m[k][1] * g.voxel_size_m);
    out.a2[k] = float(T_cw.R.m[k][2] * g.voxel_size_m);
  }
  return out;
}

/// The frame's viewing rays in the grid's voxel units (frame_blocks.hpp), computed in double.
inline core::GridRaysF grid_rays(const VolumeGeometry& g, const Frame& f) {
  const Rigid3d& T = f.T_world_camera;
  const double inv = 1.0 / g.voxel_size_m;
  core::GridRaysF r{};
  for (int k = 0; k < 3; ++k) {
    r.o[k] = float((T.t[k] - g.origin_m[k]) * inv + 0.5);
    r.ax[k] = float(T.R.m[k][0] * inv);
    r.ay[k] = float(T.R.m[k][1] * inv);
    r.az[k] = float(T.R.m[k][2] * inv);
  }
  return r;
}

/// World-to-camera float camera for the kernels.
inline core::CameraF camera_of(const Frame& f) {
  const Rigid3d T_cw = f.T_world_camera.inverse();
  core::CameraF c{};
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) c.T_cw[r * 4 + k] = float(T_cw.R.m[r][k]);
    c.T_cw[r * 4 + 3] = float(T_cw.t[r]);
  }
  c.fx = float(f.K.fx);
  c.fy = float(f.K.fy);
  c.cx = float(f.K.cx);
  c.cy = float(f.K.cy);
  c.width = f.width;
  c.height = f.height;
  return c;
}

}  // namespace scanforge

namespace scanforge {

/// Builds the min-depth pyramid of `f` (see core::DepthPyramidView) into `buf`.
inline core::DepthPyramidView build_depth_pyramid(const Frame& f, const core::IntegrateParamsF& p,
                                                  std::vector<float>& buf) {
  core::DepthPyramidView v;
  int w = f.width, h = f.height;
  std::size_t total = 0;
  int levels = 0;
  for (int lw = w, lh = h; levels < 16; ++levels) {
    v.w[levels] = lw;
    v.h[levels] = lh;
    v.offset[levels] = int(total);
    total += std::size_t(lw) * lh;
    if (lw == 1 && lh == 1) { ++levels; break; }
    lw = (lw + 1) / 2;
    lh = (lh + 1) / 2;
  }
  v.levels = levels;
  buf.resize(total);
  const std::uint8_t* conf = f.confidence.empty() ? nullptr : f.confidence.data();
  for (std::size_t i = 0; i < std::size_t(w) * h; ++i) {
    const float d = f.depth_m[i];
    const bool ok = d >= p.min_depth_m && d <= p.max_depth_m && (!conf || core::pixel_conf_weight(p, conf, i) > 0.0f);
    buf[i] = ok ? d : 0.0f;
  }
  for (int L = 1; L < levels; ++L) {
    const float* src = buf.data() + v.offset[L - 1];
    float* dst = buf.data() + v.offset[L];
    const int sw = v.w[L - 1], sh = v.h[L - 1];
    for (int j = 0; j < v.h[L]; ++j)
      for (int i = 0; i < v.w[L]; ++i) {
        float m = src[(2 * j) * sw + 2 * i];
        if (2 * i + 1 < sw) m = std::min(m, src[(2 * j) * sw + 2 * i + 1]);
        if (2 * j + 1 < sh) {
          m = std::min(m, src[(2 * j + 1) * sw + 2 * i]);
          if (2 * i + 1 < sw) m = std::min(m, src[(2 * j + 1) * sw + 2 * i + 1]);
        }
        dst[j * v.w[L] + i] = m;
      }
  }
  v.data = buf.data();
  return v;
}

}  // namespace scanforge
