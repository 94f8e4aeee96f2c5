// CUDA integration: the same two passes as the CPU backend (src/integrate/cpu_integrator.cpp),
// on the same per-voxel math (src/core/tsdf_math.hpp, compiled here for the device with FMA
// contraction off, so every voxel gets bitwise the CPU's value).
//
// Per batch of up to 16 frames (cuda_integrator.cuh), on one explicit stream and without any
// host synchronisation:
//   1. the depth (and confidence) images are copied from a pinned staging buffer (two slots, so
//      the host fills the next batch's slot while the GPU works on this one);
//   2. mark_blocks: one thread per pixel of every frame samples its [d - mu - front, d + mu +
//      behind] segment and sets the frame's bit in the mask of every block it passes through;
//      a block joins the batch's list when its mask goes from 0 to non-zero;
//   3. integrate_blocks: a persistent grid walks that list, one 8^3 block per CUDA block of
//      512 threads, one voxel per thread, which applies the block's frames in order;
//   4. the min-depth pyramids and the block carving, every frame in order.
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



__global__ void mark_blocks(const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, core::BlockGridF g,
                            unsigned* __restrict__ masks, unsigned* __restrict__ list,
                            unsigned* __restrict__ count, unsigned capacity) {
  const int k = blockIdx.z;
  const FrameArgs& fa = a.f[k];
  const int u = blockIdx.x * blockDim.x + threadIdx.x;
  const int v = blockIdx.y * blockDim.y + threadIdx.y;
  if (u >= fa.cam.width || v >= fa.cam.height) return;
  const int pix = v * fa.cam.width + u;
  const float d = fa.depth[pix];
  if (!(d >= p.min_depth_m) || !(d <= p.max_depth_m)) return;
  if (fa.conf && !(core::pixel_conf_weight(p, fa.conf, std::size_t(pix)) > 0.0f)) return;
  const float rx = (float(u) - fa.cam.cx) / fa.cam.fx, ry = (float(v) - fa.cam.cy) / fa.cam.fy;
  const core::PixelRayG ray = core::pixel_ray(fa.rays, rx, ry);
  const unsigned bit = 1u << k;
  long long last = -1;
  for (int s = 0; s < a.samples; ++s) {
    const float z = core::segment_sample_z(p, d, s, a.samples);
    if (z <= 0.0f) continue;
    const long long b = core::block_on_ray(g, ray, z);
    if (b < 0 || b == last) continue;
    last = b;
    // A plain load first, as on the CPU: nearly every sample lands in a block that some
    // thread claimed for this frame already. A stale value only costs the atomic below.
    if (*static_cast<volatile unsigned*>(&masks[b]) & bit) continue;
    // The block joins the batch's list when its first frame claims it.
    if (atomicOr(&masks[b], bit) == 0u) {
      const unsigned slot = atomicAdd(count, 1u);
      if (slot < capacity) list[slot] = unsigned(b);
    }
  }
}

__global__ void __launch_bounds__(512) integrate_blocks(Voxel* __restrict__ vox, std::uint8_t* __restrict__ touched,
                                 const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, int nx, int ny, int nz, int nbx,
                                 int nby, const unsigned* __restrict__ list, const unsigned* __restrict__ count,
                                 unsigned* __restrict__ masks, unsigned long long* __restrict__ updated) {
  __shared__ unsigned frames_of_block;
  const unsigned n = *count;
  const int lx = threadIdx.x & 7, ly = (threadIdx.x >> 3) & 7, lz = threadIdx.x >> 6;
  unsigned local = 0;
  for (unsigned i = blockIdx.x; i < n; i += gridDim.x) {
    const unsigned b = list[i];
    if (threadIdx.x == 0) {
      frames_of_block = masks[b];
      masks[b] = 0u;  // ready for the next batch (mark_blocks of this batch has finished)
      touched[b] = 1;
    }
    __syncthreads();
    const unsigned m = frames_of_block;
    const int bx = int(b % unsigned(nbx)), by = int((b / unsigned(nbx)) % unsigned(nby)),
              bz = int(b / (unsigned(nbx) * unsigned(nby)));
    const int x = bx * 8 + lx, y = by * 8 + ly, z = bz * 8 + lz;
    if (x < nx && y < ny && z < nz) {
      Voxel& vx = vox[std::size_t(x) + std::size_t(nx) * (std::size_t(y) + std::size_t(ny) * z)];
      float t = vx.tsdf, w = vx.weight;
      bool changed = false;
      // The block's frames in the batch's order: the voxel's sequence of updates is the CPU's.
      for (unsigned left = m; left; left &= left - 1u) {
        const FrameArgs& fa = a.f[__ffs(left) - 1];
        float rc[3], xc, yc, zc;
        core::grid_row_in_camera(fa.gc, y, z, rc);
        core::grid_voxel_in_camera(fa.gc, rc, x, xc, yc, zc);
        if (core::integrate_voxel_cam(t, w, xc, yc, zc, fa.cam, fa.depth, fa.conf, p)) {
          changed = true;
          ++local;
        }
      }
      if (changed) {
        vx.tsdf = t;
        vx.weight = w;
      }
    }
    __syncthreads();  // frames_of_block is rewritten for the next block
  }
  // One atomic per warp: one per thread on this single counter serialised the kernel
  // (measured with ncu: 180 us a frame at 2% of the SMs' throughput, 35x the voxel work).
  const unsigned sum = __reduce_add_sync(0xffffffffu, local);
  if ((threadIdx.x & 31) == 0 && sum) atomicAdd(updated, (unsigned long long)sum);
}

