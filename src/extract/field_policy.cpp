// The unobserved-space policy and the void filling: which sign does space get that no camera
// saw, and which outside space can a printed solid not have?
//
// Policy. A voxel is observed when its tsdf is a number and its weight reaches min_weight
// (with min_weight <= 0 every voxel with a number is). Unobserved voxels are grouped into
// 6-connected components, and each component takes the sign its surroundings vote for: every
// face it shares with an observed voxel votes inside (tsdf < 0) or outside (tsdf >= 0), every
// face on the volume's outer boundary votes outside; more inside than outside votes make it
// inside (-1), anything else outside (+1). The hollow interior of a fully observed object is
// enclosed by the negative band behind its surface, so it becomes solid and the object comes
// out as one shell; space hidden from a partial scan is usually also reached from the boundary
// or from free space, so it becomes outside and the object is closed against it.
//
// Seen-empty blocks. The integrator marks blocks that some frame saw entirely in front of the
// surface (volume.free_blocks()) without visiting their voxels: in such a block every voxel
// that no frame integrated is observed outside (+1); integrated voxels keep their tsdf.
//
// Voids. After the policy, outside space that is not 6-connected through outside voxels to the
// volume's boundary (and so to the +1 padding) is an enclosed void: a bubble inside a solid.
// Its Marching Cubes surface would be a separate closed component wound the other way
// (negative enclosed volume), which no slicer prints as intended, so voids are filled (-1).
// With every outside voxel connected to the padding, every mesh component has positive volume:
// the surface never crosses a grid edge between two voxels of equal sign, so the bounded side
// of a component cannot hold an outside voxel that a path of outside voxels links to the
// padding.
//
// Cost: integration leaves most of a volume either fully observed (free space in view) or
// fully unobserved (untouched blocks, object interiors). Components are therefore labelled per
// 8^3 block in parallel, with one node for a block whose voxels all belong and a voxel-level
// union-find only inside blocks that mix; votes are counted per block in parallel; only the
// unions across block faces run sequentially, over deduplicated node pairs. Untouched blocks
// are never read. The results depend only on the component structure, never on the order of
// unions or on the number of threads.
#include "extract/field_policy.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <numeric>
#include <utility>

namespace scanforge::extract_detail {
namespace {

constexpr int kB = kBlockSide;  // 8
static_assert(kB == 8, "the label layout assumes 8^3 blocks");

std::uint32_t find_root(std::vector<std::uint32_t>& parent, std::uint32_t x) {
  while (parent[x] != x) {
    parent[x] = parent[parent[x]];
    x = parent[x];
  }
  return x;
}

/// Labels the 6-connected components of the voxels of one block with member[li] set (local
/// index li = lx + 8 (ly + 8 lz), extents ex, ey, ez), in order of their first voxel.
/// labels[li] gets the label or kNoLabel. Returns the count.
///
/// Works on runs: each 8-voxel row is a bit mask, split into runs of consecutive members
/// (at most 4 per row); a run is joined to the runs it overlaps in the row below (y - 1) and
/// the row behind (z - 1), the union keeping the smaller run. Runs are numbered in scan order,
/// so a component's smallest run holds its first voxel and labels come out in the order of
/// the components' first voxels, exactly as a voxel-by-voxel labelling numbers them.
std::uint16_t label_block(const bool* member, int ex, int ey, int ez, std::uint16_t* labels) {
  constexpr int kMaxRuns = 64 * 4;
  std::uint8_t run_bits[kMaxRuns];
  std::uint16_t parent[kMaxRuns];
  std::uint16_t run_label[kMaxRuns];
  std::uint16_t row_begin[64], row_end[64];
  auto rfind = [&](std::uint16_t x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  };
  auto runite = [&](std::uint16_t a, std::uint16_t c) {
    a = rfind(a);
    c = rfind(c);
    if (a < c)
      parent[c] = a;
    else if (c < a)
      parent[a] = c;
  };
  auto join_row = [&](std::uint16_t r, unsigned bits, int other_row) {
    for (std::uint16_t q = row_begin[other_row]; q < row_end[other_row]; ++q)
      if (run_bits[q] & bits) runite(r, q);
  };
  std::uint16_t nr = 0;
  for (int z = 0; z < ez; ++z)
    for (int y = 0; y < ey; ++y) {
      const int row = y + kB * z;
      const bool* mrow = member + kB * row;
      unsigned m = 0;
      for (int x = 0; x < ex; ++x) m |= unsigned(mrow[x]) << x;
      row_begin[row] = nr;
      while (m) {
        const unsigned low = m & (0u - m);
        const unsigned run = m & ~(m + low);
        m &= ~run;
        parent[nr] = nr;
        run_bits[nr] = std::uint8_t(run);
        if (y > 0) join_row(nr, run, row - 1);    // row (y - 1, z)
        if (z > 0) join_row(nr, run, row - kB);   // row (y, z - 1)
        ++nr;
      }
      row_end[row] = nr;
    }
  std::fill(labels, labels + 512, kNoLabel);
  std::uint16_t n = 0;
  for (int z = 0; z < ez; ++z)
    for (int y = 0; y < ey; ++y) {
      const int row = y + kB * z;
      for (std::uint16_t r = row_begin[row]; r < row_end[row]; ++r) {
        const std::uint16_t root = rfind(r);
        run_label[r] = root == r ? n++ : run_label[root];
        unsigned bits = run_bits[r];
        while (bits) {
          const int x = __builtin_ctz(bits);
          bits &= bits - 1;
          labels[x + kB * row] = run_label[r];
        }
      }
    }
  return n;
}

template <class Body>
void parallel_blocks(std::size_t n, const Body& body) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t b = r.begin(); b != r.end(); ++b) body(b);
  });
}

}  // namespace

