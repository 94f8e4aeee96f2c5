#pragma once
// The scalar field Marching Cubes contours: the TSDF where it was observed, a sign chosen by
// the unobserved-space policy elsewhere, enclosed voids filled (field_policy.cpp explains
// both), and +1 in a virtual padding layer around the volume.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "scanforge/volume.hpp"
#include "util/uninit_vector.hpp"

namespace scanforge::extract_detail {

constexpr std::uint16_t kNoLabel = 0xFFFF;

/// The volume's 8^3 voxel blocks.
struct BlockGrid {
  int nx = 0, ny = 0, nz = 0, bx = 0, by = 0, bz = 0;
  std::size_t count() const { return std::size_t(bx) * by * bz; }
  std::size_t index(int i, int j, int k) const { return std::size_t(i) + std::size_t(bx) * (std::size_t(j) + std::size_t(by) * k); }
  /// Block coordinates and voxel extents [x0, x1) x [y0, y1) x [z0, z1) of block b.
  void extents(std::size_t b, int& x0, int& y0, int& z0, int& x1, int& y1, int& z1) const;
};

/// 6-connected components of a set of voxels, labelled per block: blocks with no member
/// (kind 0), blocks whose voxels are all members (kind 1: one node) and mixed blocks (kind 2: a
/// voxel-level union-find inside the block, a label per voxel), then joined across block faces.
/// Nodes are numbered in block order; root(n) is the smallest node of n's component.
class SparseComponents {
 public:
  /// `kinds` has one entry per block; `mask(b, rows)` sets bit lx of rows[ly + 8 lz] for the
  /// members of every kind-2 block b, within its extents (called in parallel).
  template <class Mask>
  void build(const BlockGrid& grid, std::vector<std::uint8_t> kinds, const Mask& mask);

  std::uint8_t kind(std::size_t b) const { return kind_[b]; }
  std::uint32_t node_begin(std::size_t b) const { return node_base_[b]; }
  std::uint32_t node_end(std::size_t b) const { return node_base_[b + 1]; }
  std::uint32_t node_count() const { return node_base_.back(); }
  std::uint32_t root(std::uint32_t n) const { return root_[n]; }
  /// Label array (512 entries, kNoLabel for non-members) of a kind-2 block.
  const std::uint16_t* labels(std::size_t b) const { return labels_.data() + label_offset_[b]; }
  /// Node of voxel (x, y, z), which lies in block b, or -1 when it is not a member.
  std::int64_t node_of(std::size_t b, int x, int y, int z) const {
    switch (kind_[b]) {
      case 0: return -1;
      case 1: return node_base_[b];
      default: {
        const std::uint16_t l = labels_[label_offset_[b] + (x & 7) + 8 * ((y & 7) + 8 * (z & 7))];
        return l == kNoLabel ? -1 : std::int64_t(node_base_[b]) + l;
      }
    }
  }

 private:
  std::vector<std::uint8_t> kind_;
  std::vector<std::uint32_t> node_base_;    // per block, plus the total at the end
  std::vector<std::uint32_t> label_offset_;  // per block (kind 2)
  util::UninitVector<std::uint16_t> labels_;  // written in full by the labelling
  std::vector<std::uint32_t> root_;
};

enum class BlockKind : std::uint8_t {
  outside_constant,  ///< untouched block, seen empty or with min_weight <= 0: all +1, observed
  free_observed,     ///< touched and seen empty: observed voxels' tsdf, +1 for the rest
  observed,          ///< every voxel observed: the clamped tsdf
  unobserved,        ///< every voxel unobserved: one policy node for the whole block
  mixed,             ///< per voxel: observed, or a labelled unobserved component
};

/// Per 8^3 voxel block, after the policy and the void filling.
struct VoxelBlock {
  BlockKind kind = BlockKind::observed;
  std::uint8_t has_inside = 0, has_outside = 0;  ///< of the filled field inside the block
  std::uint8_t has_void = 0;  ///< some outside voxel of the block lies in an enclosed void
};

/// The policy-filled field of a volume. Construction runs the unobserved-space policy and the
/// void filling (parallel per block, the unions across block faces included);
/// afterwards every method is const and thread-safe.
class FilledField {
 public:
  /// `min_weight` <= 0 makes every voxel with a finite tsdf observed. Untouched blocks are
  /// taken as (tsdf 1, weight 0) whatever their memory holds; in blocks that
  /// volume.free_blocks() marks seen empty, voxels that are not observed are outside (+1).
  FilledField(const TsdfVolume& volume, float min_weight);

  const BlockGrid& grid() const { return grid_; }
  int nx() const { return grid_.nx; }
  int ny() const { return grid_.ny; }
  int nz() const { return grid_.nz; }
  const VoxelBlock& block(int i, int j, int k) const { return blocks_[grid_.index(i, j, k)]; }

  /// Filled values of the box of voxels [x0, x0 + sx) x [y0, y0 + sy) x [z0, z0 + sz), in voxel
  /// (not padded) indices, x fastest; any position outside the volume is padding (+1,
  /// observed). `unobserved` gets 1 for unobserved voxels, 0 otherwise.
  /// `row_stride` and `plane_stride` (in samples, 0 = sx and sx * sy) place sample (i, j, k)
  /// of the box at value[i + row_stride j + plane_stride k].
  void gather_box(int x0, int y0, int z0, int sx, int sy, int sz, float* value, std::uint8_t* unobserved,
                  int row_stride = 0, int plane_stride = 0) const;
  /// Asks the cache for the voxels that gather_box over the same box will read (a hint only).
  void prefetch_box(int x0, int y0, int z0, int sx, int sy, int sz) const;

  bool any_inside() const { return any_inside_; }
  bool any_outside() const { return any_outside_; }
  std::size_t unobserved_components() const { return components_; }
  std::size_t unobserved_components_inside() const { return components_inside_; }
  /// Outside components enclosed by inside space (not reaching the volume's boundary), filled.
  std::size_t voids_filled() const { return voids_filled_; }

 private:
  const TsdfVolume& volume_;
  float min_weight_;
  bool all_observed_;
  BlockGrid grid_;
  std::vector<VoxelBlock> blocks_;
  SparseComponents unobserved_;  ///< components of unobserved voxels
  std::vector<float> node_value_;  ///< -1 (inside) or +1 per unobserved node
  /// Per block with has_void: offset into void_rows_ of its row masks (row ly + 8 lz, bit lx)
  /// of the outside voxels that lie in an enclosed void.
  std::vector<std::uint32_t> void_offset_;
  std::vector<std::uint8_t> void_rows_;
  bool any_inside_ = false, any_outside_ = false;
  std::size_t components_ = 0, components_inside_ = 0, voids_filled_ = 0;
};

/// Clamp of an observed tsdf to [-1, 1] (infinities included).
/// Written as min(max()) so that it compiles to branch-free maxss / minss: the same result as
/// `t < -1 ? -1 : (t > 1 ? 1 : t)` for every input (NaN and -0 pass through unchanged).
inline float clamp_tsdf(float t) { return std::min(std::max(t, -1.0f), 1.0f); }

}  // namespace scanforge::extract_detail
