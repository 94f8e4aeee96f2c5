#pragma once
// The CUDA integrator (see cuda_integrator.cu for the method). Internal to the CUDA backend
// and its benchmarks; the library reaches it only through dispatch.cpp.
#include <cuda_runtime.h>

#include <cstring>
#include <memory>

#include "backend/cuda/cuda_check.hpp"
#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge::cuda {

struct FrameArgs {
  core::CameraF cam;     // world -> camera
  core::GridRaysF rays;  // the pixels' viewing rays in grid units (back-projection)
  int samples;
  unsigned stamp;
};

__global__ void mark_blocks(const float* __restrict__ depth, const std::uint8_t* __restrict__ conf,
                            FrameArgs fa, core::IntegrateParamsF p, core::BlockGridF g,
                            unsigned* __restrict__ stamps, unsigned* __restrict__ list,
                            unsigned* __restrict__ count, unsigned capacity);
__global__ void __launch_bounds__(512) integrate_blocks(Voxel* __restrict__ vox, std::uint8_t* __restrict__ touched,
                                 const float* __restrict__ depth, const std::uint8_t* __restrict__ conf, FrameArgs fa,
                                 core::IntegrateParamsF p, core::GridInCameraF gc, int nx, int ny, int nz, int nbx,
                                 int nby, const unsigned* __restrict__ list,
                                 const unsigned* __restrict__ count, unsigned long long* __restrict__ updated);
__global__ void init_volume(Voxel* vox, std::size_t n);
__global__ void pyramid_base(const float* __restrict__ depth, const std::uint8_t* __restrict__ conf,
                             core::IntegrateParamsF p, int n, float* __restrict__ out);