void BlockGrid::extents(std::size_t b, int& x0, int& y0, int& z0, int& x1, int& y1, int& z1) const {
  const int i = int(b % std::size_t(bx)), j = int((b / std::size_t(bx)) % std::size_t(by));
  const int k = int(b / (std::size_t(bx) * std::size_t(by)));
  x0 = i * kB;
  y0 = j * kB;
  z0 = k * kB;
  x1 = std::min(nx, x0 + kB);
  y1 = std::min(ny, y0 + kB);
  z1 = std::min(nz, z0 + kB);
}

template <class Mask>
void SparseComponents::build(const BlockGrid& grid, std::vector<std::uint8_t> kinds, const Mask& mask) {
  const std::size_t nb = grid.count();
  kind_ = std::move(kinds);
  label_offset_.assign(nb, 0);
  std::size_t n_mixed = 0;
  for (std::size_t b = 0; b < nb; ++b)
    if (kind_[b] == 2) label_offset_[b] = std::uint32_t(512 * n_mixed++);
  labels_.resize(512 * n_mixed);
  std::vector<std::uint16_t> n_local(nb, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    if (kind_[b] == 1) n_local[b] = 1;
    if (kind_[b] != 2) return;
    int x0, y0, z0, x1, y1, z1;
    grid.extents(b, x0, y0, z0, x1, y1, z1);
    bool member[512] = {};
    mask(b, member);
    n_local[b] = label_block(member, x1 - x0, y1 - y0, z1 - z0, labels_.data() + label_offset_[b]);
  });
  node_base_.assign(nb + 1, 0);
  for (std::size_t b = 0; b < nb; ++b) node_base_[b + 1] = node_base_[b] + n_local[b];

  // Node pairs joined across each block's +x, +y, +z faces (parallel, deduplicated per face),
  // then the unions in block order.
  std::vector<std::vector<std::pair<std::uint32_t, std::uint32_t>>> pairs(nb);
  parallel_blocks(nb, [&](std::size_t b) {
    if (kind_[b] == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid.extents(b, x0, y0, z0, x1, y1, z1);
    const int bi = x0 / kB, bj = y0 / kB, bk = z0 / kB;
    auto& out = pairs[b];
    std::pair<std::uint32_t, std::uint32_t> face[64];
    for (int axis = 0; axis < 3; ++axis) {
      const int nbc[3] = {bi + (axis == 0), bj + (axis == 1), bk + (axis == 2)};
      if (nbc[0] >= grid.bx || nbc[1] >= grid.by || nbc[2] >= grid.bz) continue;
      const std::size_t c = grid.index(nbc[0], nbc[1], nbc[2]);
      if (kind_[c] == 0) continue;
      if (kind_[b] == 1 && kind_[c] == 1) {
        out.push_back({node_base_[b], node_base_[c]});
        continue;
      }
      int n = 0;
      auto add = [&](std::int64_t p, std::int64_t q) {
        if (p >= 0 && q >= 0) face[n++] = {std::uint32_t(p), std::uint32_t(q)};
      };
      if (axis == 0) {
        for (int z = z0; z < z1; ++z)
          for (int y = y0; y < y1; ++y) add(node_of(b, x1 - 1, y, z), node_of(c, x1, y, z));
      } else if (axis == 1) {
        for (int z = z0; z < z1; ++z)
          for (int x = x0; x < x1; ++x) add(node_of(b, x, y1 - 1, z), node_of(c, x, y1, z));
      } else {
        for (int y = y0; y < y1; ++y)
          for (int x = x0; x < x1; ++x) add(node_of(b, x, y, z1 - 1), node_of(c, x, y, z1));
      }
      std::sort(face, face + n);
      out.insert(out.end(), face, std::unique(face, face + n));
    }
  });
  const std::uint32_t total = node_base_.back();
  root_.resize(total);
  std::iota(root_.begin(), root_.end(), 0u);
  for (const auto& list : pairs)
    for (const auto& [p, q] : list) {
      std::uint32_t a = find_root(root_, p), c = find_root(root_, q);
      if (a < c)
        root_[c] = a;
      else if (c < a)
        root_[a] = c;
    }
  for (std::uint32_t n = 0; n < total; ++n) root_[n] = find_root(root_, n);
}

