#pragma once
// Per-cell Marching Cubes work, written once for the CPU extractor (marching_cubes.cpp) and the
// CUDA one (backend/cuda/cuda_extract.cu): classify a cell, compute the vertex on one of its
// edges, and emit the cell's vertices and triangles. Both backends gather the same samples of
// an 8^3 cell block into the same layout and call these functions, so they produce the same
// bits; only the loops around them differ (TBB tasks over blocks, or a CUDA block per cell
// block with one thread per cell).
//
// Sample layout of a cell block (bx, by, bz): kG^3 floats, x fastest; sample l per axis is
// padded voxel 8 b - 1 + l (voxel 8 b - 2 + l). The cells' corners are samples 1..9; the outer
// layers 0 and 10 are read only for the gradients (normals).
#include <cfloat>
#include <cmath>
#include <cstdint>

#include "core/hd.hpp"
#include "extract/mc_math.hpp"
#include "extract/mc_tables.hpp"

namespace scanforge::mc {

constexpr int kCB = 8;                   ///< cells per block side
constexpr int kCells = kCB * kCB * kCB;  ///< cells per block
constexpr int kG = kCB + 3;              ///< gathered samples per side
constexpr int kGS = kG * kG * kG;
constexpr int kStrideY = kG, kStrideZ = kG * kG;

// Vertex flags (internal, for the statistics).
constexpr std::uint8_t kFlagUnobserved = 1;  ///< the edge has an unobserved end
constexpr int kFlagBoxShift = 1;             ///< bits 1..3: box face + 1 of a padding edge
constexpr std::uint8_t kFlagBoxMask = 7 << kFlagBoxShift;
constexpr std::uint8_t kFlagNoGradient = 1 << 4;  ///< normal must come from the triangles
/// An end of the edge holds a clamped value (+-1): every observation put that voxel at least a
/// truncation distance (several voxels) from the measured surface, so a crossing one voxel away
/// is not where a depth put it (the occupied band, the policy or the box meeting free space).
constexpr std::uint8_t kFlagUnmeasured = 1 << 5;

/// Sample index of corner c of the cell (lx, ly, lz).
SF_HD constexpr int corner_sample(int lx, int ly, int lz, int c) {
  return (lx + 1 + (c & 1)) + kStrideY * (ly + 1 + ((c >> 1) & 1)) + kStrideZ * (lz + 1 + ((c >> 2) & 1));
}
SF_HD constexpr int axis_stride(int a) { return a == 0 ? 1 : (a == 1 ? kStrideY : kStrideZ); }

/// The eight corner values of a cell, in corner order.
SF_HD void cell_corners(const float* val, int lx, int ly, int lz, float v[8]) {
  for (int c = 0; c < 8; ++c) v[c] = val[corner_sample(lx, ly, lz, c)];
}

/// What a cell's classification decides.
struct CellClass {
  unsigned config = 0;  ///< sign configuration
  unsigned bits = 0;    ///< face decisions over the configuration's ambiguous faces
  int case_index = 0;   ///< into Tables::cases
  unsigned mask = 0;    ///< owned crossed edges (bit = axis)
  int vertices = 0;     ///< owned edge vertices + centre vertices
  int triangles = 0;
  int ambiguous_low = 0;  ///< ambiguous faces on the cell's -x, -y, -z sides
};

/// Classifies a cell from its corner values: the face decisions of mc::face_decision_bits over
/// the table's list of the configuration's ambiguous faces (increasing index, as there).
SF_HD CellClass classify_cell(const Tables& T, const float v[8]) {
  CellClass c;
  c.config = cell_config(v);
  const int namb = T.ambiguous_count[c.config];
  for (int i = 0; i < namb; ++i) {
    const int f = T.ambiguous_faces[c.config][i];
    const bool joined =
        face_inside_connected(v[face_corner(f, 0)], v[face_corner(f, 1)], v[face_corner(f, 2)], v[face_corner(f, 3)]);
    c.bits |= unsigned(joined) << i;
    c.ambiguous_low += face_side(f) == 0 ? 1 : 0;
  }
  c.case_index = T.case_base[c.config] + int(c.bits);
  const Case& cs = T.cases[c.case_index];
  c.mask = owned_edge_mask(c.config);
  c.vertices = int(popcount3(c.mask)) + cs.centre_count;
  c.triangles = cs.triangle_count;
  return c;
}

/// Where a cell block sits: its samples and the grid.
struct BlockFrame {
  const float* val;            ///< kGS samples
  const std::uint8_t* unobs;   ///< kGS flags: 1 = unobserved
  int b0[3];                   ///< padded coordinate of the block's cell 0 corner (8 b)
  int n[3];                    ///< volume size in voxels
  double origin[3];            ///< metres
  double h;                    ///< voxel size, metres
  bool normals;
};

struct EdgeVertex {
  double p[3] = {0, 0, 0};
  double g[3] = {0, 0, 0};  ///< interpolated gradient (not normalised)
  std::uint8_t flags = 0;
};

/// The vertex on edge e of cell (lx, ly, lz): a function of the edge's two samples (and their
/// neighbours for the gradient) only, so every cell computes the same bits.
SF_HD void edge_vertex(const BlockFrame& s, int e, int lx, int ly, int lz, EdgeVertex& out) {
  const int c0 = edge_corner0(e), a = edge_axis(e);
  const int P[3] = {s.b0[0] + lx + (c0 & 1), s.b0[1] + ly + ((c0 >> 1) & 1), s.b0[2] + lz + ((c0 >> 2) & 1)};
  const int i0 = corner_sample(lx, ly, lz, c0);
  const int i1 = i0 + axis_stride(a);
  int box_face = -1;
  if (P[a] == 0)
    box_face = 2 * a;
  else if (P[a] == s.n[a])
    box_face = 2 * a + 1;
  const double t = box_face >= 0 ? 0.5 : edge_crossing_t(s.val[i0], s.val[i1]);
  for (int k = 0; k < 3; ++k) out.p[k] = s.origin[k] + s.h * (double(P[k] - 1) + (k == a ? t : 0.0));
  const float v0 = s.val[i0], v1 = s.val[i1];
  const bool unmeasured = v0 <= -1.0f || v0 >= 1.0f || v1 <= -1.0f || v1 >= 1.0f;
  out.flags = std::uint8_t(((s.unobs[i0] | s.unobs[i1]) ? kFlagUnobserved : 0) | (unmeasured ? kFlagUnmeasured : 0) |
                           ((box_face + 1) << kFlagBoxShift));
  if (s.normals) {
    for (int k = 0; k < 3; ++k) {
      const int d = axis_stride(k);
      const double g0 = 0.5 * (double(s.val[i0 + d]) - double(s.val[i0 - d]));
      const double g1 = 0.5 * (double(s.val[i1 + d]) - double(s.val[i1 - d]));
      out.g[k] = (1.0 - t) * g0 + t * g1;
    }
  }
}

/// Where a cell's output goes: vertex i at pos[3 i ..], nrm[3 i ..] (when normals), flags[i];
/// triangle j at tris[3 j ..].
struct MeshOut {
  float* pos;
  float* nrm;
  std::uint8_t* flags;
  std::uint32_t* tris;
};

SF_HD double hd_sqrt(double x) {
#ifdef __CUDA_ARCH__
  return ::sqrt(x);
#else
  return std::sqrt(x);
#endif
}

SF_HD void store_vertex(const MeshOut& out, std::uint64_t v, const double p[3], const double g[3], std::uint8_t flags,
                        bool normals) {
  for (int k = 0; k < 3; ++k) out.pos[3 * v + k] = float(p[k]);
  if (normals) {
    const double len = hd_sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
    if (len > 0.0 && len <= DBL_MAX) {
      for (int k = 0; k < 3; ++k) out.nrm[3 * v + k] = float(g[k] / len);
    } else {
      for (int k = 0; k < 3; ++k) out.nrm[3 * v + k] = 0.0f;
      flags |= kFlagNoGradient;
    }
  }
  out.flags[v] = flags;
}

/// Emits cell (lx, ly, lz) of class `cc`: its owned edge vertices (x, y, z order) and centre
/// vertices from index `vbase` on, its triangles from index `tbase` on. `resolve(o, axis)`
/// gives the index of the vertex owned on `axis` by the cell at block-local coordinates o
/// (each 0..8; 8 means the next block), or UINT32_MAX when no cell created it. Returns false
/// when a triangle refers to such a missing vertex (a bug).
template <class Resolve>
SF_HD bool emit_cell(const Tables& T, const BlockFrame& s, int lx, int ly, int lz, const CellClass& cc,
                     std::uint32_t vbase, std::uint64_t tbase, const MeshOut& out, const Resolve& resolve) {
  const Case& cs = T.cases[cc.case_index];
  std::uint64_t v = vbase;
  EdgeVertex vx;
  for (int a = 0; a < 3; ++a) {
    if (!((cc.mask >> a) & 1u)) continue;
    edge_vertex(s, a * 4, lx, ly, lz, vx);
    store_vertex(out, v++, vx.p, vx.g, vx.flags, s.normals);
  }
  for (int k = 0; k < cs.centre_count; ++k) {
    double p[3] = {0, 0, 0}, g[3] = {0, 0, 0};
    std::uint8_t flags = 0;
    for (int i = 0; i < cs.centre_size[k]; ++i) {
      edge_vertex(s, cs.centre_edges[k][i], lx, ly, lz, vx);
      for (int j = 0; j < 3; ++j) {
        p[j] += vx.p[j];
        g[j] += vx.g[j];
      }
      flags |= vx.flags & (kFlagUnobserved | kFlagUnmeasured);
    }
    for (int j = 0; j < 3; ++j) p[j] /= double(cs.centre_size[k]);
    store_vertex(out, v++, p, g, flags, s.normals);
  }
  const std::uint32_t centre0 = vbase + popcount3(cc.mask);
  bool ok = true;
  for (int t = 0; t < cs.triangle_count; ++t) {
    std::uint32_t* tri = out.tris + 3 * (tbase + std::uint64_t(t));
    for (int j = 0; j < 3; ++j) {
      const int code = cs.triangles[t][j];
      if (code >= kCentreCode) {
        tri[j] = centre0 + std::uint32_t(code - kCentreCode);
        continue;
      }
      const int c0 = edge_corner0(code);
      const int o[3] = {lx + (c0 & 1), ly + ((c0 >> 1) & 1), lz + ((c0 >> 2) & 1)};
      const std::uint32_t r = resolve(o, edge_axis(code));
      ok = ok && r != 0xFFFFFFFFu;
      tri[j] = r;
    }
  }
  return ok;
}

}  // namespace scanforge::mc
