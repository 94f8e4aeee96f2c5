// CPU integration that touches only what a frame sees.
//
// Pass 1 walks the depth image: for every valid pixel the segment [d - mu, d + mu + behind]
// along its ray (the truncation band and the occupied band behind it) is sampled (at most half a block apart) and the 8^3 blocks it passes through are
// collected, each block once per frame (an atomic frame stamp per block). Pass 2 runs the
// shared per-voxel update (core/tsdf_math.hpp) over the voxels of those blocks only, in
// parallel over blocks. Each voxel is written by exactly one task and frames are applied in
// order, so the result is identical for any thread count. Pass 3 carves, at block resolution,
// the blocks that at least carve_frames frames have seen entirely empty (one frame is not
// enough: a heavy-tailed depth that reads centimetres too far would carve the object's inside).
#include "integrate/cpu_integrator.hpp"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <vector>

#include "core/tsdf_math.hpp"
#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/error.hpp"

namespace scanforge {
namespace {

class CpuIntegrator final : public Integrator {
 public:
  CpuIntegrator(const VolumeGeometry& g, const IntegrationParams& p)
      : volume_(g), params_(p), stamps_(g.block_count()), empty_count_(g.block_count(), 0) {
    for (auto& s : stamps_) s.store(0, std::memory_order_relaxed);
    pf_ = core_params(p);
    grid_ = block_grid(g);
  }

