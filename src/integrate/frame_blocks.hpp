#pragma once
// Which 8^3 blocks a frame can change: every block that the +-mu segment around a measured
// depth passes through. Shared by the CPU and CUDA backends so both visit the same voxels.
#include <cmath>
#include <cstddef>
#include <cstdint>

#include "core/hd.hpp"
#include "core/tsdf_math.hpp"

namespace scanforge::core {

struct BlockGridF {
  float origin[3];      // world position of voxel (0,0,0)'s centre
  float voxel_size;
  float inv_block_m;    // 1 / (block side in metres)
  int nbx, nby, nbz;    // block counts
};

/// Number of samples taken along the segment of a pixel (segment_length, tsdf_math.hpp):
/// spaced at most half a block apart.
SF_HD int segment_samples(float segment_m, float block_m) {
  int n = int(segment_m / (0.5f * block_m)) + 1;
  return n < 2 ? 2 : n;
}

/// The frame's viewing rays in grid units: the point of camera ray (rx, ry, 1) at depth z
/// lies at o + z (rx ax + ry ay + az), in voxels from voxel (0,0,0)'s cell corner (so that its
/// voxel index is the floor). Set up once per frame on the host (frame_params.hpp: grid_rays).
struct GridRaysF {
  float o[3], ax[3], ay[3], az[3];
};

/// One pixel's ray: the point at depth z lies at o + z d. Each sample along it then costs
/// three multiply-adds and no division.
struct PixelRayG {
  float o[3];
  float d[3];
};

SF_HD PixelRayG pixel_ray(const GridRaysF& G, float rx, float ry) {
  PixelRayG r;
  for (int k = 0; k < 3; ++k) {
    r.o[k] = G.o[k];
    r.d[k] = (rx * G.ax[k] + ry * G.ay[k]) + G.az[k];
  }
  return r;
}

/// Block index of the ray's point at depth z, or -1 outside the grid.
SF_HD long long block_on_ray(const BlockGridF& g, const PixelRayG& r, float z) {
  const float fx = r.o[0] + z * r.d[0], fy = r.o[1] + z * r.d[1], fz = r.o[2] + z * r.d[2];
  if (!(fx >= 0.0f) || !(fy >= 0.0f) || !(fz >= 0.0f)) return -1;
  const int bx = int(fx * (1.0f / 8.0f)), by = int(fy * (1.0f / 8.0f)), bz = int(fz * (1.0f / 8.0f));
  if (bx >= g.nbx || by >= g.nby || bz >= g.nbz) return -1;
  return (long long)bx + (long long)g.nbx * ((long long)by + (long long)g.nby * bz);
}

}  // namespace scanforge::core