// The min-depth pyramids (frame_blocks.hpp), one per frame of the batch (blockIdx.y), level by
// level: level 0 is the usable depth (0 elsewhere), each texel of level L the minimum of the
// (up to) four texels of level L - 1 that cover its pixels, which is the minimum over those
// pixels, as the CPU computes it. One pass per level: one thread per texel reading its whole
// footprint from level 0 left the top level's single thread reading every pixel (a frame at
// 256x192 took 980 us, 206 us after).
__global__ void pyramid_base(const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, float* __restrict__ pyr) {
  const FrameArgs& fa = a.f[blockIdx.y];
  const int n = fa.cam.width * fa.cam.height;
  const int pix = blockIdx.x * blockDim.x + threadIdx.x;
  if (pix >= n) return;
  const float d = fa.depth[pix];
  const bool ok = d >= p.min_depth_m && d <= p.max_depth_m &&
                  (!fa.conf || core::pixel_conf_weight(p, fa.conf, std::size_t(pix)) > 0.0f);
  pyr[std::size_t(blockIdx.y) * a.pyr_stride + pix] = ok ? d : 0.0f;
}

__global__ void pyramid_up(float* __restrict__ pyr, int stride, int in_off, int wi, int hi, int out_off, int wo,
                           int ho) {
  const int t = blockIdx.x * blockDim.x + threadIdx.x;
  if (t >= wo * ho) return;
  const float* in = pyr + std::size_t(blockIdx.y) * stride + in_off;
  const int i = 2 * (t % wo), j = 2 * (t / wo);
  float m = in[j * wi + i];
  if (i + 1 < wi) m = fminf(m, in[j * wi + i + 1]);
  if (j + 1 < hi) {
    m = fminf(m, in[(j + 1) * wi + i]);
    if (i + 1 < wi) m = fminf(m, in[(j + 1) * wi + i + 1]);
  }
  pyr[std::size_t(blockIdx.y) * stride + out_off + t] = m;
}

// One thread per block of the grid, the batch's frames in order (as the CPU carves frame by
// frame; carving reads and writes only these two per-block arrays, never the voxels).
__global__ void carve_blocks(core::BlockGridF g, const __grid_constant__ BatchArgs a, core::IntegrateParamsF p,
                             std::uint8_t* __restrict__ free_blocks, std::uint8_t* __restrict__ empty_count) {
  const unsigned b = blockIdx.x * blockDim.x + threadIdx.x;
  const unsigned nb = unsigned(g.nbx) * unsigned(g.nby) * unsigned(g.nbz);
  if (b >= nb || free_blocks[b]) return;
  const int bx = int(b % unsigned(g.nbx)), by = int((b / unsigned(g.nbx)) % unsigned(g.nby)),
            bz = int(b / (unsigned(g.nbx) * unsigned(g.nby)));
  std::uint8_t cnt = empty_count[b], freed = 0;
  for (int k = 0; k < a.count && !freed; ++k)
    if (core::block_seen_empty(g, a.f[k].cam, a.pyr, p, bx, by, bz, std::size_t(k) * a.pyr_stride))
      freed = core::count_empty_view(cnt, p);
  empty_count[b] = cnt;
  if (freed) free_blocks[b] = 1;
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
