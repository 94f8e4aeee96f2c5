// Watertight, 2-manifold Marching Cubes (CPU, oneTBB).
//
// Why not textbook MC: the classic tables resolve ambiguous faces per cell, so neighbours can
// disagree and leave holes; vertices are usually welded by position afterwards, which merges
// distinct vertices that round to the same float and creates non-manifold edges; and the
// surface simply stops where the volume or the observed data ends. A printable mesh needs a
// closed 2-manifold for any input, so every step here is built to make shared decisions
// identical in the cells that share them:
//
//  * Field. The contoured field is the policy-filled TSDF (field_policy.cpp: blocks seen empty
//    are outside, other unobserved components take the sign their surroundings vote for;
//    outside pockets enclosed by inside space are filled, since their surface would be an
//    inward-wound shell), padded by one virtual layer of +1 voxels on every side, so a surface
//    leaving the volume is closed by a cap on the box face. Padded voxel P sits at
//    origin + voxel * (P - 1). Cells: (nx+1)(ny+1)(nz+1).
//  * Signs. A corner is inside iff its value is < 0; an exact 0 is outside.
//  * Vertices. One per crossed grid edge, created only by the cell at the edge's lower end,
//    at t = v0 / (v0 - v1) from the lower end, clamped to [1/64, 63/64] so no vertex sits on a
//    grid point: vertices on distinct edges are >= voxel/64 apart and three vertices on three
//    distinct edges of a cube are never collinear (no zero-area triangles). Edges from a
//    padding voxel into the volume use t = 1/2: the caps are exactly flat, half a voxel outside
//    the box (the flat base on the support face).
//  * Faces. An ambiguous face is resolved by the asymptotic decider computed from its four
//    corner values in grid order (mc_math.hpp), so both cells draw the same face contour.
//    Ambiguity in the cell interior is not modelled: each contour loop is its own disk.
//  * Tables. Generated at start-up from the face contours (mc_tables.cpp), triangulating every
//    loop without a diagonal between two vertices on a common cube face, which the neighbour
//    across that face could also use; loops that cannot avoid one get a centre vertex.
//  * Normals. Central-difference gradient of the filled, padded field at the edge's two ends,
//    interpolated at t and normalised (it points from inside to outside); where it vanishes,
//    the area-weighted normal of the vertex's triangles.
//
// The per-cell work (classification, edge vertices, emission) is in mc_cell.hpp and the
// checks, block choice, sample gathering and final cleanup in extract_plan.cpp, shared with the
// CUDA extractor (backend/cuda/cuda_extract.cu), which runs the same passes with a CUDA block
// per cell block and gives the same mesh.
//
// Passes: (1) the policy labels unobserved space, fills enclosed voids and flags, per 8^3
// voxel block, whether the filled field has inside and outside values; only 8^3 blocks of
// cells whose corners can differ in sign are visited, the rest is skipped without reading a
// voxel. (2) Cells, per chunk of consecutive active blocks in parallel, one block at a time:
// gather the block's samples once (11^3 with the gradient layer when normals are wanted, else
// the 9^3 corners), find the cells with surface from per-row inside bit masks (four row masks
// decide a row of 8 cells), classify only those (configuration, face decisions over the
// table's list of ambiguous faces, case), then emit their vertices and triangles into the
// chunk's arrays with block-local vertex indices; a vertex owned by a cell of a following
// block is written as a reference to that block's low-face table, which is all that cells of
// other blocks refer to. (3) Scan: exclusive prefix sums over the active blocks in block order
// give each block's first vertex and triangle. (4) Copy, per chunk in parallel: the chunks'
// arrays go to their place in the mesh, triangle indices offset by the block's first vertex and
// references into following blocks resolved through their low-face tables. Output order is
// block order, then cell order, then table order: the same bytes for any number of threads.
// (5) Small components are dropped (components.cpp) and the statistics are summed in triangle
// order.
#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <cstdint>
#include <limits>
#include <vector>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#include "extract/extract_cpu.hpp"
#include "extract/extract_plan.hpp"
#include "extract/mc_blocks.hpp"
#include "extract/mc_cell.hpp"
#include "scanforge/error.hpp"
#include "util/uninit_vector.hpp"