namespace scanforge::core {

/// Min-depth pyramid of a frame: level 0 is the depth with every unusable pixel (invalid,
/// out of range, zero-weight confidence) set to 0; texel (i, j) of level L is the minimum over
/// the pixels [i 2^L, (i+1) 2^L) x [j 2^L, (j+1) 2^L). Stored flat, level after level.
struct DepthPyramidView {
  const float* data = nullptr;
  int levels = 0;
  int offset[16] = {};
  int w[16] = {}, h[16] = {};
};

/// Minimum depth over the pixel rectangle [u0, u1] x [v0, v1] or a superset of it (so the
/// answer is never larger than the true minimum). `data_offset` (floats) selects one of
/// several pyramids of one layout stored one after the other (the CUDA batches).
SF_HD float pyramid_min(const DepthPyramidView& p, int u0, int v0, int u1, int v1, std::size_t data_offset = 0) {
  int L = 0;
  while (L + 1 < p.levels && (((u1 >> L) - (u0 >> L)) > 1 || ((v1 >> L) - (v0 >> L)) > 1)) ++L;
  const float* lv = p.data + data_offset + p.offset[L];
  const int a0 = u0 >> L, a1 = u1 >> L, b0 = v0 >> L, b1 = v1 >> L, W = p.w[L];
  float m = lv[b0 * W + a0];
  const float m1 = lv[b0 * W + a1], m2 = lv[b1 * W + a0], m3 = lv[b1 * W + a1];
  m = m1 < m ? m1 : m;
  m = m2 < m ? m2 : m;
  m = m3 < m ? m3 : m;
  return m;
}

/// Where a block's voxel centres appear in a frame: the bounding box of its eight corners'
/// projections and the largest camera depth among them.
struct BlockView {
  float umin, umax, vmin, vmax, zmax;
};

/// The view of block (bx, by, bz); false when a corner is not in front of the camera (beyond
/// min_depth), in which case the frame did not see the whole block.
SF_HD bool block_view(const BlockGridF& g, const CameraF& cam, const IntegrateParamsF& p, int bx, int by, int bz,
                      BlockView& out) {
  float umin = 1e30f, umax = -1e30f, vmin = 1e30f, vmax = -1e30f, zmax = 0.0f;
  for (int c = 0; c < 8; ++c) {
    // Corners of the box spanned by the block's voxel centres.
    const float xw = g.origin[0] + g.voxel_size * float(bx * 8 + ((c & 1) ? 7 : 0));
    const float yw = g.origin[1] + g.voxel_size * float(by * 8 + ((c & 2) ? 7 : 0));
    const float zw = g.origin[2] + g.voxel_size * float(bz * 8 + ((c & 4) ? 7 : 0));
    float xc, yc, zc;
    transform_point(cam.T_cw, xw, yw, zw, xc, yc, zc);
    if (!(zc > p.min_depth_m)) return false;
    const float iz = 1.0f / zc;
    const float u = cam.fx * xc * iz + cam.cx, v = cam.fy * yc * iz + cam.cy;
    umin = u < umin ? u : umin;
    umax = u > umax ? u : umax;
    vmin = v < vmin ? v : vmin;
    vmax = v > vmax ? v : vmax;
    zmax = zc > zmax ? zc : zmax;
  }
  out = {umin, umax, vmin, vmax, zmax};
  return true;
}

/// True when a block whose view is `bv` lies, every voxel centre of it, inside the image and
/// more than mu in front of the surface measured at its pixel: the frame saw it empty.
SF_HD bool block_view_empty(const BlockView& bv, const CameraF& cam, const DepthPyramidView& pyr,
                            const IntegrateParamsF& p, std::size_t data_offset = 0) {
  // Voxels sample the nearest pixel: the pixels their centres can reach.
  const float fu0 = bv.umin + 0.5f, fu1 = bv.umax + 0.5f, fv0 = bv.vmin + 0.5f, fv1 = bv.vmax + 0.5f;
  if (!(fu0 >= 0.0f) || !(fv0 >= 0.0f) || !(fu1 < float(cam.width)) || !(fv1 < float(cam.height))) return false;
  const float dmin = pyramid_min(pyr, int(fu0), int(fv0), int(fu1), int(fv1), data_offset);
  return dmin > 0.0f && dmin - bv.zmax > p.trunc_m;
}

/// True when every voxel centre of block (bx, by, bz) projects into the image and lies more
/// than mu in front of the surface measured at its pixel: the frame saw the whole block empty.
SF_HD bool block_seen_empty(const BlockGridF& g, const CameraF& cam, const DepthPyramidView& pyr,
                            const IntegrateParamsF& p, int bx, int by, int bz, std::size_t data_offset = 0) {
  BlockView bv;
  return block_view(g, cam, p, bx, by, bz, bv) && block_view_empty(bv, cam, pyr, p, data_offset);
}

/// Counts one more frame that saw a block empty; returns 1 once carve_frames frames have.
SF_HD std::uint8_t count_empty_view(std::uint8_t& count, const IntegrateParamsF& p) {
  if (count < 255) ++count;
  return int(count) >= p.carve_frames ? 1 : 0;
}

}  // namespace scanforge::core
