#pragma once
// The CUDA integrator (see cuda_integrator.cu for the method). Internal to the CUDA backend
// and its benchmarks; the library reaches it only through dispatch.cpp.
#include <cuda_runtime.h>

#include <cstring>
#include <memory>
#include <stdexcept>

#include "backend/cuda/cuda_check.hpp"
#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge::cuda {

/// Frames are integrated in batches of up to kMaxBatch: one launch of each kernel per batch,
/// whose blocks loop over the batch's frames in order (a voxel sees its frames one after the
/// other, as on the CPU, so the result is bitwise the same). At 256x192 a frame's work is a few
/// microseconds, less than the launches of its six kernels and the pyramid's levels.
constexpr int kMaxBatch = 16;

struct FrameArgs {
  core::CameraF cam;         // world -> camera
  core::GridRaysF rays;      // the pixels' viewing rays in grid units (back-projection)
  core::GridInCameraF gc;    // voxel centres in camera coordinates
  const float* depth;        // device
  const std::uint8_t* conf;  // device, or nullptr
};

/// Everything the kernels need about one batch, passed by value (kernel parameters).
struct BatchArgs {
  FrameArgs f[kMaxBatch];
  int count;                     // frames in this batch (1..kMaxBatch), all of one size
  int samples;                   // samples per pixel segment
  int pyr_stride;                // floats per frame in the pyramid buffer
  core::DepthPyramidView pyr;    // the pyramid layout; data = frame 0's pyramid
};
static_assert(sizeof(BatchArgs) < 4000, "kernel parameters are limited to 4 KB");

/// One frame whose depth (and confidence) already live on the device.
struct DeviceFrame {
  const float* depth;
  const std::uint8_t* conf;  // or nullptr
  const Frame* meta;         // pose, intrinsics, size (its pixel vectors are not read)
};

__global__ void mark_blocks(const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, core::BlockGridF g,
                            unsigned* __restrict__ masks, unsigned* __restrict__ list,
                            unsigned* __restrict__ count, unsigned capacity);
__global__ void __launch_bounds__(512) integrate_blocks(Voxel* __restrict__ vox, std::uint8_t* __restrict__ touched,
                                 const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, int nx, int ny, int nz, int nbx,
                                 int nby, const unsigned* __restrict__ list, const unsigned* __restrict__ count,
                                 unsigned* __restrict__ masks, unsigned long long* __restrict__ updated);
__global__ void init_volume(Voxel* vox, std::size_t n);
__global__ void pyramid_base(const __grid_constant__ BatchArgs a, core::IntegrateParamsF p, float* __restrict__ pyr);
__global__ void pyramid_up(float* __restrict__ pyr, int stride, int in_off, int wi, int hi, int out_off, int wo,
                           int ho);
__global__ void carve_blocks(core::BlockGridF g, const __grid_constant__ BatchArgs a, core::IntegrateParamsF p,
                             std::uint8_t* __restrict__ free_blocks, std::uint8_t* __restrict__ empty_count);

/// Level sizes and offsets of the min-depth pyramid (as build_depth_pyramid lays it out).
inline core::DepthPyramidView pyramid_layout(int w, int h) {
  core::DepthPyramidView v;
  int total = 0, levels = 0;
  for (int lw = w, lh = h; levels < 16; ++levels) {
    v.w[levels] = lw;
    v.h[levels] = lh;
    v.offset[levels] = total;
    total += lw * lh;
    if (lw == 1 && lh == 1) { ++levels; break; }
    lw = (lw + 1) / 2;
    lh = (lh + 1) / 2;
  }
  v.levels = levels;
  return v;
}

