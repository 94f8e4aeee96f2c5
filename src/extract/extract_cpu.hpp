#pragma once
// CPU Marching Cubes extractor (internal). The public extract_surface() dispatches here; see
// marching_cubes.cpp for the method and docs/WATERTIGHT.md for the guarantees.
#include "extract/extract_plan.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {

/// Extracts the closed, oriented, 2-manifold surface of `volume` on the CPU (oneTBB). The
/// result (vertex order, triangle order, every coordinate bit) does not depend on the number
/// of threads. Throws Error(no_surface) when, after the unobserved-space policy, every voxel is
/// inside or every voxel is outside, and Error(invalid_input) for an inconsistent volume or
/// parameters.
ExtractResult extract_surface_cpu(const TsdfVolume& volume, const ExtractParams& params);

/// The CPU's count / scan / emit of a planned extraction (what extract_surface_cpu runs between
/// plan_extraction and finish_extraction; the CUDA backend's counterpart is
/// cuda::extract_cells).
extract_detail::RawSurface extract_cells_cpu(const extract_detail::ExtractPlan& plan, const ExtractParams& params);

}  // namespace scanforge