FilledField::FilledField(const TsdfVolume& volume, float min_weight)
    : volume_(volume), min_weight_(min_weight), all_observed_(!(min_weight > 0.0f)) {
  const VolumeGeometry& g = volume.geometry();
  grid_ = BlockGrid{g.nx, g.ny, g.nz, g.bx(), g.by(), g.bz()};
  const std::size_t nb = grid_.count();
  const int nx = g.nx, ny = g.ny, nz = g.nz;
  blocks_.assign(nb, VoxelBlock{});
  const bool all_observed = !(min_weight > 0.0f);
  const auto& touched = volume.touched_blocks();
  const bool touched_valid = touched.size() == nb;
  auto is_touched = [&](std::size_t b) { return !touched_valid || touched[b] != 0; };
  const auto& free_map = volume.free_blocks();
  const bool free_valid = free_map.size() == nb;
  auto is_free = [&](std::size_t b) { return free_valid && free_map[b] != 0; };
  const Voxel* vox = volume.data();
  auto vindex = [&](int x, int y, int z) {
    return std::size_t(x) + std::size_t(nx) * (std::size_t(y) + std::size_t(ny) * z);
  };
  auto is_observed = [&](const Voxel& v) { return v.tsdf == v.tsdf && (all_observed || v.weight >= min_weight); };
  auto block_of = [&](int x, int y, int z) { return grid_.index(x / kB, y / kB, z / kB); };

  // ---- 1. Block kinds and the signs of observed voxels (parallel).
  std::vector<std::uint8_t> kinds(nb, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    VoxelBlock& B = blocks_[b];
    if (!is_touched(b)) {
      if (all_observed || is_free(b)) {
        B.kind = BlockKind::outside_constant;
        B.has_outside = 1;
      } else {
        B.kind = BlockKind::unobserved;
        kinds[b] = 1;
      }
      return;
    }
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    // Branch-free, with the settings in locals (no reloads through the lambda's captures).
    const bool all_obs = all_observed;
    const float min_w = min_weight;
    int unobserved = 0;
    unsigned obs_in = 0, obs_out = 0;
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y) {
        const Voxel* row = vox + vindex(0, y, z);
        for (int x = x0; x < x1; ++x) {
          const float t = row[x].tsdf, w = row[x].weight;
          const unsigned obs = unsigned(t == t) & (unsigned(all_obs) | unsigned(w >= min_w));
          const unsigned in = unsigned(t < 0.0f);
          unobserved += int(obs ^ 1u);
          obs_in |= obs & in;
          obs_out |= obs & (in ^ 1u);
        }
      }
    B.has_inside = std::uint8_t(obs_in);
    B.has_outside = std::uint8_t(obs_out);
    if (is_free(b)) {
      // Seen empty: what no frame integrated is outside, observed voxels keep their tsdf.
      B.kind = BlockKind::free_observed;
      if (unobserved > 0) B.has_outside = 1;
    } else if (unobserved == 0) {
      B.kind = BlockKind::observed;
    } else if (unobserved == (x1 - x0) * (y1 - y0) * (z1 - z0)) {
      B.kind = BlockKind::unobserved;
      kinds[b] = 1;
    } else {
      B.kind = BlockKind::mixed;
      kinds[b] = 2;
    }
  });
  // ---- 2. Components of unobserved voxels.
  unobserved_.build(grid_, std::move(kinds), [&](std::size_t b, bool* member) {
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x)
          member[(x - x0) + kB * ((y - y0) + kB * (z - z0))] = !is_observed(vox[vindex(x, y, z)]);
  });
  // ---- 3. Votes, per block for its own nodes (parallel): each face between a member voxel and
  // an observed voxel or the volume's boundary.
  const std::uint32_t n_nodes = unobserved_.node_count();
  std::vector<std::int64_t> votes_in(n_nodes, 0), votes_out(n_nodes, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    const std::uint8_t kind = unobserved_.kind(b);
    if (kind == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    const std::uint32_t base = unobserved_.node_begin(b);
    auto vote = [&](std::uint32_t node, int qx, int qy, int qz) {
      if (qx < 0 || qy < 0 || qz < 0 || qx >= nx || qy >= ny || qz >= nz) {
        ++votes_out[node];
        return;
      }
      const std::size_t qb = block_of(qx, qy, qz);
      if (unobserved_.node_of(qb, qx, qy, qz) >= 0) return;
      // Observed (or seen empty); untouched blocks hold (1, 0) whatever their memory says.
      bool inside = false;
      if (is_touched(qb)) {
        const Voxel& w = vox[vindex(qx, qy, qz)];
        inside = w.tsdf < 0.0f && (!is_free(qb) || is_observed(w));
      }
      ++(inside ? votes_in : votes_out)[node];
    };
    if (kind == 1) {
      // Only the block's surface voxels have neighbours outside the component; a face towards
      // another all-unobserved block has none, a face on the volume's boundary votes outside.
      const int lo[3] = {x0, y0, z0}, hi[3] = {x1, y1, z1};
      const int bc[3] = {x0 / kB, y0 / kB, z0 / kB}, nbk[3] = {grid_.bx, grid_.by, grid_.bz};
      for (int axis = 0; axis < 3; ++axis) {
        const int u = axis == 0 ? 1 : 0, v = axis == 2 ? 1 : 2;
        for (int side = 0; side < 2; ++side) {
          int nc[3] = {bc[0], bc[1], bc[2]};
          nc[axis] += side ? 1 : -1;
          if (nc[axis] < 0 || nc[axis] >= nbk[axis]) {
            votes_out[base] += std::int64_t(hi[u] - lo[u]) * (hi[v] - lo[v]);
            continue;
          }
          if (unobserved_.kind(grid_.index(nc[0], nc[1], nc[2])) == 1) continue;
          int q[3];
          q[axis] = side ? hi[axis] : lo[axis] - 1;
          for (q[v] = lo[v]; q[v] < hi[v]; ++q[v])
            for (q[u] = lo[u]; q[u] < hi[u]; ++q[u]) vote(base, q[0], q[1], q[2]);
        }
      }
      return;
    }
    // Mixed block (touched): neighbours inside the block are resolved from its own labels.
    const std::uint16_t* labels = unobserved_.labels(b);
    const int lo[3] = {x0, y0, z0}, hi[3] = {x1, y1, z1};
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          const int li = (x - x0) + kB * ((y - y0) + kB * (z - z0));
          const std::uint16_t l = labels[li];
          if (l == kNoLabel) continue;
          for (int axis = 0; axis < 3; ++axis)
            for (int side = -1; side <= 1; side += 2) {
              int q[3] = {x, y, z};
              q[axis] += side;
              if (q[axis] >= lo[axis] && q[axis] < hi[axis]) {
                const int step = axis == 0 ? 1 : (axis == 1 ? kB : kB * kB);
                if (labels[li + side * step] != kNoLabel) continue;
                ++(vox[vindex(q[0], q[1], q[2])].tsdf < 0.0f ? votes_in : votes_out)[base + l];
              } else {
                vote(base + l, q[0], q[1], q[2]);
              }
            }
        }
  });
  // ---- 4. Each component's sign from its summed votes (ties: outside).
  std::vector<std::int64_t> sum_in(n_nodes, 0), sum_out(n_nodes, 0);
  for (std::uint32_t n = 0; n < n_nodes; ++n) {
    sum_in[unobserved_.root(n)] += votes_in[n];
    sum_out[unobserved_.root(n)] += votes_out[n];
  }
  node_value_.resize(n_nodes);
  for (std::uint32_t n = 0; n < n_nodes; ++n) {
    const std::uint32_t r = unobserved_.root(n);
    const bool inside = sum_in[r] > sum_out[r];
    node_value_[n] = inside ? -1.0f : 1.0f;
    if (r == n) {
      ++components_;
      components_inside_ += inside;
    }
  }
  for (std::size_t b = 0; b < nb; ++b)
    for (std::uint32_t n = unobserved_.node_begin(b); n < unobserved_.node_end(b); ++n)
      (node_value_[n] < 0 ? blocks_[b].has_inside : blocks_[b].has_outside) = 1;
  // ---- 5. Enclosed voids: components of outside voxels that do not reach the boundary.
  std::vector<std::uint8_t> out_kinds(nb, 0);
  for (std::size_t b = 0; b < nb; ++b)
    out_kinds[b] = !blocks_[b].has_outside ? 0 : (!blocks_[b].has_inside ? 1 : 2);
  outside_.build(grid_, std::move(out_kinds), [&](std::size_t b, bool* member) {
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    float vals[512];
    std::uint8_t un[512];
    gather(x0, y0, z0, kB, kB, kB, vals, un, false);
    for (int i = 0; i < 512; ++i) member[i] = !(vals[i] < 0.0f);
  });
  const std::uint32_t n_out = outside_.node_count();
  std::vector<std::uint8_t> exterior(n_out, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    const std::uint8_t kind = outside_.kind(b);
    if (kind == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    if (kind == 1) {
      exterior[outside_.node_begin(b)] = x0 == 0 || y0 == 0 || z0 == 0 || x1 == nx || y1 == ny || z1 == nz;
      return;
    }
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          if (!(x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1)) continue;
          const std::int64_t node = outside_.node_of(b, x, y, z);
          if (node >= 0) exterior[std::size_t(node)] = 1;
        }
  });
  for (std::uint32_t n = 0; n < n_out; ++n) exterior[outside_.root(n)] |= exterior[n];
  void_node_.resize(n_out);
  for (std::uint32_t n = 0; n < n_out; ++n) {
    void_node_[n] = !exterior[outside_.root(n)];
    if (outside_.root(n) == n && void_node_[n]) ++voids_filled_;
  }
  for (std::size_t b = 0; b < nb; ++b) {
    VoxelBlock& B = blocks_[b];
    if (outside_.kind(b) != 0) {
      bool any_void = false, any_open = false;
      for (std::uint32_t n = outside_.node_begin(b); n < outside_.node_end(b); ++n)
        (void_node_[n] ? any_void : any_open) = true;
      B.has_void = any_void;
      if (any_void) B.has_inside = 1;
      B.has_outside = any_open;
    }
    any_inside_ = any_inside_ || B.has_inside;
    any_outside_ = any_outside_ || B.has_outside;
  }
}