class CudaIntegrator final : public Integrator {
 public:
  CudaIntegrator(const VolumeGeometry& g, const IntegrationParams& p) : host_(g), params_(p) {
    pf_ = core_params(p);
    grid_ = block_grid(g);
    const float block_m = float(g.voxel_size_m) * kBlockSide;
    samples_ = core::segment_samples(core::segment_length(pf_), block_m);
    SF_CUDA(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking));
    for (auto& s : slots_) SF_CUDA(cudaEventCreateWithFlags(&s.free, cudaEventDisableTiming));
    vox_.resize(g.voxel_count());
    touched_.resize(g.block_count());
    masks_.resize(g.block_count());
    list_.resize(g.block_count());
    counters_.resize(1);
    updated_.resize(1);
    init_volume<<<1024, 256, 0, stream_>>>(vox_.get(), g.voxel_count());
    SF_CUDA_LAUNCH("init_volume");
    SF_CUDA(cudaMemsetAsync(touched_.get(), 0, g.block_count(), stream_));
    free_.resize(g.block_count());
    SF_CUDA(cudaMemsetAsync(free_.get(), 0, g.block_count(), stream_));
    empty_count_.resize(g.block_count());
    SF_CUDA(cudaMemsetAsync(empty_count_.get(), 0, g.block_count(), stream_));
    SF_CUDA(cudaMemsetAsync(masks_.get(), 0, g.block_count() * sizeof(unsigned), stream_));
    SF_CUDA(cudaMemsetAsync(updated_.get(), 0, sizeof(unsigned long long), stream_));
    int dev = 0;
    SF_CUDA(cudaGetDevice(&dev));
    SF_CUDA(cudaDeviceGetAttribute(&sms_, cudaDevAttrMultiProcessorCount, dev));
  }
  ~CudaIntegrator() override {
    cudaStreamSynchronize(stream_);
    for (auto& s : slots_) cudaEventDestroy(s.free);
    cudaStreamDestroy(stream_);
  }

  std::size_t integrate(const Frame& f) override {
    integrate_async(f);
    const std::size_t total = total_updates();
    const std::size_t delta = total - last_total_;
    last_total_ = total;
    return delta;
  }

  std::size_t total_updates() override {
    flush();
    SF_CUDA(cudaMemcpyAsync(&total_host_, updated_.get(), sizeof total_host_, cudaMemcpyDeviceToHost, stream_));
    SF_CUDA(cudaStreamSynchronize(stream_));
    return std::size_t(total_host_);
  }

  /// Copies the frame into the current batch's pinned staging slot and returns; the batch goes
  /// to the GPU when it is full (kMaxBatch frames), when a frame of another size or
  /// confidence layout arrives, or when the results are asked for (total_updates, volume).
  /// Two slots: the host fills one while the GPU uploads and integrates the other.
  void integrate_async(const Frame& f) override {
    validate_frame(f);
    Slot* s = &slots_[slot_];
    const bool has_conf = !f.confidence.empty();
    if (s->n > 0 && (s->w != f.width || s->h != f.height || s->has_conf != has_conf)) {
      flush();
      s = &slots_[slot_];
    }
    const std::size_t npix = std::size_t(f.width) * f.height;
    if (s->n == 0) {
      // Wait until the GPU has finished reading this slot (the batch before the last).
      SF_CUDA(cudaEventSynchronize(s->free));
      s->w = f.width;
      s->h = f.height;
      s->has_conf = has_conf;
      s->pinned_depth.resize(npix * kMaxBatch);
      s->depth.resize(npix * kMaxBatch);
      if (has_conf) {
        s->pinned_conf.resize(npix * kMaxBatch);
        s->conf.resize(npix * kMaxBatch);
      }
    }
    std::memcpy(s->pinned_depth.get() + s->n * npix, f.depth_m.data(), npix * sizeof(float));
    if (has_conf) std::memcpy(s->pinned_conf.get() + s->n * npix, f.confidence.data(), npix);
    s->args[s->n] = frame_args(f, nullptr, nullptr);
    if (++s->n == kMaxBatch) flush();
  }

  /// Sends the frames staged so far to the GPU (asynchronous).
  void flush() {
    Slot& s = slots_[slot_];
    if (s.n == 0) return;
    const std::size_t npix = std::size_t(s.w) * s.h;
    SF_CUDA(cudaMemcpyAsync(s.depth.get(), s.pinned_depth.get(), s.n * npix * sizeof(float), cudaMemcpyHostToDevice,
                            stream_));
    if (s.has_conf)
      SF_CUDA(cudaMemcpyAsync(s.conf.get(), s.pinned_conf.get(), s.n * npix, cudaMemcpyHostToDevice, stream_));
    for (int i = 0; i < s.n; ++i) {
      s.args[i].depth = s.depth.get() + i * npix;
      s.args[i].conf = s.has_conf ? s.conf.get() + i * npix : nullptr;
    }
    integrate_args(s.args, s.n, s.w, s.h);
    SF_CUDA(cudaEventRecord(s.free, stream_));
    s.n = 0;
    slot_ ^= 1;
  }

  /// Integrates up to kMaxBatch frames whose pixels already live on the device, all of one
  /// size, in order. Asynchronous on stream(). Used by flush and by the benchmarks (frames
  /// resident on the GPU, CUDA graphs).
  void integrate_device(const DeviceFrame* frames, int n) {
    if (n < 1 || n > kMaxBatch) throw std::invalid_argument("CUDA integration: a batch holds 1 to 16 frames");
    FrameArgs fa[kMaxBatch];
    const int w = frames[0].meta->width, h = frames[0].meta->height;
    for (int i = 0; i < n; ++i) {
      if (frames[i].meta->width != w || frames[i].meta->height != h)
        throw std::invalid_argument("CUDA integration: a batch's frames differ in size");
      fa[i] = frame_args(*frames[i].meta, frames[i].depth, frames[i].conf);
    }
    integrate_args(fa, n, w, h);
  }
  cudaStream_t stream() const { return stream_; }

 private:
  FrameArgs frame_args(const Frame& f, const float* depth, const std::uint8_t* conf) const {
    const VolumeGeometry& g = host_.geometry();
    return FrameArgs{camera_of(f), grid_rays(g, f), grid_in_camera(g, f), depth, conf};
  }

  void integrate_args(const FrameArgs* fa, int n, int w, int h) {
    const VolumeGeometry& g = host_.geometry();
    BatchArgs a{};
    a.count = n;
    a.samples = samples_;
    for (int i = 0; i < n; ++i) a.f[i] = fa[i];
    a.pyr = pyramid_layout(w, h);
    a.pyr_stride = a.pyr.offset[a.pyr.levels - 1] + 1;
    pyramid_.resize(std::size_t(a.pyr_stride) * kMaxBatch);
    a.pyr.data = pyramid_.get();

    SF_CUDA(cudaMemsetAsync(counters_.get(), 0, sizeof(unsigned), stream_));
    dim3 tb(32, 8), gb((w + 31) / 32, (h + 7) / 8, n);
    mark_blocks<<<gb, tb, 0, stream_>>>(a, pf_, grid_, masks_.get(), list_.get(), counters_.get(),
                                        unsigned(list_.size()));
    SF_CUDA_LAUNCH("mark_blocks");
    integrate_blocks<<<sms_ * 4, 512, 0, stream_>>>(vox_.get(), touched_.get(), a, pf_, g.nx, g.ny, g.nz, g.bx(),
                                                    g.by(), list_.get(), counters_.get(), masks_.get(),
                                                    updated_.get());
    SF_CUDA_LAUNCH("integrate_blocks");
    // Space carving at block resolution: the min-depth pyramids, then one thread per block.
    const int n0 = w * h;
    pyramid_base<<<dim3((n0 + 255) / 256, n), 256, 0, stream_>>>(a, pf_, pyramid_.get());
    SF_CUDA_LAUNCH("pyramid_base");
    for (int L = 1; L < a.pyr.levels; ++L) {
      const int nl = a.pyr.w[L] * a.pyr.h[L];
      pyramid_up<<<dim3((nl + 255) / 256, n), 256, 0, stream_>>>(pyramid_.get(), a.pyr_stride, a.pyr.offset[L - 1],
                                                                  a.pyr.w[L - 1], a.pyr.h[L - 1], a.pyr.offset[L],
                                                                  a.pyr.w[L], a.pyr.h[L]);
      SF_CUDA_LAUNCH("pyramid_up");
    }
    const unsigned nb = unsigned(g.block_count());
    carve_blocks<<<(nb + 127) / 128, 128, 0, stream_>>>(grid_, a, pf_, free_.get(), empty_count_.get());
    SF_CUDA_LAUNCH("carve_blocks");
    dirty_ = true;
  }

 public:
  const TsdfVolume& volume() override {
    flush();
    if (dirty_) {
      SF_CUDA(cudaMemcpyAsync(host_.data(), vox_.get(), host_.size() * sizeof(Voxel), cudaMemcpyDeviceToHost, stream_));
      SF_CUDA(cudaMemcpyAsync(host_.touched_blocks().data(), touched_.get(), host_.touched_blocks().size(),
                              cudaMemcpyDeviceToHost, stream_));
      SF_CUDA(cudaMemcpyAsync(host_.free_blocks().data(), free_.get(), host_.free_blocks().size(),
                              cudaMemcpyDeviceToHost, stream_));
      SF_CUDA(cudaStreamSynchronize(stream_));
      dirty_ = false;
    }
    return host_;
  }
  Device device() const override { return Device::cuda; }
  const IntegrationParams& params() const override { return params_; }

  /// Device pointer to the voxels (for the CUDA extraction, which avoids the download).
  /// Frames still staged are not in it: call flush() and synchronise stream() first.
  const Voxel* device_voxels() const { return vox_.get(); }

 private:
  struct Slot {
    PinnedBuffer<float> pinned_depth;
    PinnedBuffer<std::uint8_t> pinned_conf;
    DeviceBuffer<float> depth;
    DeviceBuffer<std::uint8_t> conf;
    FrameArgs args[kMaxBatch];  // camera and grid of each staged frame
    cudaEvent_t free{};
    int n = 0, w = 0, h = 0;
    bool has_conf = false;
  };
  TsdfVolume host_;
  IntegrationParams params_;
  core::IntegrateParamsF pf_{};
  core::BlockGridF grid_{};
  int samples_ = 2;
  cudaStream_t stream_{};
  Slot slots_[2];
  int slot_ = 0, sms_ = 1;
  DeviceBuffer<Voxel> vox_;
  DeviceBuffer<std::uint8_t> touched_, free_, empty_count_;
  DeviceBuffer<float> pyramid_;
  DeviceBuffer<unsigned> masks_, list_, counters_;
  DeviceBuffer<unsigned long long> updated_;
  unsigned long long total_host_ = 0;
  std::size_t last_total_ = 0;
  bool dirty_ = false;
};


}  // namespace scanforge::cuda
