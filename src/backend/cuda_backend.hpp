#pragma once
// Entry points of the CUDA backend (src/backend/cuda/*.cu), called only from dispatch.cpp.
// Plain C++ types only: no CUDA headers leak out of src/backend/cuda.
#include <memory>

#include "scanforge/extract.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge::cuda {
bool available();  ///< a CUDA device is present and usable
std::unique_ptr<Integrator> make_integrator(const VolumeGeometry& geometry, const IntegrationParams& params);
}  // namespace scanforge::cuda
