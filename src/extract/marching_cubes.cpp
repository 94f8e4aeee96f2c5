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
// Passes, shaped like a GPU count / scan / emit: (1) the policy labels unobserved space, fills
// enclosed voids and flags, per 8^3 voxel block, whether the filled field has inside and
// outside values; only 8^3 blocks of cells whose corners can differ in sign are visited, the
// rest is skipped without reading a voxel. (2) Count, per active block in parallel: gather the
// block's 9^3 corner samples, find the cells with surface from per-row inside bit masks (four
// row masks decide a row of 8 cells), classify only those (configuration, face decisions over
// the table's list of ambiguous faces, case), and count vertices and triangles; the block keeps the first vertex of each cell on its low faces,
// which is all that cells of other blocks refer to. (3) Scan: exclusive prefix sums over the
// active blocks in block order give each block's first vertex and triangle. (4) Emit, per
// active block in parallel: gather again (11^3 with the gradient layer when normals are
// wanted, else 9^3) and write vertices and triangles straight
// into the mesh; a vertex owned by a cell of a following block is found from that block's first
// vertex and low-face table. Output order is block order, then cell order, then table order:
// the same bytes for any number of threads. (5) Small components are dropped (components.cpp)
// and the statistics are summed in triangle order.
#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <sys/mman.h>

#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "extract/components.hpp"
#include "extract/extract_cpu.hpp"
#include "extract/field_policy.hpp"
#include "extract/mc_math.hpp"
#include "extract/mc_tables.hpp"
#include "scanforge/error.hpp"