__global__ void pyramid_up(const float* __restrict__ in, int wi, int hi, float* __restrict__ out, int wo, int ho);
__global__ void carve_blocks(core::BlockGridF g, core::CameraF cam, core::DepthPyramidView pyr,
                             core::IntegrateParamsF p, std::uint8_t* __restrict__ free_blocks,
                             std::uint8_t* __restrict__ empty_count);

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
    SF_CUDA(cudaStreamCreateWithFlags(&stream_, cudaStreamNonBlocking));
    for (auto& e : slot_free_) SF_CUDA(cudaEventCreateWithFlags(&e, cudaEventDisableTiming));
    vox_.resize(g.voxel_count());
    touched_.resize(g.block_count());
    stamps_.resize(g.block_count());
    list_.resize(g.block_count());
    counters_.resize(2);
    updated_.resize(1);
    init_volume<<<1024, 256, 0, stream_>>>(vox_.get(), g.voxel_count());
    SF_CUDA_LAUNCH("init_volume");
    SF_CUDA(cudaMemsetAsync(touched_.get(), 0, g.block_count(), stream_));
    free_.resize(g.block_count());
    SF_CUDA(cudaMemsetAsync(free_.get(), 0, g.block_count(), stream_));
    empty_count_.resize(g.block_count());
    SF_CUDA(cudaMemsetAsync(empty_count_.get(), 0, g.block_count(), stream_));
    SF_CUDA(cudaMemsetAsync(stamps_.get(), 0, g.block_count() * sizeof(unsigned), stream_));
    SF_CUDA(cudaMemsetAsync(updated_.get(), 0, sizeof(unsigned long long), stream_));
    int dev = 0;
    SF_CUDA(cudaGetDevice(&dev));
    SF_CUDA(cudaDeviceGetAttribute(&sms_, cudaDevAttrMultiProcessorCount, dev));
  }
  ~CudaIntegrator() override {
    cudaStreamSynchronize(stream_);
    for (auto& e : slot_free_) cudaEventDestroy(e);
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
    SF_CUDA(cudaMemcpyAsync(&total_host_, updated_.get(), sizeof total_host_, cudaMemcpyDeviceToHost, stream_));
    SF_CUDA(cudaStreamSynchronize(stream_));
    return std::size_t(total_host_);
  }

  void integrate_async(const Frame& f) override {
    validate_frame(f);
    const std::size_t npix = std::size_t(f.width) * f.height;
    const int s = slot_;
    slot_ ^= 1;
    // Wait until the GPU has finished reading this staging slot (two frames ago).
    SF_CUDA(cudaEventSynchronize(slot_free_[s]));
    pinned_depth_[s].resize(npix);
    depth_[s].resize(npix);
    std::memcpy(pinned_depth_[s].get(), f.depth_m.data(), npix * sizeof(float));
    SF_CUDA(cudaMemcpyAsync(depth_[s].get(), pinned_depth_[s].get(), npix * sizeof(float), cudaMemcpyHostToDevice,
                            stream_));
    const std::uint8_t* dconf = nullptr;
    if (!f.confidence.empty()) {
      pinned_conf_[s].resize(npix);
      conf_[s].resize(npix);
      std::memcpy(pinned_conf_[s].get(), f.confidence.data(), npix);
      SF_CUDA(cudaMemcpyAsync(conf_[s].get(), pinned_conf_[s].get(), npix, cudaMemcpyHostToDevice, stream_));
      dconf = conf_[s].get();
    }
    integrate_device(depth_[s].get(), dconf, f);
    SF_CUDA(cudaEventRecord(slot_free_[s], stream_));
  }

  /// Integrates a frame whose depth (and confidence, or nullptr) already live on the device;
  /// `f` supplies the pose, intrinsics and size only. Asynchronous on stream(). Used by
  /// integrate_async and by the benchmarks (frames resident on the GPU, CUDA graphs).
  void integrate_device(const float* d_depth, const std::uint8_t* dconf, const Frame& f) {
    FrameArgs fa{};
    fa.cam = camera_of(f);
    fa.rays = grid_rays(host_.geometry(), f);
    const float block_m = float(host_.geometry().voxel_size_m) * kBlockSide;
    fa.samples = core::segment_samples(core::segment_length(pf_), block_m);
    fa.stamp = ++frame_counter_;
    SF_CUDA(cudaMemsetAsync(counters_.get(), 0, sizeof(unsigned), stream_));
    dim3 tb(32, 8), gb((f.width + 31) / 32, (f.height + 7) / 8);
    mark_blocks<<<gb, tb, 0, stream_>>>(d_depth, dconf, fa, pf_, grid_, stamps_.get(), list_.get(),
                                        counters_.get(), unsigned(list_.size()));
    SF_CUDA_LAUNCH("mark_blocks");
    const VolumeGeometry& g = host_.geometry();
    integrate_blocks<<<sms_ * 4, 512, 0, stream_>>>(vox_.get(), touched_.get(), d_depth, dconf, fa, pf_,
                                                    grid_in_camera(g, f), g.nx, g.ny, g.nz, g.bx(), g.by(),
                                                    list_.get(), counters_.get(), updated_.get());
    SF_CUDA_LAUNCH("integrate_blocks");
    // Space carving at block resolution: the min-depth pyramid, then one thread per block.
    core::DepthPyramidView pyr = pyramid_layout(f.width, f.height);
    pyramid_.resize(std::size_t(pyr.offset[pyr.levels - 1]) + 1);
    const int n0 = pyr.w[0] * pyr.h[0];
    pyramid_base<<<(n0 + 255) / 256, 256, 0, stream_>>>(d_depth, dconf, pf_, n0, pyramid_.get());
    SF_CUDA_LAUNCH("pyramid_base");
    for (int L = 1; L < pyr.levels; ++L) {
      const int n = pyr.w[L] * pyr.h[L];
      pyramid_up<<<(n + 255) / 256, 256, 0, stream_>>>(pyramid_.get() + pyr.offset[L - 1], pyr.w[L - 1], pyr.h[L - 1],
                                                      pyramid_.get() + pyr.offset[L], pyr.w[L], pyr.h[L]);
      SF_CUDA_LAUNCH("pyramid_up");
    }
    pyr.data = pyramid_.get();
    const unsigned nb = unsigned(g.block_count());
    carve_blocks<<<(nb + 127) / 128, 128, 0, stream_>>>(grid_, fa.cam, pyr, pf_, free_.get(), empty_count_.get());
    SF_CUDA_LAUNCH("carve_blocks");
    dirty_ = true;
  }
  cudaStream_t stream() const { return stream_; }

  const TsdfVolume& volume() override {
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
  const Voxel* device_voxels() const { return vox_.get(); }

 private:
  TsdfVolume host_;
  IntegrationParams params_;
  core::IntegrateParamsF pf_{};
  core::BlockGridF grid_{};
  cudaStream_t stream_{};
  cudaEvent_t slot_free_[2]{};
  int slot_ = 0, sms_ = 1;
  PinnedBuffer<float> pinned_depth_[2];
  PinnedBuffer<std::uint8_t> pinned_conf_[2];
  DeviceBuffer<float> depth_[2];
  DeviceBuffer<std::uint8_t> conf_[2];
  DeviceBuffer<Voxel> vox_;
  DeviceBuffer<std::uint8_t> touched_, free_, empty_count_;
  DeviceBuffer<float> pyramid_;
  DeviceBuffer<unsigned> stamps_, list_, counters_;
  DeviceBuffer<unsigned long long> updated_;
  unsigned frame_counter_ = 0;
  unsigned long long total_host_ = 0;
  std::size_t last_total_ = 0;
  bool dirty_ = false;
};


}  // namespace scanforge::cuda
