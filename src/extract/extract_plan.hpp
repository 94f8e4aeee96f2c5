#pragma once
// The backend-independent parts of an extraction (internal): checking the volume, building the
// policy-filled field, choosing the active 8^3 cell blocks, gathering a block's samples, and,
// after a backend (CPU: marching_cubes.cpp, CUDA: backend/cuda/cuda_extract.cu) has emitted
// the raw surface, the normal fix-up, the small-component cleanup and the statistics. Both
// backends run exactly this code around their per-cell work (mc_cell.hpp), so their results
// can differ only where the per-cell work does, and it is written once.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "extract/field_policy.hpp"
#include "extract/mc_cell.hpp"
#include "extract/mc_tables.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/volume.hpp"
#include "util/huge_pages.hpp"

namespace scanforge::extract_detail {

struct ExtractPlan {
  const VolumeGeometry* geom = nullptr;
  const mc::Tables* tables = nullptr;
  std::unique_ptr<FilledField> field;
  int n[3] = {0, 0, 0};    ///< voxels per axis
  int ncb[3] = {0, 0, 0};  ///< cell blocks per axis: cells (n + 1) / 8 rounded up
  /// Per cell block (x fastest): its rank among the active blocks, or -1.
  std::vector<std::int32_t> active_rank;
  /// Per active block, in rank (= block) order: bx, by, bz.
  std::vector<std::int32_t> coords;
  std::size_t cells_visited = 0;  ///< cells of the active blocks inside the grid

  std::size_t active_count() const { return coords.size() / 3; }
  /// Block-local frame of active block `rank` with its samples at val / unobs.
  mc::BlockFrame frame(std::size_t rank, const float* val, const std::uint8_t* unobs, bool normals) const;
  /// Cells of active block `rank` inside the grid, per axis.
  void cell_extent(std::size_t rank, int ncell[3]) const;
};

/// Checks the volume and parameters, builds the filled field and finds the active blocks: those
/// whose cells' corners (padding included) hold both signs. Throws Error(invalid_input) for an
/// inconsistent volume or parameters and Error(no_surface) when the filled field is all inside
/// or all outside.
ExtractPlan plan_extraction(const TsdfVolume& volume, const ExtractParams& params);

/// Gathers the samples of active block `rank` into val / unobs (mc::kGS each, mc_cell.hpp's
/// layout). Without `gradient_layer` only samples 1..9 per axis (the corners) are written.
void gather_block_samples(const ExtractPlan& plan, std::size_t rank, bool gradient_layer, float* val,
                          std::uint8_t* unobs);

/// Prefetches the voxels that gather_block_samples(plan, rank, gradient_layer, ...) reads.
void prefetch_block_samples(const ExtractPlan& plan, std::size_t rank, bool gradient_layer);

/// Gathers active blocks [begin, end) into consecutive mc::kGS slots, in parallel.
void gather_samples(const ExtractPlan& plan, std::size_t begin, std::size_t end, bool gradient_layer, float* val,
                    std::uint8_t* unobs);

/// What a backend's count / scan / emit produces: the mesh in block, cell, table order with
/// per-vertex flags (mc::kFlag*), and the ambiguous faces counted once per grid face.
struct RawSurface {
  Mesh mesh;
  std::vector<std::uint8_t> flags;
  std::size_t ambiguous_faces = 0;
};

/// Normals where the field's gradient vanished (area-weighted triangle normals), small
/// component cleanup and statistics: the same for every backend.
ExtractResult finish_extraction(const ExtractPlan& plan, RawSurface&& raw, const ExtractParams& params);

/// v.resize(n), asking the kernel for transparent huge pages first when the array is large
/// (util/huge_pages.hpp): output arrays are written once right after allocation.
template <class T>
void resize_fresh(std::vector<T>& v, std::size_t n) {
  v.reserve(n);
  util::advise_huge_pages(v.data(), n * sizeof(T));
  v.resize(n);
}

}  // namespace scanforge::extract_detail