namespace scanforge {
namespace {

using namespace extract_detail;
using mc::kCB;
using mc::kCells;
using mc::kG;
using mc::kGS;
constexpr int kFaceCells = kCells - (kCB - 1) * (kCB - 1) * (kCB - 1);  // cells on the low faces

/// Index of a cell with some local coordinate 0 among the block's low-face cells.
inline int face_cell_index(int lx, int ly, int lz) {
  if (lz == 0) return lx + kCB * ly;
  if (ly == 0) return kCB * kCB + lx + kCB * (lz - 1);
  return kCB * kCB + kCB * (kCB - 1) + (ly - 1) + (kCB - 1) * (lz - 1);
}

/// What the cell pass keeps per active block for the scan and the copy.
struct BlockCount {
  std::uint32_t vertices = 0, triangles = 0;
  std::size_t ambiguous = 0;
  std::uint16_t face_vertex[kFaceCells];  // first block-local vertex of each low-face cell
  std::uint8_t face_mask[kFaceCells];     // its owned crossed edges (bit = axis)
};

/// Active blocks per chunk: the unit of parallel work and of the intermediate arrays.
constexpr std::size_t kChunkBlocks = 8;

/// The surface of a chunk of consecutive active blocks, block after block, before the scan:
/// triangle corners are block-local vertex indices or foreign references (encode_foreign).
/// Grown block after block and written in full by the emission (no zero-fill on growth).
struct ChunkSurface {
  util::UninitVector<float> pos, nrm;
  util::UninitVector<std::uint8_t> flags;
  util::UninitVector<std::uint32_t> tris;
};

/// A triangle corner on the vertex owned on `axis` by low-face cell `fc` of the block
/// `step` (bit k: +1 along axis k) after this one. Block-local indices stay below 2^16.
constexpr std::uint32_t kForeign = 0x80000000u;
inline std::uint32_t encode_foreign(unsigned step, int fc, int axis) {
  return kForeign | (step << 10) | (std::uint32_t(fc) << 2) | std::uint32_t(axis);
}

/// Gathered samples and the per-cell tables of one block.
struct BlockScratch {
  float val[kGS];
  std::uint8_t unobs[kGS];
  std::uint16_t cell_vertex[kCells];  // first block-local vertex of each cell
  std::uint8_t cell_mask[kCells];     // owned crossed edges
  /// Cells with surface, in cell order: cell index | mc::pack_info(configuration, face bits) << 9.
  std::uint32_t surface_cells[kCells];
  /// What a triangle corner on `axis` of the cell at block-local o (0..8 per axis) refers to,
  /// at [3 (o.x + 9 (o.y + 9 o.z)) + axis]: for a cell of the block, its vertex's block-local
  /// index (written for the cells with surface, whose crossed edges are all that triangles
  /// use); for o with a coordinate 8, the foreign reference into the following block, which
  /// depends on o and the axis only and is written once by the constructor.
  std::uint32_t corner_ref[3 * (kCB + 1) * (kCB + 1) * (kCB + 1)];

