// GPU benchmark (issue 5): per-frame integration for 156^3 and 512^3 volumes from 256x192
// and 640x480 depth, against a straightforward one-thread-per-voxel dense kernel on the same
// card in the same run; extraction; the finish step to STL bytes; and the card's measured
// device-to-device copy bandwidth, so each figure can be stated as a fraction of it.
//
// Frames are rendered analytically (a sphere seen from an orbit) and kept resident on the
// GPU, so integration is timed without file decoding or PCIe uploads; upload-inclusive
// figures are reported separately. Timing: CUDA events, warm-up first, median of repeats.
#include <cuda_runtime.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include "backend/cuda/cuda_check.hpp"
#include "backend/cuda/cuda_integrator.cuh"
#include "core/tsdf_math.hpp"
#include "backend/cuda_backend.hpp"
#include "extract/extract_plan.hpp"
#include "scanforge/device.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"

using namespace scanforge;
using namespace scanforge::cuda;

namespace {

struct Cam {
  int w, h;
  double fx, fy, cx, cy;
};

// Sphere of radius r at c, camera orbiting at distance D, looking at c (CV axes).
std::vector<Frame> render_orbit(const Cam& cam, Vec3d c, double r, double D, int n) {
  std::vector<Frame> frames(n);
  for (int i = 0; i < n; ++i) {
    double a = 2 * M_PI * i / n, el = 0.35;
    Vec3d eye = c + Vec3d{D * std::cos(el) * std::cos(a), -D * std::sin(el), D * std::cos(el) * std::sin(a)};
    Vec3d fwd = normalized(c - eye), worldup{0, -1, 0};
    Vec3d right = normalized(cross(fwd, worldup));
    Vec3d down = cross(fwd, right);
    Frame& f = frames[i];
    f.name = std::to_string(i);
    f.width = cam.w;
    f.height = cam.h;
    f.K = {cam.fx, cam.fy, cam.cx, cam.cy, cam.w, cam.h};
    for (int k = 0; k < 3; ++k) {
      f.T_world_camera.R.m[k][0] = right[k];
      f.T_world_camera.R.m[k][1] = down[k];
      f.T_world_camera.R.m[k][2] = fwd[k];
    }
    f.T_world_camera.t = eye;
    f.depth_m.assign(std::size_t(cam.w) * cam.h, 0.0f);
    for (int v = 0; v < cam.h; ++v)
      for (int u = 0; u < cam.w; ++u) {
        Vec3d dc{(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0};
        Vec3d dw = f.T_world_camera.R * dc;
        // |eye + t dw - c| = r
        Vec3d oc = eye - c;
        double A = dot(dw, dw), B = 2 * dot(oc, dw), C = dot(oc, oc) - r * r;
        double disc = B * B - 4 * A * C;
        if (disc < 0) continue;
        double t = (-B - std::sqrt(disc)) / (2 * A);
        if (t > 0) f.depth_m[std::size_t(v) * cam.w + u] = float(t);  // z = t since dc.z = 1
      }
  }
  return frames;
}

// The straightforward port of the paper's kernel: one thread per voxel of the whole grid.
__global__ void dense_integrate(Voxel* vox, int nx, int ny, int nz, float ox, float oy, float oz, float vs,
                                core::CameraF cam, const float* depth, core::IntegrateParamsF p) {
  const std::size_t i = blockIdx.x * std::size_t(blockDim.x) + threadIdx.x;
  const std::size_t n = std::size_t(nx) * ny * nz;
  if (i >= n) return;
  const int x = int(i % nx), y = int((i / nx) % ny), z = int(i / (std::size_t(nx) * ny));
  Voxel v = vox[i];
  if (core::integrate_voxel(v.tsdf, v.weight, ox + vs * x, oy + vs * y, oz + vs * z, cam, depth, nullptr, p)) vox[i] = v;
}

float median(std::vector<float> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

struct Events {
  cudaEvent_t a, b;
  Events() { SF_CUDA(cudaEventCreate(&a)); SF_CUDA(cudaEventCreate(&b)); }
  ~Events() { cudaEventDestroy(a); cudaEventDestroy(b); }
  float ms() { float m; SF_CUDA(cudaEventElapsedTime(&m, a, b)); return m; }
};

double copy_bandwidth_gbs() {
  const std::size_t bytes = std::size_t(2) << 30;
  DeviceBuffer<char> s(bytes), d(bytes);
  SF_CUDA(cudaMemset(s.get(), 1, bytes));
  Events e;
  std::vector<float> t;
  for (int i = 0; i < 12; ++i) {
    SF_CUDA(cudaEventRecord(e.a));
    SF_CUDA(cudaMemcpy(d.get(), s.get(), bytes, cudaMemcpyDeviceToDevice));
    SF_CUDA(cudaEventRecord(e.b));
    SF_CUDA(cudaEventSynchronize(e.b));
    if (i >= 2) t.push_back(e.ms());
  }
  return 2.0 * bytes / (median(t) * 1e-3) / 1e9;  // bytes read + written
}

struct Row {
  std::string what;
  double us;
  double bytes;  // minimum bytes moved, for the bandwidth fraction
  std::string note;
};
std::vector<Row> rows;

void bench_case(int side, const Cam& cam, const char* cam_name, double bw_gbs) {
  const double vs = 0.002;
  VolumeGeometry g;
  g.voxel_size_m = vs;
  g.nx = g.ny = g.nz = side;
  g.origin_m = {0, 0, 0};
  const double ext = (side - 1) * vs;
  Vec3d c{ext / 2, ext / 2, ext / 2};
  const double r = 0.35 * ext, D = 1.5 * ext;
  const int nframes = 60;
  auto frames = render_orbit(cam, c, r, D, nframes);
  IntegrationParams ip;
  ip.truncation_m = 4 * vs;
  ip.max_depth_m = 10;
  const std::size_t npix = std::size_t(cam.w) * cam.h;
  DeviceBuffer<float> ddepth(npix * nframes);
  for (int i = 0; i < nframes; ++i)
    SF_CUDA(cudaMemcpy(ddepth.get() + i * npix, frames[i].depth_m.data(), npix * 4, cudaMemcpyHostToDevice));

  char label[128];
  // Sparse (block) integrator, frames resident, captured as a CUDA graph of all frames; in
  // batches of 1 (every frame launched on its own) and of kMaxBatch frames.
  std::vector<DeviceFrame> dframes(nframes);
  for (int i = 0; i < nframes; ++i) dframes[i] = {ddepth.get() + i * npix, nullptr, &frames[i]};
  {
    CudaIntegrator integ(g, ip);
    cudaStream_t st = integ.stream();
    for (int batch : {1, kMaxBatch}) {
      auto all_frames = [&] {
        for (int i = 0; i < nframes; i += batch) integ.integrate_device(&dframes[i], std::min(batch, nframes - i));
      };
      all_frames();  // warm-up
      SF_CUDA(cudaStreamSynchronize(st));
      cudaGraph_t graph;
      cudaGraphExec_t exec;
      SF_CUDA(cudaStreamBeginCapture(st, cudaStreamCaptureModeThreadLocal));
      all_frames();
      SF_CUDA(cudaStreamEndCapture(st, &graph));
      SF_CUDA(cudaGraphInstantiate(&exec, graph, 0));
      Events e;
      std::vector<float> t, t_plain;
      for (int rep = 0; rep < 7; ++rep) {
        SF_CUDA(cudaEventRecord(e.a, st));
        SF_CUDA(cudaGraphLaunch(exec, st));
        SF_CUDA(cudaEventRecord(e.b, st));
        SF_CUDA(cudaEventSynchronize(e.b));
        t.push_back(e.ms() * 1000.0f / nframes);
        SF_CUDA(cudaEventRecord(e.a, st));
        all_frames();
        SF_CUDA(cudaEventRecord(e.b, st));
        SF_CUDA(cudaEventSynchronize(e.b));
        t_plain.push_back(e.ms() * 1000.0f / nframes);
      }
      SF_CUDA(cudaGraphExecDestroy(exec));
      SF_CUDA(cudaGraphDestroy(graph));
      std::snprintf(label, sizeof label, "integrate %d^3 %s sparse, batch %d, graph", side, cam_name, batch);
      rows.push_back({label, median(t), npix * 4.0, "per frame"});
      std::snprintf(label, sizeof label, "integrate %d^3 %s sparse, batch %d, launches", side, cam_name, batch);
      rows.push_back({label, median(t_plain), npix * 4.0, "per frame"});
    }
    std::size_t blocks = 0;
    const TsdfVolume& hv = integ.volume();
    for (auto b : hv.touched_blocks()) blocks += b != 0;
    rows.back().note += ", " + std::to_string(blocks) + " blocks touched in total";
    // With uploads from host memory (integrate_async: pinned staging, async copy).
    std::vector<float> t_up;
    for (int rep = 0; rep < 3; ++rep) {
      auto h0 = std::chrono::steady_clock::now();
      for (int i = 0; i < nframes; ++i) integ.integrate_async(frames[i]);
      integ.total_updates();
      t_up.push_back(float(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - h0).count() / nframes));
    }
    std::snprintf(label, sizeof label, "integrate %d^3 %s sparse, with upload", side, cam_name);
    rows.push_back({label, median(t_up), npix * 4.0, "host wall clock, H2D included, batches of " +
                                                          std::to_string(kMaxBatch)});

    // Extraction and finish on this volume.
    ExtractParams ep;
    std::vector<float> te, tf;
    for (int rep = 0; rep < 5; ++rep) {
      auto h0 = std::chrono::steady_clock::now();
      ExtractResult er = extract_surface(hv, ep, Device::cuda);
      te.push_back(float(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - h0).count()));
      auto h1 = std::chrono::steady_clock::now();
      Mesh out = transformed(er.mesh, printer_transform(er.mesh, {0, 1, 0}), 1000.0);
      std::string bytes = encode_mesh(out, MeshFormat::stl);
      tf.push_back(te.back() + float(std::chrono::duration<double, std::micro>(std::chrono::steady_clock::now() - h1).count()));
    }
    std::snprintf(label, sizeof label, "extract %d^3 (device path)", side);
    rows.push_back({label, median(te), double(g.bytes()), "host wall clock"});
    std::snprintf(label, sizeof label, "finish %d^3 -> STL bytes in host memory", side);
    rows.push_back({label, median(tf), double(g.bytes()), "host wall clock"});
    // Where the device path's time goes: the host plan (policy-filled field, active blocks),
    // the GPU passes (gather + upload overlapped with count, scan, emit, download), the host
    // finish (cleanup, statistics); and the CPU path on this host's cores, same volume.
    std::vector<float> tp, tc, tn, tcpu;
    std::size_t nact = 0;
    bool same = true;
    for (int rep = 0; rep < 5; ++rep) {
      auto h0 = std::chrono::steady_clock::now();
      const extract_detail::ExtractPlan plan = extract_detail::plan_extraction(hv, ep);
      auto h1 = std::chrono::steady_clock::now();
      extract_detail::RawSurface raw = cuda::extract_cells(plan, ep);
      auto h2 = std::chrono::steady_clock::now();
      ExtractResult er = extract_detail::finish_extraction(plan, std::move(raw), ep);
      auto h3 = std::chrono::steady_clock::now();
      ExtractResult ec = extract_surface(hv, ep, Device::cpu);
      auto h4 = std::chrono::steady_clock::now();
      tp.push_back(float(std::chrono::duration<double, std::micro>(h1 - h0).count()));
      tc.push_back(float(std::chrono::duration<double, std::micro>(h2 - h1).count()));
      tn.push_back(float(std::chrono::duration<double, std::micro>(h3 - h2).count()));
      tcpu.push_back(float(std::chrono::duration<double, std::micro>(h4 - h3).count()));
      nact = plan.active_count();
      same = same && er.mesh.triangles == ec.mesh.triangles && er.mesh.positions.size() == ec.mesh.positions.size();
    }
    std::snprintf(label, sizeof label, "  extract %d^3: host plan (policy, blocks)", side);
    rows.push_back({label, median(tp), double(g.bytes()), std::to_string(nact) + " active blocks"});
    std::snprintf(label, sizeof label, "  extract %d^3: GPU count/scan/emit + copies", side);
    rows.push_back({label, median(tc), double(g.bytes()), "gather on host overlapped"});
    std::snprintf(label, sizeof label, "  extract %d^3: host finish (cleanup, stats)", side);
    rows.push_back({label, median(tn), double(g.bytes()), ""});
    std::snprintf(label, sizeof label, "extract %d^3 CPU path, %d host threads", side, cpu_threads());
    rows.push_back({label, median(tcpu), double(g.bytes()), same ? "same mesh as the GPU path" : "MESH DIFFERS FROM GPU PATH"});
  }
  // Baseline: dense one-thread-per-voxel kernel, same frames.
  {
    DeviceBuffer<Voxel> vox(g.voxel_count());
    init_volume<<<1024, 256>>>(vox.get(), g.voxel_count());
    SF_CUDA_LAUNCH("init_volume");
    auto pf = core_params(ip);
    std::vector<core::CameraF> cams(nframes);
    for (int i = 0; i < nframes; ++i) cams[i] = camera_of(frames[i]);
    const std::size_t n = g.voxel_count();
    const unsigned blocks = unsigned((n + 255) / 256);
    for (int i = 0; i < 5; ++i)
      dense_integrate<<<blocks, 256>>>(vox.get(), g.nx, g.ny, g.nz, 0, 0, 0, float(vs), cams[i], ddepth.get() + i * npix, pf);
    SF_CUDA(cudaDeviceSynchronize());
    Events e;
    std::vector<float> t;
    for (int rep = 0; rep < 5; ++rep) {
      SF_CUDA(cudaEventRecord(e.a));
      for (int i = 0; i < nframes; ++i)
        dense_integrate<<<blocks, 256>>>(vox.get(), g.nx, g.ny, g.nz, 0, 0, 0, float(vs), cams[i],
                                         ddepth.get() + i * npix, pf);
      SF_CUDA(cudaEventRecord(e.b));
      SF_CUDA(cudaEventSynchronize(e.b));
      t.push_back(e.ms() * 1000.0f / nframes);
    }
    SF_CUDA_LAUNCH("dense_integrate");
    std::snprintf(label, sizeof label, "integrate %d^3 %s dense baseline", side, cam_name);
    rows.push_back({label, median(t), 2.0 * g.bytes(), "one thread per voxel, full sweep"});
  }
}

}  // namespace

