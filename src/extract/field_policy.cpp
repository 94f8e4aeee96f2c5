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
// union-find only inside blocks that mix; votes are counted per block in parallel, and the
// unions across block faces run in parallel on a lock-free union-find. Untouched blocks
// are never read, and touched ones only once, in memory order: into two bit masks per 8-voxel
// row (observed with tsdf < 0; member of an unobserved component), from which the labelling,
// the votes and the void search work a row at a time. The results depend only on the
// component structure, never on the order of unions or on the number of threads.
#include "extract/field_policy.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <numeric>
#include <utility>

#include "util/atomic_union_find.hpp"
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace scanforge::extract_detail {
namespace {

constexpr int kB = kBlockSide;  // 8
static_assert(kB == 8, "the label layout assumes 8^3 blocks");

/// Labels the 6-connected components of the member voxels of one block (bit lx of
/// rows[ly + 8 lz], extents ey, ez; no bit beyond the block's x extent), in order of their first
/// voxel. labels[lx + 8 (ly + 8 lz)] gets the label or kNoLabel. Returns the count.
///
/// Works on runs: each 8-voxel row is a bit mask, split into runs of consecutive members
/// (at most 4 per row); a run is joined to the runs it overlaps in the row below (y - 1) and
/// the row behind (z - 1), the union keeping the smaller run. Runs are numbered in scan order,
/// so a component's smallest run holds its first voxel and labels come out in the order of
/// the components' first voxels, exactly as a voxel-by-voxel labelling numbers them.
std::uint16_t label_block(const std::uint8_t* rows, int ey, int ez, std::uint16_t* labels) {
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
      unsigned m = rows[row];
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

/// Set bits of an 8-bit mask (no popcnt instruction in the baseline x86-64 target).
inline int popcount8(unsigned x) {
  x = x - ((x >> 1) & 0x55u);
  x = (x & 0x33u) + ((x >> 2) & 0x33u);
  return int((x + (x >> 4)) & 0x0Fu);
}

#if defined(__SSE2__)
/// The tsdf of voxels 4 h .. 4 h + 3 of a full row (voxels are (tsdf, weight) pairs), and their
/// weights in `w`.
inline __m128 tsdf_lanes(const Voxel* row, int h, __m128& w) {
  static_assert(sizeof(Voxel) == 2 * sizeof(float), "voxels are (tsdf, weight) pairs");
  const float* f = &row[0].tsdf + 8 * h;
  const __m128 a = _mm_loadu_ps(f), b = _mm_loadu_ps(f + 4);
  w = _mm_shuffle_ps(a, b, _MM_SHUFFLE(3, 1, 3, 1));
  return _mm_shuffle_ps(a, b, _MM_SHUFFLE(2, 0, 2, 0));
}
#endif

/// Row masks of the n (<= 8) voxels at `row`: bit x of `observed` when voxel x is observed, of
/// `inside` when it is observed with tsdf < 0. A full row takes four SSE2 compares per mask.
inline void row_masks(const Voxel* row, int n, bool all_observed, float min_weight, unsigned& observed,
                      unsigned& inside) {
#if defined(__SSE2__)
  if (n == kB) {
    const __m128 all = _mm_castsi128_ps(_mm_set1_epi32(all_observed ? -1 : 0)), min_w = _mm_set1_ps(min_weight);
    unsigned mo = 0, mi = 0;
    for (int h = 0; h < 2; ++h) {
      __m128 w;
      const __m128 t = tsdf_lanes(row, h, w);
      const __m128 obs = _mm_and_ps(_mm_cmpord_ps(t, t), _mm_or_ps(all, _mm_cmpge_ps(w, min_w)));
      mo |= unsigned(_mm_movemask_ps(obs)) << (4 * h);
      mi |= unsigned(_mm_movemask_ps(_mm_and_ps(obs, _mm_cmplt_ps(t, _mm_setzero_ps())))) << (4 * h);
    }
    observed = mo;
    inside = mi;
    return;
  }
#endif
  unsigned mo = 0, mi = 0;
  for (int x = 0; x < n; ++x) {
    const float t = row[x].tsdf, w = row[x].weight;
    const unsigned obs = unsigned(t == t) & (unsigned(all_observed) | unsigned(w >= min_weight));
    mo |= obs << x;
    mi |= (obs & unsigned(t < 0.0f)) << x;
  }
  observed = mo;
  inside = mi;
}

/// dv[i] = clamp_tsdf(row[i].tsdf) for a full row of 8 voxels: with SSE2, four loads, two
/// shuffles and the same max / min as clamp_tsdf (NaN and -0 pass through as there).
inline void clamp_row8(const Voxel* row, float* dv) {
#if defined(__SSE2__)
  const __m128 lo = _mm_set1_ps(-1.0f), hi = _mm_set1_ps(1.0f);
  for (int h = 0; h < 2; ++h) {
    __m128 w;
    const __m128 t = tsdf_lanes(row, h, w);
    // max_ps(x, y) = x > y ? x : y and min_ps(x, y) = x < y ? x : y: std::max(t, -1) and
    // std::min(m, 1) operand for operand.
    _mm_storeu_ps(dv + 4 * h, _mm_min_ps(hi, _mm_max_ps(lo, t)));
  }
#else
  for (int i = 0; i < kB; ++i) dv[i] = clamp_tsdf(row[i].tsdf);
#endif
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
  std::vector<std::uint8_t> mixed_rows(64 * n_mixed, 0);  // the members' row masks, for the faces
  std::vector<std::uint16_t> n_local(nb, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    if (kind_[b] == 1) n_local[b] = 1;
    if (kind_[b] != 2) return;
    int x0, y0, z0, x1, y1, z1;
    grid.extents(b, x0, y0, z0, x1, y1, z1);
    std::uint8_t* rows = mixed_rows.data() + label_offset_[b] / 8;
    mask(b, rows);
    n_local[b] = label_block(rows, y1 - y0, z1 - z0, labels_.data() + label_offset_[b]);
  });
  // Members on one face of a block (axis, side 0 = low, 1 = high) as 64 bits, face position
  // (u, v) at bit u + 8 v, where (u, v) = (y, z) for the x faces, (x, z) for y and (x, y) for z.
  auto face_members = [&](std::size_t b, int axis, int side) -> std::uint64_t {
    int x0, y0, z0, x1, y1, z1;
    grid.extents(b, x0, y0, z0, x1, y1, z1);
    const int ex = x1 - x0, ey = y1 - y0, ez = z1 - z0;
    std::uint8_t full[64] = {};
    const std::uint8_t* rows = full;
    if (kind_[b] == 2) {
      rows = mixed_rows.data() + label_offset_[b] / 8;
    } else {
      for (int lz = 0; lz < ez; ++lz)
        for (int ly = 0; ly < ey; ++ly) full[ly + kB * lz] = std::uint8_t((1u << ex) - 1u);
    }
    std::uint64_t m = 0;
    if (axis == 0) {
      const int lx = side ? ex - 1 : 0;
      for (int r = 0; r < 64; ++r) m |= std::uint64_t((rows[r] >> lx) & 1u) << r;
    } else if (axis == 1) {
      const int ly = side ? ey - 1 : 0;
      for (int lz = 0; lz < kB; ++lz) m |= std::uint64_t(rows[ly + kB * lz]) << (kB * lz);
    } else {
      const int lz = side ? ez - 1 : 0;
      for (int ly = 0; ly < kB; ++ly) m |= std::uint64_t(rows[ly + kB * lz]) << (kB * ly);
    }
    return m;
  };
  node_base_.assign(nb + 1, 0);
  for (std::size_t b = 0; b < nb; ++b) node_base_[b + 1] = node_base_[b] + n_local[b];

  // Nodes joined across each block's +x, +y, +z faces, by unions run in parallel on a lock-free
  // union-find that keeps the smaller root (util/atomic_union_find.hpp): every component's root
  // is its smallest node whatever the order of the unions.
  const std::uint32_t total = node_base_.back();
  root_.resize(total);
  std::iota(root_.begin(), root_.end(), 0u);
  std::uint32_t* const root = root_.data();
  parallel_blocks(nb, [&](std::size_t b) {
    if (kind_[b] == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid.extents(b, x0, y0, z0, x1, y1, z1);
    const int bi = x0 / kB, bj = y0 / kB, bk = z0 / kB;
    for (int axis = 0; axis < 3; ++axis) {
      const int nbc[3] = {bi + (axis == 0), bj + (axis == 1), bk + (axis == 2)};
      if (nbc[0] >= grid.bx || nbc[1] >= grid.by || nbc[2] >= grid.bz) continue;
      const std::size_t c = grid.index(nbc[0], nbc[1], nbc[2]);
      if (kind_[c] == 0) continue;
      if (kind_[b] == 1 && kind_[c] == 1) {
        util::uf_unite(root, node_base_[b], node_base_[c]);
        continue;
      }
      std::pair<std::uint32_t, std::uint32_t> last_pair{~0u, ~0u};
      // The face positions where both sides are members, from the row masks; the node of a
      // position in a block of one node is that node, else the voxel's label.
      const std::uint16_t* lb = kind_[b] == 2 ? labels_.data() + label_offset_[b] : nullptr;
      const std::uint16_t* lc = kind_[c] == 2 ? labels_.data() + label_offset_[c] : nullptr;
      const int last[3] = {x1 - x0 - 1, y1 - y0 - 1, z1 - z0 - 1};
      // Voxel index within a block of face position k = u + 8 v on `axis` at coordinate `at`.
      auto voxel = [axis](int k, int at) {
        const int u = k & 7, v = k >> 3;
        return axis == 0 ? at + kB * (u + kB * v) : axis == 1 ? u + kB * (at + kB * v) : u + kB * (v + kB * at);
      };
      for (std::uint64_t both = face_members(b, axis, 1) & face_members(c, axis, 0); both; both &= both - 1) {
        const int k = __builtin_ctzll(both);
        const std::pair<std::uint32_t, std::uint32_t> pq{node_base_[b] + (lb ? lb[voxel(k, last[axis])] : 0u),
                                                          node_base_[c] + (lc ? lc[voxel(k, 0)] : 0u)};
        // Neighbouring face voxels mostly repeat the last pair: united once.
        if (pq != last_pair) util::uf_unite(root, pq.first, pq.second);
        last_pair = pq;
      }
    }
  });
  for (std::uint32_t n = 0; n < total; ++n) root_[n] = util::uf_find(root, n);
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
  // Bits of the voxels of block column i in a row mask.
  auto x_bits = [&](int i) { return (1u << (std::min(nx, i * kB + kB) - i * kB)) - 1u; };

  // ---- 1. Block kinds and, per block, two row masks (row ly + 8 lz, bit lx) that every later
  // step reads instead of the voxels: the observed voxels with tsdf < 0 (none in untouched
  // blocks, which hold (1, 0)) and the members of the unobserved components (every voxel of an
  // all-unobserved block, the unobserved voxels of a mixed one, none elsewhere). Parallel over
  // rows of blocks along x, each read in memory order, voxel row after voxel row.
  std::vector<std::uint8_t> kinds(nb, 0);
  std::vector<std::uint8_t> inside_rows(64 * nb, 0), member_rows(64 * nb, 0);
  const int bxn = grid_.bx, byn = grid_.by, bzn = grid_.bz;
  parallel_blocks(std::size_t(byn) * std::size_t(bzn), [&](std::size_t jk) {
    const std::size_t first = jk * std::size_t(bxn);  // block (0, j, k)
    const int y0 = int(jk % std::size_t(byn)) * kB, z0 = int(jk / std::size_t(byn)) * kB;
    const int y1 = std::min(ny, y0 + kB), z1 = std::min(nz, z0 + kB);
    // Per block of the row: its observed voxels (in member_rows until the kind is known), and
    // whether any / every voxel is observed, any observed one inside or outside. The settings
    // and arrays are in locals: the byte stores could alias anything reached through captures.
    const bool all_obs = all_observed;
    const float min_w = min_weight;
    const Voxel* const voxels = vox;
    std::uint8_t* const observed_out = member_rows.data() + 64 * first;
    std::uint8_t* const inside_out = inside_rows.data() + 64 * first;
    std::vector<std::uint8_t> touched_row(static_cast<std::size_t>(bxn));
    for (int i = 0; i < bxn; ++i) touched_row[i] = is_touched(first + std::size_t(i));
    std::vector<unsigned> any_obs(std::size_t(bxn), 0), every_obs(std::size_t(bxn), ~0u);
    std::vector<unsigned> obs_in(std::size_t(bxn), 0), obs_out(std::size_t(bxn), 0);
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y) {
        const int r = (y - y0) + kB * (z - z0);
        const Voxel* row = voxels + vindex(0, y, z);
        // The touched blocks' part of the slab's next row is requested while this one is read
        // (the rows of a slab are contiguous only in runs of eight, which defeats the hardware
        // prefetcher at every step to the next plane).
        const bool next_plane = y + 1 == y1;
        if (!next_plane || z + 1 < z1) {
          const Voxel* next = row + (next_plane ? std::size_t(ny) - std::size_t(y1 - y0) + 1 : 1) * std::size_t(nx);
          for (int i = 0; i < bxn; ++i)
            if (touched_row[i]) {
              __builtin_prefetch(next + kB * i);
              __builtin_prefetch(next + kB * i + std::min(kB, nx - kB * i) - 1);
            }
        }
        for (int i = 0; i < bxn; ++i) {
          if (!touched_row[i]) continue;
          unsigned mo, mi;
          row_masks(row + kB * i, std::min(kB, nx - kB * i), all_obs, min_w, mo, mi);
          observed_out[64 * i + r] = std::uint8_t(mo);
          inside_out[64 * i + r] = std::uint8_t(mi);
          any_obs[i] |= mo;
          every_obs[i] &= mo | ~x_bits(i);
          obs_in[i] |= mi;
          obs_out[i] |= mo & ~mi;
        }
      }
    for (int i = 0; i < bxn; ++i) {
      const std::size_t b = first + std::size_t(i);
      VoxelBlock& B = blocks_[b];
      const unsigned xb = x_bits(i);
      std::uint8_t* members = member_rows.data() + 64 * b;
      auto all_members = [&] {
        for (int z = 0; z < z1 - z0; ++z) std::fill_n(members + kB * z, y1 - y0, std::uint8_t(xb));
      };
      if (!touched_row[i]) {
        if (all_observed || is_free(b)) {
          B.kind = BlockKind::outside_constant;
          B.has_outside = 1;
        } else {
          B.kind = BlockKind::unobserved;
          kinds[b] = 1;
          all_members();
        }
        continue;
      }
      const bool unobserved = (every_obs[i] & 0xFFu) != 0xFFu;
      B.has_inside = obs_in[i] != 0;
      B.has_outside = obs_out[i] != 0;
      if (is_free(b)) {
        // Seen empty: what no frame integrated is outside, observed voxels keep their tsdf.
        B.kind = BlockKind::free_observed;
        if (unobserved) B.has_outside = 1;
        std::fill_n(members, 64, std::uint8_t(0));
      } else if (!unobserved) {
        B.kind = BlockKind::observed;
        std::fill_n(members, 64, std::uint8_t(0));
      } else if (any_obs[i] == 0) {
        B.kind = BlockKind::unobserved;
        kinds[b] = 1;
        all_members();
      } else {
        B.kind = BlockKind::mixed;
        kinds[b] = 2;
        for (int z = 0; z < z1 - z0; ++z)  // the block's rows only: the others stay empty
          for (int y = 0; y < y1 - y0; ++y) members[y + kB * z] = std::uint8_t(~members[y + kB * z] & xb);
      }
    }
  });
  // ---- 2. Components of unobserved voxels.
  unobserved_.build(grid_, std::move(kinds),
                    [&](std::size_t b, std::uint8_t* rows) { std::copy_n(member_rows.data() + 64 * b, 64, rows); });
  // ---- 3. Votes, per block for its own nodes (parallel): each face between a member voxel and
  // a voxel that is not one votes inside when that voxel is observed with tsdf < 0, else
  // outside; a face on the volume's boundary votes outside. Row masks give every face of a
  // row at once: a neighbour outside the volume reads as a non-member voting outside.
  const std::uint32_t n_nodes = unobserved_.node_count();
  std::vector<std::int64_t> votes_in(n_nodes, 0), votes_out(n_nodes, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    const std::uint8_t kind = unobserved_.kind(b);
    if (kind == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    const int bi = x0 / kB, bj = y0 / kB, bk = z0 / kB;
    const std::size_t sy = std::size_t(bxn), sz = std::size_t(bxn) * std::size_t(byn);
    // A face between two voxels of all-unobserved blocks never votes: such a block needs only
    // the rows on its sides that face other blocks (all of them along x, the end voxels).
    bool side_member[6] = {false, false, false, false, false, false};  // -x, +x, -y, +y, -z, +z
    if (kind == 1) {
      auto member_block = [&](bool in_grid, std::size_t c) { return in_grid && unobserved_.kind(c) == 1; };
      side_member[0] = member_block(bi > 0, b - 1);
      side_member[1] = member_block(bi + 1 < bxn, b + 1);
      side_member[2] = member_block(bj > 0, b - sy);
      side_member[3] = member_block(bj + 1 < byn, b + sy);
      side_member[4] = member_block(bk > 0, b - sz);
      side_member[5] = member_block(bk + 1 < bzn, b + sz);
      if (std::all_of(side_member, side_member + 6, [](bool m) { return m; })) return;
    }
    const bool x_quiet = side_member[0] && side_member[1];
    const std::uint32_t base = unobserved_.node_begin(b);
    const bool one_node = unobserved_.node_end(b) - base == 1;
    const std::uint16_t* labels = kind == 2 ? unobserved_.labels(b) : nullptr;
    const int ex = x1 - x0, ey = y1 - y0, ez = z1 - z0;
    // Row r of block c: members and inside voters; none outside the grid.
    struct Row {
      unsigned member, inside;
    };
    auto row_at = [&](bool in_grid, std::size_t c, int r) {
      return in_grid ? Row{member_rows[64 * c + r], inside_rows[64 * c + r]} : Row{0u, 0u};
    };
    std::int64_t in_total = 0, out_total = 0;
    auto count = [&](unsigned faces, unsigned inside, int r) {
      const unsigned in = faces & inside, out = faces & ~inside;
      if (one_node) {
        in_total += popcount8(in);
        out_total += popcount8(out);
        return;
      }
      const std::uint16_t* lab = labels + kB * r;
      for (unsigned m = in; m; m &= m - 1) ++votes_in[base + lab[__builtin_ctz(m)]];
      for (unsigned m = out; m; m &= m - 1) ++votes_out[base + lab[__builtin_ctz(m)]];
    };
    for (int lz = 0; lz < ez; ++lz)
      for (int ly = 0; ly < ey; ++ly) {
        const int r = ly + kB * lz;
        const unsigned m = member_rows[64 * b + r];
        if (!m) continue;
        if (x_quiet && (ly > 0 || side_member[2]) && (ly + 1 < ey || side_member[3]) && (lz > 0 || side_member[4]) &&
            (lz + 1 < ez || side_member[5]))
          continue;  // kind 1: every face of this row is shared with a member voxel
        // Along x: the row with its neighbours' end voxels, bit p for voxel x0 + p - 1.
        const Row left = row_at(bi > 0, b - 1, r), right = row_at(x1 < nx, b + 1, r);
        const unsigned em = (m << 1) | ((left.member >> 7) & 1u) | ((right.member & 1u) << (ex + 1));
        const unsigned ei = (unsigned(inside_rows[64 * b + r]) << 1) | ((left.inside >> 7) & 1u) |
                            ((right.inside & 1u) << (ex + 1));
        count(m & ~em, ei, r);
        count(m & ~(em >> 2), ei >> 2, r);
        // Along y and z: whole neighbouring rows, in this block or the next one.
        const Row rows[4] = {
            ly > 0 ? row_at(true, b, r - 1) : row_at(bj > 0, b - sy, r + kB - 1),
            ly + 1 < ey ? row_at(true, b, r + 1) : row_at(y1 < ny, b + sy, r - ly),
            lz > 0 ? row_at(true, b, r - kB) : row_at(bk > 0, b - sz, r + kB * (kB - 1)),
            lz + 1 < ez ? row_at(true, b, r + kB) : row_at(z1 < nz, b + sz, r - kB * lz),
        };
        for (const Row& q : rows) count(m & ~q.member, q.inside, r);
      }
    votes_in[base] += in_total;
    votes_out[base] += out_total;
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
  SparseComponents outside;
  outside.build(grid_, std::move(out_kinds), [&](std::size_t b, std::uint8_t* rows) {
    // Outside: neither observed with tsdf < 0 nor a member of an inside unobserved component.
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    const unsigned xb = x_bits(x0 / kB);
    const std::uint32_t base = unobserved_.node_begin(b), nodes = unobserved_.node_end(b) - base;
    // With one unobserved node in the block (or none) its members are all inside or all outside.
    const unsigned one_inside = nodes == 1 && node_value_[base] < 0.0f ? 0xFFu : 0u;
    for (int lz = 0; lz < z1 - z0; ++lz)
      for (int ly = 0; ly < y1 - y0; ++ly) {
        const int r = ly + kB * lz;
        unsigned inside = inside_rows[64 * b + r];
        const unsigned members = member_rows[64 * b + r];
        if (nodes <= 1) {
          inside |= members & one_inside;
        } else {
          for (unsigned m = members; m; m &= m - 1) {
            const int x = __builtin_ctz(m);
            if (node_value_[base + unobserved_.labels(b)[x + kB * r]] < 0.0f) inside |= 1u << x;
          }
        }
        rows[r] = std::uint8_t(xb & ~inside);
      }
  });
  const std::uint32_t n_out = outside.node_count();
  std::vector<std::uint8_t> exterior(n_out, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    const std::uint8_t kind = outside.kind(b);
    if (kind == 0) return;
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    if (kind == 1) {
      exterior[outside.node_begin(b)] = x0 == 0 || y0 == 0 || z0 == 0 || x1 == nx || y1 == ny || z1 == nz;
      return;
    }
    if (!(x0 == 0 || y0 == 0 || z0 == 0 || x1 == nx || y1 == ny || z1 == nz)) return;
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y)
        for (int x = x0; x < x1; ++x) {
          if (!(x == 0 || y == 0 || z == 0 || x == nx - 1 || y == ny - 1 || z == nz - 1)) continue;
          const std::int64_t node = outside.node_of(b, x, y, z);
          if (node >= 0) exterior[std::size_t(node)] = 1;
        }
  });
  for (std::uint32_t n = 0; n < n_out; ++n) exterior[outside.root(n)] |= exterior[n];
  std::vector<std::uint8_t> void_node(n_out);
  for (std::uint32_t n = 0; n < n_out; ++n) {
    void_node[n] = !exterior[outside.root(n)];
    if (outside.root(n) == n && void_node[n]) ++voids_filled_;
  }
  for (std::size_t b = 0; b < nb; ++b) {
    VoxelBlock& B = blocks_[b];
    if (outside.kind(b) != 0) {
      bool any_void = false, any_open = false;
      for (std::uint32_t n = outside.node_begin(b); n < outside.node_end(b); ++n)
        (void_node[n] ? any_void : any_open) = true;
      B.has_void = any_void;
      if (any_void) B.has_inside = 1;
      B.has_outside = any_open;
    }
    any_inside_ = any_inside_ || B.has_inside;
    any_outside_ = any_outside_ || B.has_outside;
  }
  // Row masks of the void voxels of the blocks that have some: what the gather fills.
  void_offset_.assign(nb, 0);
  std::size_t n_void_blocks = 0;
  for (std::size_t b = 0; b < nb; ++b)
    if (blocks_[b].has_void) void_offset_[b] = std::uint32_t(64 * n_void_blocks++);
  void_rows_.assign(64 * n_void_blocks, 0);
  parallel_blocks(nb, [&](std::size_t b) {
    if (!blocks_[b].has_void) return;
    int x0, y0, z0, x1, y1, z1;
    grid_.extents(b, x0, y0, z0, x1, y1, z1);
    std::uint8_t* rows = void_rows_.data() + void_offset_[b];
    for (int z = z0; z < z1; ++z)
      for (int y = y0; y < y1; ++y) {
        unsigned m = 0;
        for (int x = x0; x < x1; ++x) {
          const std::int64_t node = outside.node_of(b, x, y, z);
          m |= unsigned(node >= 0 && void_node[std::size_t(node)]) << (x - x0);
        }
        rows[(y - y0) + kB * (z - z0)] = std::uint8_t(m);
      }
  });
}

void FilledField::prefetch_box(int x0, int y0, int z0, int sx, int sy, int sz) const {
  const int lo[3] = {std::max(x0, 0), std::max(y0, 0), std::max(z0, 0)};
  const int hi[3] = {std::min(x0 + sx, grid_.nx), std::min(y0 + sy, grid_.ny), std::min(z0 + sz, grid_.nz)};
  if (lo[0] >= hi[0]) return;
  const Voxel* vox = volume_.data();
  for (int z = lo[2]; z < hi[2]; ++z)
    for (int y = lo[1]; y < hi[1]; ++y) {
      const Voxel* row = vox + std::size_t(grid_.nx) * (std::size_t(y) + std::size_t(grid_.ny) * z);
      __builtin_prefetch(row + lo[0]);
      __builtin_prefetch(row + hi[0] - 1);
    }
}

void FilledField::gather_box(int x0, int y0, int z0, int sx, int sy, int sz, float* value, std::uint8_t* unobserved,
                             int row_stride, int plane_stride) const {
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
              if (w == kB) {
                clamp_row8(row, dv);
                std::fill_n(du, kB, std::uint8_t(0));
                return;
              }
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
        if (B.has_void) {
          const std::uint8_t* void_rows = void_rows_.data() + void_offset_[b];
          const unsigned row_bits = (1u << w) - 1u;
          rows([&](float* dv, std::uint8_t*, const Voxel*, int y, int z) {
            for (unsigned m = (unsigned(void_rows[(y & 7) + kB * (z & 7)]) >> (ax & 7)) & row_bits; m; m &= m - 1)
              dv[__builtin_ctz(m)] = -1.0f;
          });
        }
      }
}

}  // namespace scanforge::extract_detail