namespace scanforge {
namespace {

using namespace extract_detail;

constexpr int kCB = 8;                   // cells per block side
constexpr int kCells = kCB * kCB * kCB;  // cells per block
constexpr int kG = kCB + 3;              // gathered samples per side: padded 8b-1 .. 8b+9
constexpr int kGS = kG * kG * kG;
constexpr int kFaceCells = kCells - (kCB - 1) * (kCB - 1) * (kCB - 1);  // cells on the low faces

// Vertex flags (internal, for the statistics).
constexpr std::uint8_t kFlagUnobserved = 1;  // the edge has an unobserved end
constexpr int kFlagBoxShift = 1;             // bits 1..3: box face + 1 of a padding edge
constexpr std::uint8_t kFlagBoxMask = 7 << kFlagBoxShift;
constexpr std::uint8_t kFlagNoGradient = 1 << 4;  // normal must come from the triangles

/// v.resize(n), asking the kernel for transparent huge pages first when the array is large:
/// the output arrays are written once right after allocation, and on a virtual machine one
/// page fault per 4 KiB page was a measurable share of the extraction (perf: ~5%).
template <class T>
void resize_fresh(std::vector<T>& v, std::size_t n) {
  v.reserve(n);
#ifdef MADV_HUGEPAGE
  constexpr std::uintptr_t kHuge = std::uintptr_t(2) << 20;
  const std::size_t bytes = n * sizeof(T);
  if (bytes >= 2 * kHuge) {
    const auto begin = reinterpret_cast<std::uintptr_t>(v.data());
    const std::uintptr_t a = (begin + kHuge - 1) & ~(kHuge - 1), e = (begin + bytes) & ~(kHuge - 1);
    if (e > a) (void)madvise(reinterpret_cast<void*>(a), e - a, MADV_HUGEPAGE);  // advice only
  }
#endif
  v.resize(n);
}

/// Index of a cell with some local coordinate 0 among the block's low-face cells.
inline int face_cell_index(int lx, int ly, int lz) {
  if (lz == 0) return lx + kCB * ly;
  if (ly == 0) return kCB * kCB + lx + kCB * (lz - 1);
  return kCB * kCB + kCB * (kCB - 1) + (ly - 1) + (kCB - 1) * (lz - 1);
}

/// What the count pass keeps per active block.
struct BlockCount {
  int bx = 0, by = 0, bz = 0;
  std::uint32_t vertices = 0, triangles = 0;
  std::size_t cells = 0, ambiguous = 0;
  std::uint16_t face_vertex[kFaceCells];  // first block-local vertex of each low-face cell
  std::uint8_t face_mask[kFaceCells];     // its owned crossed edges (bit = axis)
  /// Cells with surface, in cell order: cell index | configuration << 9 | face bits << 17.
  std::vector<std::uint32_t> surface_cells;
};

/// Gathered samples and the per-cell tables of one block.
struct BlockScratch {
  float val[kGS];
  std::uint8_t unobs[kGS];
  std::uint16_t cell_vertex[kCells];  // first block-local vertex of each cell
  std::uint8_t cell_mask[kCells];     // owned crossed edges
  int b0[3];     // padded coordinate of the block's cell 0 corner
  int ncell[3];  // cells of the block inside the grid
};

struct Context {
  const FilledField& field;
  const VolumeGeometry& geom;
  const mc::Tables& tables;
  bool normals;
};

inline int corner_offset(int c) { return (c & 1) + ((c >> 1) & 1) * kG + ((c >> 2) & 1) * kG * kG; }
constexpr int kStride[3] = {1, kG, kG * kG};

/// Gathers the block's samples: sample l per axis is padded voxel b0 - 1 + l, i.e. voxel
/// b0 - 2 + l. The cells' corners are samples 1..9; the outer layers (0 and 10) are read only
/// for the gradients (`with_gradient_layer`) and are left unset otherwise.
void gather_block(const Context& ctx, int bx, int by, int bz, BlockScratch& s, bool with_gradient_layer) {
  const int n[3] = {ctx.field.nx(), ctx.field.ny(), ctx.field.nz()};
  s.b0[0] = bx * kCB;
  s.b0[1] = by * kCB;
  s.b0[2] = bz * kCB;
  for (int a = 0; a < 3; ++a) s.ncell[a] = std::min(kCB, n[a] + 1 - s.b0[a]);
  if (with_gradient_layer) {
    ctx.field.gather_box(s.b0[0] - 2, s.b0[1] - 2, s.b0[2] - 2, kG, kG, kG, s.val, s.unobs);
  } else {
    const int o = 1 + kG + kG * kG;
    ctx.field.gather_box(s.b0[0] - 1, s.b0[1] - 1, s.b0[2] - 1, kCB + 1, kCB + 1, kCB + 1, s.val + o, s.unobs + o, kG,
                         kG * kG);
  }
}

/// Count pass for one block: classifies its cells (configuration, face decisions) and counts
/// vertices (owned edges, then centres) and triangles in cell order.
void count_block(const Context& ctx, BlockCount& c, BlockScratch& s) {
  gather_block(ctx, c.bx, c.by, c.bz, s, false);
  std::uint32_t nv = 0, nt = 0;
  std::size_t ambiguous = 0;
  float v[8];
  std::fill(s.cell_vertex, s.cell_vertex + kCells, std::uint16_t(0));
  std::fill(s.cell_mask, s.cell_mask + kCells, std::uint8_t(0));
  c.surface_cells.clear();
  // Inside bits of the corner samples, one 9-bit row mask per (y, z) sample row: a cell has
  // surface iff its eight corners are neither all outside nor all inside, which four row masks
  // decide for a whole row of cells at once.
  std::uint16_t inside[kCB + 1][kCB + 1];
  for (int z = 0; z <= kCB; ++z)
    for (int y = 0; y <= kCB; ++y) {
      const float* r = s.val + (y + 1) * kG + (z + 1) * kG * kG + 1;
      unsigned m = 0;
      for (int x = 0; x <= kCB; ++x) m |= unsigned(mc::is_inside(r[x])) << x;
      inside[z][y] = std::uint16_t(m);
    }
  const unsigned row_cells = (1u << s.ncell[0]) - 1u;
  for (int lz = 0; lz < s.ncell[2]; ++lz)
    for (int ly = 0; ly < s.ncell[1]; ++ly) {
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
        s.cell_vertex[ci] = std::uint16_t(nv);
        v[0] = r00[lx];
        v[1] = r00[lx + 1];
        v[2] = r10[lx];
        v[3] = r10[lx + 1];
        v[4] = r01[lx];
        v[5] = r01[lx + 1];
        v[6] = r11[lx];
        v[7] = r11[lx + 1];
        const unsigned config = mc::cell_config(v);
        // The face decisions of mc::face_decision_bits, over the table's list of the
        // configuration's ambiguous faces (increasing index, as there) instead of all six.
        unsigned bits = 0;
        const int namb = ctx.tables.ambiguous_count[config];
        for (int i = 0; i < namb; ++i) {
          const int f = ctx.tables.ambiguous_faces[config][i];
          const bool joined = mc::face_inside_connected(v[mc::face_corner(f, 0)], v[mc::face_corner(f, 1)],
                                                        v[mc::face_corner(f, 2)], v[mc::face_corner(f, 3)]);
          bits |= unsigned(joined) << i;
          ambiguous += mc::face_side(f) == 0 ? 1u : 0u;
        }
        const mc::Case& cs = ctx.tables.cases[ctx.tables.case_base[config] + bits];
        const unsigned mask = mc::owned_edge_mask(config);
        s.cell_mask[ci] = std::uint8_t(mask);
        nv += mc::popcount3(mask) + cs.centre_count;
        nt += cs.triangle_count;
        c.surface_cells.push_back(std::uint32_t(ci) | (config << 9) | (bits << 17));
      }
    }
  c.vertices = nv;
  c.triangles = nt;
  c.ambiguous = ambiguous;
  c.cells = std::size_t(s.ncell[0]) * s.ncell[1] * s.ncell[2];
  for (int lz = 0; lz < kCB; ++lz)
    for (int ly = 0; ly < kCB; ++ly)
      for (int lx = 0; lx < kCB; ++lx) {
        if (lx && ly && lz) continue;
        const int fc = face_cell_index(lx, ly, lz);
        const int ci = lx + kCB * (ly + kCB * lz);
        c.face_vertex[fc] = s.cell_vertex[ci];
        c.face_mask[fc] = s.cell_mask[ci];
      }
}

struct Vertex {
  double p[3];
  double g[3];  // interpolated gradient (not normalised)
  std::uint8_t flags;
};

/// The vertex on edge e of cell (lx, ly, lz): a function of the edge's two samples (and their
/// neighbours for the gradient) only, so every cell computes the same bits.
void edge_vertex(const Context& ctx, const BlockScratch& s, int e, int lx, int ly, int lz, Vertex& out) {
  const int n[3] = {ctx.field.nx(), ctx.field.ny(), ctx.field.nz()};
  const int c0 = mc::edge_corner0(e), a = mc::edge_axis(e);
  const int P[3] = {s.b0[0] + lx + (c0 & 1), s.b0[1] + ly + ((c0 >> 1) & 1), s.b0[2] + lz + ((c0 >> 2) & 1)};
  const int i0 = (lx + 1) + kG * ((ly + 1) + kG * (lz + 1)) + corner_offset(c0);
  const int i1 = i0 + kStride[a];
  int box_face = -1;
  if (P[a] == 0)
    box_face = 2 * a;
  else if (P[a] == n[a])
    box_face = 2 * a + 1;
  const double t = box_face >= 0 ? 0.5 : mc::edge_crossing_t(s.val[i0], s.val[i1]);
  const double h = ctx.geom.voxel_size_m;
  const double origin[3] = {ctx.geom.origin_m.x, ctx.geom.origin_m.y, ctx.geom.origin_m.z};
  for (int k = 0; k < 3; ++k) out.p[k] = origin[k] + h * (double(P[k] - 1) + (k == a ? t : 0.0));
  out.flags = std::uint8_t(((s.unobs[i0] | s.unobs[i1]) ? kFlagUnobserved : 0) | ((box_face + 1) << kFlagBoxShift));
  if (ctx.normals) {
    for (int k = 0; k < 3; ++k) {
      const double g0 = 0.5 * (double(s.val[i0 + kStride[k]]) - double(s.val[i0 - kStride[k]]));
      const double g1 = 0.5 * (double(s.val[i1 + kStride[k]]) - double(s.val[i1 - kStride[k]]));
      out.g[k] = (1.0 - t) * g0 + t * g1;
    }
  }
}

struct Output {
  Mesh& mesh;
  std::vector<std::uint8_t>& flags;
  const std::vector<BlockCount>& counts;
  const std::vector<std::uint64_t>& vbase;
  const std::vector<std::uint64_t>& tbase;
  const std::vector<std::int32_t>& active_rank;
  int ncb[3];
};

/// Emit pass for active block `rank`: writes its vertices and triangles into the mesh.
void emit_block(const Context& ctx, const Output& out, std::size_t rank, BlockScratch& s) {
  const BlockCount& bc = out.counts[rank];
  gather_block(ctx, bc.bx, bc.by, bc.bz, s, ctx.normals);
  // Per-cell vertex offsets and owned-edge masks, rebuilt from the surface cells.
  std::fill(s.cell_vertex, s.cell_vertex + kCells, std::uint16_t(0));
  std::fill(s.cell_mask, s.cell_mask + kCells, std::uint8_t(0));
  std::uint32_t nv = 0;
  for (std::uint32_t packed : bc.surface_cells) {
    const int ci = int(packed & 511u);
    const unsigned config = (packed >> 9) & 255u, bits = packed >> 17;
    const unsigned mask = mc::owned_edge_mask(config);
    s.cell_vertex[ci] = std::uint16_t(nv);
    s.cell_mask[ci] = std::uint8_t(mask);
    nv += mc::popcount3(mask) + ctx.tables.cases[ctx.tables.case_base[config] + bits].centre_count;
  }
  std::uint64_t v_next = out.vbase[rank];
  std::uint64_t t_next = out.tbase[rank];
  const std::uint32_t vb = std::uint32_t(out.vbase[rank]);
  Vec3f* pos = out.mesh.positions.data();
  Vec3f* nrm = ctx.normals ? out.mesh.normals.data() : nullptr;
  auto push_vertex = [&](const double p[3], const double g[3], std::uint8_t flags) {
    pos[v_next] = Vec3f{float(p[0]), float(p[1]), float(p[2])};
    if (nrm) {
      const double len = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
      if (len > 0.0 && std::isfinite(len)) {
        nrm[v_next] = Vec3f{float(g[0] / len), float(g[1] / len), float(g[2] / len)};
      } else {
        nrm[v_next] = Vec3f{0, 0, 0};
        flags |= kFlagNoGradient;
      }
    }
    out.flags[v_next] = flags;
    ++v_next;
  };
  for (std::uint32_t packed : bc.surface_cells) {
        const int ci = int(packed & 511u);
        const int lx = ci & 7, ly = (ci >> 3) & 7, lz = ci >> 6;
        const unsigned config = (packed >> 9) & 255u, bits = packed >> 17;
        const mc::Case& cs = ctx.tables.cases[ctx.tables.case_base[config] + bits];
        const unsigned mask = s.cell_mask[ci];
        Vertex vx{};
        for (int a = 0; a < 3; ++a) {
          if (!((mask >> a) & 1u)) continue;
          edge_vertex(ctx, s, a * 4, lx, ly, lz, vx);
          push_vertex(vx.p, vx.g, vx.flags);
        }
        for (int k = 0; k < cs.centre_count; ++k) {
          double p[3] = {0, 0, 0}, g[3] = {0, 0, 0};
          std::uint8_t flags = 0;
          for (int i = 0; i < cs.centre_size[k]; ++i) {
            edge_vertex(ctx, s, cs.centre_edges[k][i], lx, ly, lz, vx);
            for (int j = 0; j < 3; ++j) {
              p[j] += vx.p[j];
              g[j] += vx.g[j];
            }
            flags |= vx.flags & kFlagUnobserved;
          }
          for (int j = 0; j < 3; ++j) p[j] /= double(cs.centre_size[k]);
          push_vertex(p, g, flags);
        }
        const std::uint32_t own = vb + s.cell_vertex[ci];
        for (int t = 0; t < cs.triangle_count; ++t) {
          auto& tri = out.mesh.triangles[t_next++];
          for (int j = 0; j < 3; ++j) {
            const int code = cs.triangles[t][j];
            if (code >= mc::kCentreCode) {
              tri[j] = own + mc::popcount3(mask) + std::uint32_t(code - mc::kCentreCode);
              continue;
            }
            const int c0 = mc::edge_corner0(code), a = mc::edge_axis(code);
            int o[3] = {lx + (c0 & 1), ly + ((c0 >> 1) & 1), lz + ((c0 >> 2) & 1)};
            if (o[0] < kCB && o[1] < kCB && o[2] < kCB) {
              const int oc = o[0] + kCB * (o[1] + kCB * o[2]);
              tri[j] = vb + s.cell_vertex[oc] + mc::owned_slot(s.cell_mask[oc], a);
              continue;
            }
            // Owned by a cell on a low face of a following block.
            int nb[3] = {bc.bx, bc.by, bc.bz};
            for (int k = 0; k < 3; ++k)
              if (o[k] >= kCB) {
                o[k] -= kCB;
                ++nb[k];
              }
            std::int32_t r = -1;
            if (nb[0] < out.ncb[0] && nb[1] < out.ncb[1] && nb[2] < out.ncb[2])
              r = out.active_rank[std::size_t(nb[0]) + std::size_t(out.ncb[0]) * (nb[1] + std::size_t(out.ncb[1]) * nb[2])];
            const int fc = face_cell_index(o[0], o[1], o[2]);
            if (r < 0 || !((out.counts[r].face_mask[fc] >> a) & 1u))
              throw Error(ErrorKind::internal, "extract: a triangle refers to a vertex no cell created (bug)");
            tri[j] = std::uint32_t(out.vbase[r]) + out.counts[r].face_vertex[fc] +
                     mc::owned_slot(out.counts[r].face_mask[fc], a);
          }
        }
      }
  if (v_next != out.vbase[rank + 1] || t_next != out.tbase[rank + 1])
    throw Error(ErrorKind::internal, "extract: the emit pass disagrees with the count pass (bug)");
}

}  // namespace