// gpu_bench                 every case
// gpu_bench SIDE [CAMERA]   one volume side (156, 512), one camera (256x192, 640x480): for ncu
int main(int argc, char** argv) {
  try {
    std::vector<int> sides{156, 512};
    if (argc > 1) sides = {std::atoi(argv[1])};
    const std::string only_cam = argc > 2 ? argv[2] : "";
    cudaDeviceProp prop{};
    SF_CUDA(cudaGetDeviceProperties(&prop, 0));
    const double bw = copy_bandwidth_gbs();
    std::printf("card: %s, %d SMs, L2 %d MB; measured D2D copy %.0f GB/s (read+write)\n", prop.name,
                prop.multiProcessorCount, prop.l2CacheSize >> 20, bw);
    Cam iphone{256, 192, 211.0, 211.0, 127.5, 95.5};   // ~iPhone LiDAR depth intrinsics
    Cam kinect{640, 480, 585.0, 585.0, 319.5, 239.5};  // 7-Scenes Kinect
    for (int side : sides) {
      if (only_cam.empty() || only_cam == "256x192") bench_case(side, iphone, "256x192", bw);
      if (only_cam.empty() || only_cam == "640x480") bench_case(side, kinect, "640x480", bw);
    }
    std::printf("\n%-52s %12s %14s  %s\n", "figure", "us", "min bytes/bw", "note");
    for (const Row& r : rows) {
      const double floor_us = r.bytes / (bw * 1e9) * 1e6;
      std::printf("%-52s %12.2f %13.1f%%  %s\n", r.what.c_str(), r.us, 100.0 * floor_us / r.us, r.note.c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "gpu_bench: %s\n", e.what());
    return 1;
  }
}