void FilledField::gather(int x0, int y0, int z0, int sx, int sy, int sz, float* value, std::uint8_t* unobserved,
                         bool fill_voids, int row_stride, int plane_stride) const {
  if (row_stride <= 0) row_stride = sx;
  if (plane_stride <= 0) plane_stride = row_stride * sy;
  const int lo[3] = {std::max(x0, 0), std::max(y0, 0), std::max(z0, 0)};
  const int hi[3] = {std::min(x0 + sx, grid_.nx), std::min(y0 + sy, grid_.ny), std::min(z0 + sz, grid_.nz)};
  // Every in-volume sample is written below; only a box reaching past the volume needs the
  // padding value (+1, observed) written first.
  if (lo[0] != x0 || lo[1] != y0 || lo[2] != z0 || hi[0] != x0 + sx || hi[1] != y0 + sy || hi[2] != z0 + sz) {
    for (int z = 0; z < sz; ++z)
      for (int y = 0; y < sy; ++y) {
        const std::size_t o = std::size_t(row_stride) * y + std::size_t(plane_stride) * z;
        std::fill(value + o, value + o + sx, 1.0f);
        std::fill(unobserved + o, unobserved + o + sx, std::uint8_t(0));
      }
  }
  if (lo[0] >= hi[0] || lo[1] >= hi[1] || lo[2] >= hi[2]) return;
  const int nx = grid_.nx, ny = grid_.ny;
  const Voxel* vox = volume_.data();
  const bool all_observed = all_observed_;
  const float min_weight = min_weight_;
  // One sub-box per voxel block overlapping the box; the block's kind is decided once.
  for (int kb = lo[2] / kB; kb * kB < hi[2]; ++kb)
    for (int jb = lo[1] / kB; jb * kB < hi[1]; ++jb)
      for (int ib = lo[0] / kB; ib * kB < hi[0]; ++ib) {
        const std::size_t b = grid_.index(ib, jb, kb);
        const VoxelBlock& B = blocks_[b];
        const int ax = std::max(lo[0], ib * kB), bx = std::min(hi[0], ib * kB + kB);
        const int ay = std::max(lo[1], jb * kB), by = std::min(hi[1], jb * kB + kB);
        const int az = std::max(lo[2], kb * kB), bz = std::min(hi[2], kb * kB + kB);
        const int w = bx - ax;
        auto rows = [&](auto&& body) {
          for (int z = az; z < bz; ++z)
            for (int y = ay; y < by; ++y) {
              const std::size_t o = std::size_t(ax - x0) + std::size_t(row_stride) * std::size_t(y - y0) +
                                    std::size_t(plane_stride) * std::size_t(z - z0);
              body(value + o, unobserved + o, vox + std::size_t(nx) * (std::size_t(y) + std::size_t(ny) * z) + ax, y,
                   z);
            }
        };
        switch (B.kind) {
          case BlockKind::outside_constant:
            rows([&](float* dv, std::uint8_t* du, const Voxel*, int, int) {
              for (int i = 0; i < w; ++i) {
                dv[i] = 1.0f;
                du[i] = 0;
              }
            });
            break;
          case BlockKind::free_observed:
            rows([&](float* dv, std::uint8_t* du, const Voxel* row, int, int) {
              for (int i = 0; i < w; ++i) {
                const Voxel v = row[i];
                const bool obs = v.tsdf == v.tsdf && (all_observed || v.weight >= min_weight);
                dv[i] = obs ? clamp_tsdf(v.tsdf) : 1.0f;
                du[i] = 0;
              }
            });
            break;
          case BlockKind::unobserved: {
            const float v = node_value_[unobserved_.node_begin(b)];
            rows([&](float* dv, std::uint8_t* du, const Voxel*, int, int) {
              for (int i = 0; i < w; ++i) {
                dv[i] = v;
                du[i] = 1;
              }
            });
            break;
          }
          case BlockKind::observed:
            rows([&](float* dv, std::uint8_t* du, const Voxel* row, int, int) {
              for (int i = 0; i < w; ++i) {
                dv[i] = clamp_tsdf(row[i].tsdf);
                du[i] = 0;
              }
            });
            break;
          case BlockKind::mixed: {
            const std::uint16_t* labels = unobserved_.labels(b);
            const std::uint32_t base = unobserved_.node_begin(b);
            rows([&](float* dv, std::uint8_t* du, const Voxel* row, int y, int z) {
              const std::uint16_t* lab = labels + kB * ((y & 7) + kB * (z & 7));
              for (int i = 0; i < w; ++i) {
                const std::uint16_t l = lab[(ax + i) & 7];
                if (l == kNoLabel) {
                  dv[i] = clamp_tsdf(row[i].tsdf);
                  du[i] = 0;
                } else {
                  dv[i] = node_value_[base + l];
                  du[i] = 1;
                }
              }
            });
            break;
          }
        }
        if (fill_voids && B.has_void) {
          const bool whole = outside_.kind(b) == 1;
          const std::uint16_t* labels = whole ? nullptr : outside_.labels(b);
          const std::uint32_t base = outside_.node_begin(b);
          rows([&](float* dv, std::uint8_t*, const Voxel*, int y, int z) {
            const std::uint16_t* lab = whole ? nullptr : labels + kB * ((y & 7) + kB * (z & 7));
            for (int i = 0; i < w; ++i) {
              if (dv[i] < 0.0f) continue;
              const std::uint32_t node = base + (whole ? 0u : lab[(ax + i) & 7]);
              if (void_node_[node]) dv[i] = -1.0f;
            }
          });
        }
      }
}

}  // namespace scanforge::extract_detail