  BlockScratch() {
    for (int z = 0; z <= kCB; ++z)
      for (int y = 0; y <= kCB; ++y)
        for (int x = 0; x <= kCB; ++x) {
          if (x < kCB && y < kCB && z < kCB) continue;
          const unsigned step = unsigned(x == kCB) | (unsigned(y == kCB) << 1) | (unsigned(z == kCB) << 2);
          for (int a = 0; a < 3; ++a)
            corner_ref[3 * (x + (kCB + 1) * (y + (kCB + 1) * z)) + a] =
                encode_foreign(step, face_cell_index(x & (kCB - 1), y & (kCB - 1), z & (kCB - 1)), a);
        }
  }
};

/// The vertex a triangle of a block refers to on `axis` of the cell at block-local o: its
/// block-local index from the per-cell table, or a foreign reference into a following block.
struct LocalResolve {
  const BlockScratch& s;
  std::uint32_t operator()(const int o[3], int a) const {
    return s.corner_ref[3 * (o[0] + (kCB + 1) * (o[1] + (kCB + 1) * o[2])) + a];
  }
};

/// Bit x (0..8) set when sample r[x] is inside (mc::is_inside: < 0). With SSE2 the first
/// eight in two compares: cmplt_ps is false for NaN and for -0, as `< 0.0f` is.
inline unsigned inside_row_mask(const float* r) {
#if defined(__SSE2__)
  static_assert(kCB == 8, "eight samples in two SSE2 lanes, the ninth alone");
  const __m128 zero = _mm_setzero_ps();
  const unsigned lo = unsigned(_mm_movemask_ps(_mm_cmplt_ps(_mm_loadu_ps(r), zero)));
  const unsigned hi = unsigned(_mm_movemask_ps(_mm_cmplt_ps(_mm_loadu_ps(r + 4), zero)));
  return lo | (hi << 4) | (unsigned(mc::is_inside(r[8])) << 8);
#else
  unsigned m = 0;
  for (int x = 0; x <= kCB; ++x) m |= unsigned(mc::is_inside(r[x])) << x;
  return m;
#endif
}

/// Cell pass for active block `rank`: classifies its cells and appends their vertices (owned
/// edges, then centres) and triangles, in cell order, to the chunk's arrays.
void block_cells(const ExtractPlan& plan, std::size_t rank, bool normals, BlockCount& c, ChunkSurface& out,
                 BlockScratch& s) {
  gather_block_samples(plan, rank, normals, s.val, s.unobs);
  int ncell[3];
  plan.cell_extent(rank, ncell);
  const mc::Tables& T = *plan.tables;
  std::uint32_t nv = 0, nt = 0;
  std::size_t ambiguous = 0;
  int nsurf = 0;
  float v[8];
  std::fill(s.cell_vertex, s.cell_vertex + kCells, std::uint16_t(0));
  std::fill(s.cell_mask, s.cell_mask + kCells, std::uint8_t(0));
  // Inside bits of the corner samples, one 9-bit row mask per (y, z) sample row: a cell has
  // surface iff its eight corners are neither all outside nor all inside, which four row masks
  // decide for a whole row of cells at once.
  std::uint16_t inside[kCB + 1][kCB + 1];
  for (int z = 0; z <= kCB; ++z)
    for (int y = 0; y <= kCB; ++y) {
      const float* r = s.val + (y + 1) * kG + (z + 1) * kG * kG + 1;
      inside[z][y] = std::uint16_t(inside_row_mask(r));
    }
  const unsigned row_cells = (1u << ncell[0]) - 1u;
  for (int lz = 0; lz < ncell[2]; ++lz)
    for (int ly = 0; ly < ncell[1]; ++ly) {
      const unsigned m00 = inside[lz][ly], m10 = inside[lz][ly + 1], m01 = inside[lz + 1][ly],
                     m11 = inside[lz + 1][ly + 1];
      const unsigned any = m00 | m10 | m01 | m11, all = m00 & m10 & m01 & m11;
      unsigned surf = (any | (any >> 1)) & ~(all & (all >> 1)) & row_cells;
      if (!surf) continue;
      const float* r00 = s.val + (ly + 1) * kG + (lz + 1) * kG * kG + 1;
      const float* r10 = r00 + kG;
      const float* r01 = r00 + kG * kG;
      const float* r11 = r01 + kG;
      while (surf) {
        const int lx = __builtin_ctz(surf);
        surf &= surf - 1;
        const int ci = lx + kCB * (ly + kCB * lz);
        v[0] = r00[lx];
        v[1] = r00[lx + 1];
        v[2] = r10[lx];
        v[3] = r10[lx + 1];
        v[4] = r01[lx];
        v[5] = r01[lx + 1];
        v[6] = r11[lx];
        v[7] = r11[lx + 1];
        const mc::CellClass cc = mc::classify_cell(T, v);
        s.cell_vertex[ci] = std::uint16_t(nv);
        // The vertex on each axis (those of uncrossed edges are never referred to).
        std::uint32_t* ref = s.corner_ref + 3 * (lx + (kCB + 1) * (ly + (kCB + 1) * lz));
        ref[0] = nv;
        ref[1] = nv + (cc.mask & 1u);
        ref[2] = nv + (cc.mask & 1u) + ((cc.mask >> 1) & 1u);
        s.cell_mask[ci] = std::uint8_t(cc.mask);
        nv += std::uint32_t(cc.vertices);
        nt += std::uint32_t(cc.triangles);
        ambiguous += std::size_t(cc.ambiguous_low);
        s.surface_cells[nsurf++] = std::uint32_t(ci) | (std::uint32_t(mc::pack_info(cc.config, cc.bits)) << 9);
      }
    }
  c.vertices = nv;
  c.triangles = nt;
  c.ambiguous = ambiguous;
  // Low-face tables, in face_cell_index order: the lz = 0 face, then the ly = 0 and lx = 0 ones.
  int fc = 0;
  auto keep = [&](int ci) {
    c.face_vertex[fc] = s.cell_vertex[ci];
    c.face_mask[fc++] = s.cell_mask[ci];
  };
  for (int ci = 0; ci < kCB * kCB; ++ci) keep(ci);
  for (int lz = 1; lz < kCB; ++lz)
    for (int lx = 0; lx < kCB; ++lx) keep(lx + kCB * kCB * lz);
  for (int lz = 1; lz < kCB; ++lz)
    for (int ly = 1; ly < kCB; ++ly) keep(kCB * (ly + kCB * lz));
  if (nsurf == 0) return;
  const std::size_t v0 = out.flags.size(), t0 = out.tris.size() / 3;
  out.pos.resize(3 * (v0 + nv));
  if (normals) out.nrm.resize(3 * (v0 + nv));
  out.flags.resize(v0 + nv);
  out.tris.resize(3 * (t0 + nt));
  const mc::MeshOut mo{out.pos.data() + 3 * v0, normals ? out.nrm.data() + 3 * v0 : nullptr, out.flags.data() + v0,
                       out.tris.data() + 3 * t0};
  const mc::BlockFrame frame = plan.frame(rank, s.val, s.unobs, normals);
  const LocalResolve resolve{s};
  std::uint64_t t_next = 0;
  for (int i = 0; i < nsurf; ++i) {
    const int ci = int(s.surface_cells[i] & 511u);
    const mc::CellClass cc = mc::class_from_info(T, std::uint16_t(s.surface_cells[i] >> 9));
    // A foreign reference is never UINT32_MAX, so emit_cell cannot fail here; references are
    // checked when the copy resolves them.
    mc::emit_cell(T, frame, ci & 7, (ci >> 3) & 7, ci >> 6, cc, s.cell_vertex[ci], t_next, mo, resolve);
    t_next += std::uint64_t(cc.triangles);
  }
}

/// The final index of a chunk triangle corner `idx` of active block `rank` (first vertex `vb`):
/// a foreign reference is looked up in the low-face table of the block it names.
std::uint32_t resolve_corner(const ExtractPlan& plan, const std::vector<BlockCount>& counts,
                             const std::vector<std::uint64_t>& vbase, std::size_t rank, std::uint32_t vb,
                             std::uint32_t idx) {
  if (!(idx & kForeign)) return vb + idx;
  const int a = int(idx & 3u), fc = int((idx >> 2) & 255u);
  const unsigned step = (idx >> 10) & 7u;
  int nb[3];
  for (int k = 0; k < 3; ++k) nb[k] = plan.coords[3 * rank + k] + int((step >> k) & 1u);
  std::int32_t r = -1;
  if (nb[0] < plan.ncb[0] && nb[1] < plan.ncb[1] && nb[2] < plan.ncb[2])
    r = plan.active_rank[std::size_t(nb[0]) + std::size_t(plan.ncb[0]) * (nb[1] + std::size_t(plan.ncb[1]) * nb[2])];
  if (r < 0 || !((counts[r].face_mask[fc] >> a) & 1u))
    throw Error(ErrorKind::internal, "extract: a triangle refers to a vertex no cell created (bug)");
  return std::uint32_t(vbase[r]) + counts[r].face_vertex[fc] + mc::owned_slot(counts[r].face_mask[fc], a);
}

}  // namespace

ExtractResult extract_surface_cpu(const TsdfVolume& volume, const ExtractParams& params) {
  const ExtractPlan plan = plan_extraction(volume, params);
  return finish_extraction(plan, extract_cells_cpu(plan, params), params);
}

RawSurface extract_cells_cpu(const ExtractPlan& plan, const ExtractParams& params) {
  const std::size_t nact = plan.active_count();
  const std::size_t nchunks = (nact + kChunkBlocks - 1) / kChunkBlocks;
  const bool normals = params.compute_normals;
  // Cells.
  std::vector<BlockCount> counts(nact);
  std::vector<ChunkSurface> chunks(nchunks);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nchunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
    BlockScratch s;
    for (std::size_t c = r.begin(); c != r.end(); ++c)
      for (std::size_t i = c * kChunkBlocks; i < std::min(nact, (c + 1) * kChunkBlocks); ++i) {
        // The voxels of the block after next load while this one is gathered and emitted.
        if (i + 2 < nact) prefetch_block_samples(plan, i + 2, normals);
        block_cells(plan, i, normals, counts[i], chunks[c], s);
      }
  });
  // Scan.
  std::vector<std::uint64_t> vbase(nact + 1, 0), tbase(nact + 1, 0);
  RawSurface raw;
  for (std::size_t i = 0; i < nact; ++i) {
    vbase[i + 1] = vbase[i] + counts[i].vertices;
    tbase[i + 1] = tbase[i] + counts[i].triangles;
    raw.ambiguous_faces += counts[i].ambiguous;
  }
  if (vbase.back() >= std::numeric_limits<std::uint32_t>::max() ||
      tbase.back() >= std::numeric_limits<std::uint32_t>::max())
    throw Error(ErrorKind::limit_exceeded,
                "extract: the surface has more than 2^32 vertices or triangles; use a larger voxel size");
  // Copy.
  Mesh& mesh = raw.mesh;
  resize_fresh(mesh.positions, vbase.back());
  if (normals) resize_fresh(mesh.normals, vbase.back());
  resize_fresh(mesh.triangles, tbase.back());
  resize_fresh(raw.flags, vbase.back());
  static_assert(sizeof(Vec3f) == 3 * sizeof(float) && sizeof(mesh.triangles[0]) == 3 * sizeof(std::uint32_t));
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, nchunks, 1), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t c = r.begin(); c != r.end(); ++c) {
      const ChunkSurface& ch = chunks[c];
      const std::size_t first = c * kChunkBlocks;
      const std::size_t cv = vbase[first], ct = tbase[first];
      const std::size_t nv = ch.flags.size();
      std::copy(ch.pos.begin(), ch.pos.end(), reinterpret_cast<float*>(mesh.positions.data() + cv));
      if (normals) std::copy(ch.nrm.begin(), ch.nrm.end(), reinterpret_cast<float*>(mesh.normals.data() + cv));
      std::copy(ch.flags.begin(), ch.flags.begin() + std::ptrdiff_t(nv), raw.flags.begin() + std::ptrdiff_t(cv));
      std::uint32_t* tris = mesh.triangles.empty() ? nullptr : mesh.triangles[ct].data();
      for (std::size_t i = first; i < std::min(nact, first + kChunkBlocks); ++i) {
        const std::uint32_t vb = std::uint32_t(vbase[i]);
        const std::size_t b = 3 * (tbase[i] - ct), e = 3 * (tbase[i + 1] - ct);
        for (std::size_t k = b; k < e; ++k) tris[k] = resolve_corner(plan, counts, vbase, i, vb, ch.tris[k]);
      }
    }
  });
  return raw;
}

}  // namespace scanforge
