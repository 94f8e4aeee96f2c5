#pragma once
// Which 8^3 blocks a frame can change: every block that the +-mu segment around a measured
// depth passes through. Shared by the CPU and CUDA backends so both visit the same voxels.
#include <cmath>

#include "core/hd.hpp"
#include "core/tsdf_math.hpp"

namespace scanforge::core {

struct BlockGridF {
  float origin[3];      // world position of voxel (0,0,0)'s centre
  float voxel_size;
  float inv_block_m;    // 1 / (block side in metres)
  int nbx, nby, nbz;    // block counts
};

/// Number of samples taken along the +-mu segment of a pixel: spaced at most half a block apart.
SF_HD int segment_samples(float trunc_m, float block_m) {
  int n = int(2.0f * trunc_m / (0.5f * block_m)) + 1;
  return n < 2 ? 2 : n;
}

/// Block index of world point (x, y, z), or -1 outside the grid. Voxel centres sit at
/// origin + i*voxel, so voxel i's cell spans [i - 0.5, i + 0.5) voxels.
SF_HD long long block_of_point(const BlockGridF& g, float x, float y, float z) {
  const float fx = (x - g.origin[0]) / g.voxel_size + 0.5f;
  const float fy = (y - g.origin[1]) / g.voxel_size + 0.5f;
  const float fz = (z - g.origin[2]) / g.voxel_size + 0.5f;
  if (!(fx >= 0.0f) || !(fy >= 0.0f) || !(fz >= 0.0f)) return -1;
  const int bx = int(fx * (1.0f / 8.0f)), by = int(fy * (1.0f / 8.0f)), bz = int(fz * (1.0f / 8.0f));
  if (bx >= g.nbx || by >= g.nby || bz >= g.nbz) return -1;
  return (long long)bx + (long long)g.nbx * ((long long)by + (long long)g.nby * bz);
}

}  // namespace scanforge::core
