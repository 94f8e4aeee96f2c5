// Placeholder until the CUDA extraction lands: the CUDA build extracts on the CPU path.
#include "backend/cuda_backend.hpp"
#include "extract/extract_cpu.hpp"

namespace scanforge::cuda {
ExtractResult extract_surface(const TsdfVolume& volume, const ExtractParams& params) {
  return extract_surface_cpu(volume, params);
}
}  // namespace scanforge::cuda