  std::size_t integrate(const Frame& frame) override {
    validate_frame(frame);
    const core::CameraF cam = camera_of(frame);
    const std::uint32_t stamp = ++frame_counter_;
    const float* depth = frame.depth_m.data();
    const std::uint8_t* conf = frame.confidence.empty() ? nullptr : frame.confidence.data();

    // Pass 1: blocks near the measured surface.
    const float block_m = float(volume_.geometry().voxel_size_m) * kBlockSide;
    const int samples = core::segment_samples(core::segment_length(pf_), block_m);
    const core::GridRaysF rays = grid_rays(volume_.geometry(), frame);
    // The sample offsets along a pixel's segment, the same for every pixel.
    float offset[64];
    const int n_off = samples < 64 ? samples : 64;
    for (int s = 0; s < n_off; ++s) offset[s] = core::segment_sample_offset(pf_, s, samples);
    // Camera ray directions per column and row (the kernels' expressions, computed once).
    rx_.resize(std::size_t(frame.width));
    for (int u = 0; u < frame.width; ++u) rx_[std::size_t(u)] = (float(u) - cam.cx) / cam.fx;
    const float* rx_of = rx_.data();
    tbb::enumerable_thread_specific<std::vector<std::uint32_t>> lists;
    tbb::parallel_for(tbb::blocked_range<int>(0, frame.height, 8), [&](const tbb::blocked_range<int>& r) {
      auto& local = lists.local();
      // Neighbouring pixels' s-th samples mostly fall in the same block: remembering the block
      // of each sample index skips the stamp check (a load from a random cache line) for them.
      constexpr int kRemember = 32;
      long long seen[kRemember];
      for (long long& b : seen) b = -1;
      long long last = -1;
      for (int v = r.begin(); v < r.end(); ++v) {
        const float ry = (float(v) - cam.cy) / cam.fy;
        for (int u = 0; u < frame.width; ++u) {
          const float d = depth[std::size_t(v) * frame.width + u];
          if (!(d >= pf_.min_depth_m) || !(d <= pf_.max_depth_m)) continue;
          if (conf && !(pf_.conf_weight[conf[std::size_t(v) * frame.width + u] > 2 ? 2 : conf[std::size_t(v) * frame.width + u]] > 0.0f)) continue;
          const core::PixelRayG ray = core::pixel_ray(rays, rx_of[u], ry);
          const float near = core::segment_near(pf_, d);
          for (int s = 0; s < samples; ++s) {
            const float z = near + (s < n_off ? offset[s] : core::segment_sample_offset(pf_, s, samples));
            if (z <= 0.0f) continue;
            const long long b = core::block_on_ray(grid_, ray, z);
            if (b < 0 || b == last) continue;
            last = b;
            if (s < kRemember) {
              if (seen[s] == b) continue;
              seen[s] = b;
            }
            // A plain load first: most samples land in a block already claimed this frame, and
            // an atomic exchange on a shared cache line would make the cores fight over it.
            auto& st = stamps_[std::size_t(b)];
            if (st.load(std::memory_order_relaxed) == stamp) continue;
            if (st.exchange(stamp, std::memory_order_relaxed) != stamp) local.push_back(std::uint32_t(b));
          }
        }
      }
    });
    blocks_.clear();
    for (auto& l : lists) blocks_.insert(blocks_.end(), l.begin(), l.end());
    std::sort(blocks_.begin(), blocks_.end());

    // Pass 2: the per-voxel update over the collected blocks.
    const VolumeGeometry& g = volume_.geometry();
    const int nbx = g.bx(), nby = g.by();
    const core::GridInCameraF gc = grid_in_camera(g, frame);
    Voxel* vox = volume_.data();
    auto& touched = volume_.touched_blocks();
    std::atomic<std::size_t> updated{0};
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, blocks_.size(), 4),
                      [&](const tbb::blocked_range<std::size_t>& r) {
      std::size_t n_up = 0;
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const std::uint32_t b = blocks_[i];
        touched[b] = 1;
        const int bx = int(b % nbx), by = int((b / nbx) % nby), bz = int(b / (std::size_t(nbx) * nby));
        const int x0 = bx * kBlockSide, y0 = by * kBlockSide, z0 = bz * kBlockSide;
        const int x1 = std::min(x0 + kBlockSide, g.nx), y1 = std::min(y0 + kBlockSide, g.ny),
                  z1 = std::min(z0 + kBlockSide, g.nz);
        for (int z = z0; z < z1; ++z)
          for (int y = y0; y < y1; ++y) {
            Voxel* row = vox + volume_.index(0, y, z);
            float rc[3];
            core::grid_row_in_camera(gc, y, z, rc);
            // Each row in two steps: every voxel's pixel (branch-free, vectorised), then the
            // updates of those that project into the image (integrate_voxel_cam, split).
            int pu[kBlockSide], pv[kBlockSide];
            float pz[kBlockSide];
            for (int i = 0; i < kBlockSide; ++i) {
              float xc, yc, zc;
              int u, v;
              core::grid_voxel_in_camera(gc, rc, x0 + i, xc, yc, zc);
              core::project_pixel(cam, xc, yc, zc, u, v);
              pu[i] = u;
              pv[i] = v;
              pz[i] = zc;
            }
            for (int i = 0; i < x1 - x0; ++i) {
              if (!core::in_image(cam, pu[i], pv[i])) continue;
              Voxel& vx = row[x0 + i];
              n_up += core::integrate_voxel_at(vx.tsdf, vx.weight, pz[i], pv[i] * cam.width + pu[i], depth, conf, pf_);
            }
          }
      }
      updated.fetch_add(n_up, std::memory_order_relaxed);
    });
    // Pass 3: space carving at block resolution (blocks this frame saw entirely empty).
    const core::DepthPyramidView pyr = build_depth_pyramid(frame, pf_, pyramid_);
    auto& free_blocks = volume_.free_blocks();
    const int nbz = g.bz();
    tbb::parallel_for(tbb::blocked_range<int>(0, nbz), [&](const tbb::blocked_range<int>& r) {
      for (int bz = r.begin(); bz < r.end(); ++bz)
        for (int by = 0; by < nby; ++by)
          for (int bx = 0; bx < nbx; ++bx) {
            const std::size_t b = std::size_t(bx) + std::size_t(nbx) * (std::size_t(by) + std::size_t(nby) * bz);
            if (!free_blocks[b] && core::block_seen_empty(grid_, cam, pyr, pf_, bx, by, bz))
              free_blocks[b] = core::count_empty_view(empty_count_[b], pf_);
          }
    });
    total_ += updated.load();
    return updated.load();
  }
  std::size_t total_updates() override { return total_; }

  const TsdfVolume& volume() override { return volume_; }
  Device device() const override { return Device::cpu; }
  const IntegrationParams& params() const override { return params_; }

 private:
  TsdfVolume volume_;
  IntegrationParams params_;
  core::IntegrateParamsF pf_{};
  core::BlockGridF grid_{};
  std::vector<std::atomic<std::uint32_t>> stamps_;
  std::vector<std::uint8_t> empty_count_;  // frames that saw each block empty (saturating)
  std::vector<std::uint32_t> blocks_;
  std::vector<float> pyramid_;
  std::vector<float> rx_;  // per image column
  std::uint32_t frame_counter_ = 0;
  std::size_t total_ = 0;
};

}  // namespace

std::unique_ptr<Integrator> make_cpu_integrator(const VolumeGeometry& geometry,
                                                const IntegrationParams& params) {
  return std::make_unique<CpuIntegrator>(geometry, params);
}

}  // namespace scanforge