ExtractResult extract_surface_cpu(const TsdfVolume& volume, const ExtractParams& params) {
  const VolumeGeometry& g = volume.geometry();
  if (g.nx <= 0 || g.ny <= 0 || g.nz <= 0 || volume.size() != g.voxel_count())
    throw Error(ErrorKind::invalid_input,
                "extract: the volume is empty or its voxel array does not match its geometry");
  if (!(g.voxel_size_m > 0) || !std::isfinite(g.voxel_size_m) || !std::isfinite(g.origin_m.x) ||
      !std::isfinite(g.origin_m.y) || !std::isfinite(g.origin_m.z))
    throw Error(ErrorKind::invalid_input, "extract: the volume's origin or voxel size is not a finite number");
  if (std::isnan(params.min_weight))
    throw Error(ErrorKind::invalid_input, "extract: min_weight is not a number");
  if (std::isnan(params.min_component_fraction))
    throw Error(ErrorKind::invalid_input, "extract: min_component_fraction is not a number");

  const mc::Tables& tables = mc::tables();
  const FilledField field(volume, params.min_weight);
  if (!field.any_inside())
    throw Error(ErrorKind::no_surface,
                "no surface found: every voxel is outside (observed tsdf >= 0, unobserved space "
                "voted outside); check that frames were integrated into this volume and min_weight");
  if (!field.any_outside())
    throw Error(ErrorKind::no_surface,
                "no surface found: every voxel is inside (observed tsdf < 0, unobserved space "
                "voted inside); the volume box may lie within the object");

  // Active cell blocks: the voxel blocks under their corners (and the padding) hold both signs.
  const int n[3] = {g.nx, g.ny, g.nz};
  int ncb[3];
  for (int a = 0; a < 3; ++a) ncb[a] = (n[a] + 1 + kCB - 1) / kCB;
  std::vector<std::int32_t> active_rank(std::size_t(ncb[0]) * ncb[1] * ncb[2], -1);
  std::vector<BlockCount> counts;
  {
    std::vector<int> lo[3], hi[3];
    std::vector<char> pad[3];
    for (int a = 0; a < 3; ++a) {
      for (int b = 0; b < ncb[a]; ++b) {
        const int r0 = kCB * b - 1, r1 = kCB * b + kCB - 1;  // voxel range of the corners
        pad[a].push_back(r0 < 0 || r1 > n[a] - 1);
        lo[a].push_back(std::max(0, r0) / kBlockSide);
        hi[a].push_back(std::min(n[a] - 1, r1) / kBlockSide);
      }
    }
    std::int32_t count = 0;
    for (int bz = 0; bz < ncb[2]; ++bz)
      for (int by = 0; by < ncb[1]; ++by)
        for (int bx = 0; bx < ncb[0]; ++bx) {
          bool in = false, outv = pad[0][bx] || pad[1][by] || pad[2][bz];
          for (int k = lo[2][bz]; k <= hi[2][bz]; ++k)
            for (int j = lo[1][by]; j <= hi[1][by]; ++j)
              for (int i = lo[0][bx]; i <= hi[0][bx]; ++i) {
                const VoxelBlock& B = field.block(i, j, k);
                in = in || B.has_inside;
                outv = outv || B.has_outside;
              }
          if (in && outv)
            active_rank[std::size_t(bx) + std::size_t(ncb[0]) * (by + std::size_t(ncb[1]) * bz)] = count++;
        }
    counts.resize(std::size_t(count));
    for (int bz = 0; bz < ncb[2]; ++bz)
      for (int by = 0; by < ncb[1]; ++by)
        for (int bx = 0; bx < ncb[0]; ++bx) {
          const std::int32_t r = active_rank[std::size_t(bx) + std::size_t(ncb[0]) * (by + std::size_t(ncb[1]) * bz)];
          if (r < 0) continue;
          counts[r].bx = bx;
          counts[r].by = by;
          counts[r].bz = bz;
        }
  }
  // Count.
  const Context ctx{field, g, tables, params.compute_normals};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, counts.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
    BlockScratch s;
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      count_block(ctx, counts[i], s);
    }
  });
  // Scan.
  std::vector<std::uint64_t> vbase(counts.size() + 1, 0), tbase(counts.size() + 1, 0);
  ExtractStats stats;
  for (std::size_t i = 0; i < counts.size(); ++i) {
    vbase[i + 1] = vbase[i] + counts[i].vertices;
    tbase[i + 1] = tbase[i] + counts[i].triangles;
    stats.cells_visited += counts[i].cells;
    stats.ambiguous_faces += counts[i].ambiguous;
  }
  if (vbase.back() >= std::numeric_limits<std::uint32_t>::max() ||
      tbase.back() >= std::numeric_limits<std::uint32_t>::max())
    throw Error(ErrorKind::limit_exceeded,
                "extract: the surface has more than 2^32 vertices or triangles; use a larger voxel size");
  // Emit.
  ExtractResult result;
  Mesh& mesh = result.mesh;
  resize_fresh(mesh.positions, vbase.back());
  if (params.compute_normals) resize_fresh(mesh.normals, vbase.back());
  resize_fresh(mesh.triangles, tbase.back());
  std::vector<std::uint8_t> vflags;
  resize_fresh(vflags, vbase.back());
  const Output out{mesh, vflags, counts, vbase, tbase, active_rank, {ncb[0], ncb[1], ncb[2]}};
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, counts.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
    BlockScratch s;
    for (std::size_t i = r.begin(); i != r.end(); ++i) emit_block(ctx, out, i, s);
  });
  counts.clear();
  counts.shrink_to_fit();

  // Normals where the field's gradient vanished: area-weighted triangle normals.
  if (params.compute_normals) {
    bool any = false;
    for (std::uint8_t f : vflags) any = any || (f & kFlagNoGradient);
    if (any) {
      std::vector<Vec3d> acc(mesh.positions.size());
      for (const auto& t : mesh.triangles) {
        const Vec3d a = to_d(mesh.positions[t[0]]), b = to_d(mesh.positions[t[1]]), c = to_d(mesh.positions[t[2]]);
        const Vec3d nrm = cross(b - a, c - a);  // twice the area, outward
        for (std::uint32_t v : t)
          if (vflags[v] & kFlagNoGradient) acc[v] = acc[v] + nrm;
      }
      for (std::size_t v = 0; v < acc.size(); ++v) {
        if (!(vflags[v] & kFlagNoGradient)) continue;
        const double len = norm(acc[v]);
        mesh.normals[v] = len > 0 ? to_f(acc[v] * (1.0 / len)) : Vec3f{0, 0, 1};
      }
    }
  }
  // Cleanup and statistics.
  const CleanupCounts cc = drop_small_components(mesh, vflags, params);
  stats.components_kept = cc.kept;
  stats.components_dropped = cc.dropped;
  stats.triangles_dropped = cc.triangles_dropped;
  stats.vertices = mesh.positions.size();
  stats.triangles = mesh.triangles.size();
  for (const auto& t : mesh.triangles) {
    const Vec3d a = to_d(mesh.positions[t[0]]), b = to_d(mesh.positions[t[1]]), c = to_d(mesh.positions[t[2]]);
    const double area = 0.5 * norm(cross(b - a, c - a));
    stats.area_m2 += area;
    const std::uint8_t f0 = vflags[t[0]], f1 = vflags[t[1]], f2 = vflags[t[2]];
    if ((f0 | f1 | f2) & kFlagUnobserved) stats.area_closed_unobserved_m2 += area;
    const int box0 = (f0 & kFlagBoxMask) >> kFlagBoxShift;
    if (box0 != 0 && box0 == ((f1 & kFlagBoxMask) >> kFlagBoxShift) && box0 == ((f2 & kFlagBoxMask) >> kFlagBoxShift)) {
      stats.area_closed_box_m2 += area;
      if (box0 - 1 == params.support_face) stats.area_base_m2 += area;
    }
  }
  result.stats = stats;
  return result;
}

}  // namespace scanforge
