#pragma once
// Entry points of the CUDA backend (src/backend/cuda/*.cu), called only from dispatch.cpp.
// Plain C++ types only: no CUDA headers leak out of src/backend/cuda.
#include <memory>

#include "extract/extract_plan.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/integrate.hpp"

namespace scanforge::cuda {
bool available();  ///< a CUDA device is present and usable
std::unique_ptr<Integrator> make_integrator(const VolumeGeometry& geometry, const IntegrationParams& params);
/// Count / scan / emit of a planned extraction on the GPU (cuda_extract.cu): the same raw
/// surface as the CPU's passes, to be finished by extract_detail::finish_extraction.
extract_detail::RawSurface extract_cells(const extract_detail::ExtractPlan& plan, const ExtractParams& params);
}  // namespace scanforge::cuda
