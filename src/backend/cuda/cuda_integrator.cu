// CUDA integration: the same two passes as the CPU backend (src/integrate/cpu_integrator.cpp),
// on the same per-voxel math (src/core/tsdf_math.hpp, compiled here for the device with FMA
// contraction off, so every voxel gets bitwise the CPU's value).
//
// Per frame, on one explicit stream and without any host synchronisation:
//   1. the depth (and confidence) image is copied from a pinned staging buffer (two slots, so
//      the host fills the next frame's slot while the GPU works on this one);
//   2. mark_blocks: one thread per pixel samples its [d - mu, d + mu + behind] segment and appends every block it
//      passes through to a device list, once per frame (atomicExch on a per-block frame stamp);
//   3. integrate_blocks: a persistent grid walks that list, one 8^3 block per CUDA block of
//      512 threads, one voxel per thread.
// Only blocks near the measured surface are touched, so the cost follows what the frame sees,
// not the size of the grid.
#include <cuda_runtime.h>

#include <cstring>
#include <memory>

#include "backend/cuda/cuda_check.hpp"
#include "backend/cuda/cuda_integrator.cuh"
#include "backend/cuda_backend.hpp"
#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"

namespace scanforge::cuda {



__global__ void mark_blocks(const float* __restrict__ depth, const std::uint8_t* __restrict__ conf,
                            FrameArgs fa, core::IntegrateParamsF p, core::BlockGridF g,
                            unsigned* __restrict__ stamps, unsigned* __restrict__ list,
                            unsigned* __restrict__ count, unsigned capacity) {
  const int u = blockIdx.x * blockDim.x + threadIdx.x;
  const int v = blockIdx.y * blockDim.y + threadIdx.y;
  if (u >= fa.cam.width || v >= fa.cam.height) return;
  const int pix = v * fa.cam.width + u;
  const float d = depth[pix];
  if (!(d >= p.min_depth_m) || !(d <= p.max_depth_m)) return;
  if (conf && !(p.conf_weight[conf[pix] > 2 ? 2 : conf[pix]] > 0.0f)) return;
  const float rx = (float(u) - fa.cam.cx) / fa.cam.fx, ry = (float(v) - fa.cam.cy) / fa.cam.fy;
  const core::PixelRayG ray = core::pixel_ray(fa.rays, rx, ry);
  long long last = -1;
  for (int s = 0; s < fa.samples; ++s) {
    const float z = core::segment_sample_z(p, d, s, fa.samples);
    if (z <= 0.0f) continue;
    const long long b = core::block_on_ray(g, ray, z);
    if (b < 0 || b == last) continue;
    last = b;
    // A plain load first, as on the CPU: nearly every sample lands in a block that some
    // thread claimed this frame already. A stale value only costs the atomic below.
    if (*static_cast<volatile unsigned*>(&stamps[b]) == fa.stamp) continue;
    if (atomicExch(&stamps[b], fa.stamp) != fa.stamp) {
      const unsigned slot = atomicAdd(count, 1u);
      if (slot < capacity) list[slot] = unsigned(b);
    }
  }
}

__global__ void __launch_bounds__(512) integrate_blocks(Voxel* __restrict__ vox, std::uint8_t* __restrict__ touched,
                                 const float* __restrict__ depth, const std::uint8_t* __restrict__ conf, FrameArgs fa,
                                 core::IntegrateParamsF p, core::GridInCameraF gc, int nx, int ny, int nz, int nbx,
                                 int nby, const unsigned* __restrict__ list,
                                 const unsigned* __restrict__ count, unsigned long long* __restrict__ updated) {
  const unsigned n = *count;
  const int lx = threadIdx.x & 7, ly = (threadIdx.x >> 3) & 7, lz = threadIdx.x >> 6;
  unsigned local = 0;
  for (unsigned i = blockIdx.x; i < n; i += gridDim.x) {
    const unsigned b = list[i];
    const int bx = int(b % unsigned(nbx)), by = int((b / unsigned(nbx)) % unsigned(nby)),
              bz = int(b / (unsigned(nbx) * unsigned(nby)));
    if (threadIdx.x == 0) touched[b] = 1;
    const int x = bx * 8 + lx, y = by * 8 + ly, z = bz * 8 + lz;
    if (x < nx && y < ny && z < nz) {
      Voxel& vx = vox[std::size_t(x) + std::size_t(nx) * (std::size_t(y) + std::size_t(ny) * z)];
      float t = vx.tsdf, w = vx.weight;
      float rc[3], xc, yc, zc;
      core::grid_row_in_camera(gc, y, z, rc);
      core::grid_voxel_in_camera(gc, rc, x, xc, yc, zc);
      if (core::integrate_voxel_cam(t, w, xc, yc, zc, fa.cam, depth, conf, p)) {
        vx.tsdf = t;
        vx.weight = w;
        ++local;
      }
    }
  }
  // One atomic per warp: one per thread on this single counter serialised the kernel
  // (measured with ncu: 180 us a frame at 2% of the SMs' throughput, 35x the voxel work).
  const unsigned sum = __reduce_add_sync(0xffffffffu, local);
  if ((threadIdx.x & 31) == 0 && sum) atomicAdd(updated, (unsigned long long)sum);
}

// The min-depth pyramid (frame_blocks.hpp), level by level: level 0 is the usable depth (0
// elsewhere), each texel of level L the minimum of the (up to) four texels of level L - 1 that
// cover its pixels, which is the minimum over those pixels, as the CPU computes it. One pass
// per level: one thread per texel reading its whole footprint from level 0 left the top
// level's single thread reading every pixel (a frame at 256x192 took 980 us, 206 us after).
__global__ void pyramid_base(const float* __restrict__ depth, const std::uint8_t* __restrict__ conf,
                             core::IntegrateParamsF p, int n, float* __restrict__ out) {
  const int pix = blockIdx.x * blockDim.x + threadIdx.x;
  if (pix >= n) return;
  const float d = depth[pix];
  const bool ok = d >= p.min_depth_m && d <= p.max_depth_m && (!conf || p.conf_weight[conf[pix] > 2 ? 2 : conf[pix]] > 0.0f);
  out[pix] = ok ? d : 0.0f;
}

__global__ void pyramid_up(const float* __restrict__ in, int wi, int hi, float* __restrict__ out, int wo, int ho) {
  const int t = blockIdx.x * blockDim.x + threadIdx.x;
  if (t >= wo * ho) return;
  const int i = 2 * (t % wo), j = 2 * (t / wo);
  float m = in[j * wi + i];
  if (i + 1 < wi) m = fminf(m, in[j * wi + i + 1]);
  if (j + 1 < hi) {
    m = fminf(m, in[(j + 1) * wi + i]);
    if (i + 1 < wi) m = fminf(m, in[(j + 1) * wi + i + 1]);
  }
  out[t] = m;
}

__global__ void carve_blocks(core::BlockGridF g, core::CameraF cam, core::DepthPyramidView pyr,
                             core::IntegrateParamsF p, std::uint8_t* __restrict__ free_blocks,
                             std::uint8_t* __restrict__ empty_count) {
  const unsigned b = blockIdx.x * blockDim.x + threadIdx.x;
  const unsigned nb = unsigned(g.nbx) * unsigned(g.nby) * unsigned(g.nbz);
  if (b >= nb || free_blocks[b]) return;
  const int bx = int(b % unsigned(g.nbx)), by = int((b / unsigned(g.nbx)) % unsigned(g.nby)),
            bz = int(b / (unsigned(g.nbx) * unsigned(g.nby)));
  if (core::block_seen_empty(g, cam, pyr, p, bx, by, bz)) free_blocks[b] = core::count_empty_view(empty_count[b], p);
}

__global__ void init_volume(Voxel* vox, std::size_t n) {
  for (std::size_t i = blockIdx.x * std::size_t(blockDim.x) + threadIdx.x; i < n;
       i += std::size_t(gridDim.x) * blockDim.x)
    vox[i] = Voxel{1.0f, 0.0f};
}


bool available() {
  int n = 0;
  if (cudaGetDeviceCount(&n) != cudaSuccess) {
    cudaGetLastError();
    return false;
  }
  return n > 0;
}

std::unique_ptr<Integrator> make_integrator(const VolumeGeometry& geometry, const IntegrationParams& params) {
  return std::make_unique<CudaIntegrator>(geometry, params);
}

}  // namespace scanforge::cuda
