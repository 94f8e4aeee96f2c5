// The one place that picks a compute backend. Algorithms never test for CUDA themselves:
// they ask here for an Integrator or an extraction, and this file resolves Device::auto_select
// to CUDA for integration when this build has the CUDA backend and a GPU is present, else to
// the CPU; extraction runs on CUDA only when asked for by name (extraction_device).
#include <tbb/global_control.h>
#include <tbb/info.h>

#include <memory>
#include <mutex>

#include "backend/cuda_backend.hpp"
#include "extract/extract_cpu.hpp"
#include "extract/extract_plan.hpp"
#include "integrate/cpu_integrator.hpp"
#include "scanforge/device.hpp"
#include "scanforge/error.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge {

Device parse_device(const std::string& text) {
  if (text == "auto") return Device::auto_select;
  if (text == "cpu") return Device::cpu;
  if (text == "cuda" || text == "gpu") return Device::cuda;
  throw Error(ErrorKind::invalid_input, "unknown device '" + text + "': use auto, cpu or cuda");
}

const char* to_string(Device d) {
  switch (d) {
    case Device::auto_select: return "auto";
    case Device::cpu: return "cpu";
    case Device::cuda: return "cuda";
  }
  return "?";
}

bool cuda_available() {
#ifdef SCANFORGE_HAVE_CUDA
  static const bool ok = cuda::available();
  return ok;
#else
  return false;
#endif
}

Device resolve_device(Device requested) {
  if (requested == Device::cpu) return Device::cpu;
  if (requested == Device::cuda) {
    if (!cuda_available())
#ifdef SCANFORGE_HAVE_CUDA
      throw Error(ErrorKind::device, "--device cuda: no usable CUDA GPU was found; use --device cpu");
#else
      throw Error(ErrorKind::device,
                  "--device cuda: this build has no CUDA backend (rebuild with nvcc present, "
                  "-DSCANFORGE_CUDA=ON); use --device cpu");
#endif
    return Device::cuda;
  }
  return cuda_available() ? Device::cuda : Device::cpu;
}

namespace {
std::mutex g_threads_mutex;
std::unique_ptr<tbb::global_control> g_threads;
int g_thread_count = 0;
}  // namespace

void set_cpu_threads(int threads) {
  std::lock_guard<std::mutex> lock(g_threads_mutex);
  g_threads.reset();
  g_thread_count = threads > 0 ? threads : 0;
  if (threads > 0)
    g_threads = std::make_unique<tbb::global_control>(tbb::global_control::max_allowed_parallelism,
                                                      std::size_t(threads));
}

int cpu_threads() {
  std::lock_guard<std::mutex> lock(g_threads_mutex);
  return g_thread_count > 0 ? g_thread_count : tbb::info::default_concurrency();
}

std::unique_ptr<Integrator> make_integrator(const VolumeGeometry& geometry, const IntegrationParams& params,
                                            Device device) {
  Device d = resolve_device(device);
#ifdef SCANFORGE_HAVE_CUDA
  if (d == Device::cuda) return cuda::make_integrator(geometry, params);
#endif
  (void)d;
  return make_cpu_integrator(geometry, params);
}

bool cuda_extraction_available() { return cuda_available(); }

Device extraction_device(Device requested) {
  return requested == Device::cuda ? resolve_device(Device::cuda) : Device::cpu;
}

ExtractResult extract_surface(const TsdfVolume& volume, const ExtractParams& params, Device device) {
  const Device d = extraction_device(device);
#ifdef SCANFORGE_HAVE_CUDA
  if (d == Device::cuda) {
    // The same plan and finish as the CPU path (extract_plan.cpp); only the per-cell passes
    // run on the GPU.
    const extract_detail::ExtractPlan plan = extract_detail::plan_extraction(volume, params);
    return extract_detail::finish_extraction(plan, cuda::extract_cells(plan, params), params);
  }
#endif
  (void)d;
  return extract_surface_cpu(volume, params);
}

}  // namespace scanforge
