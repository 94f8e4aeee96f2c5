#pragma once
// Per-cell Marching Cubes math, written once for the CPU extractor and a future CUDA kernel.
//
// Everything a cell decides about a shared element (an edge's crossing position, a face's
// topology) is computed here from values of that element only, taken in an order fixed by the
// grid and not by the cell asking. Two cells that share an edge or a face therefore reach
// bitwise the same answer, which is what makes the mesh watertight without any welding.
//
// Numbering (also used by the generated tables in mc_tables.hpp):
//  * corner c of a cell = bits (x, y, z) = (c & 1, (c >> 1) & 1, (c >> 2) & 1);
//  * edge e = axis * 4 + k, axis = e >> 2; the two other axes u < v carry the bits k & 1 (u)
//    and k >> 1 (v) of the edge's position; edge_corner0(e) is its lower-coordinate end;
//  * face f = axis * 2 + side (0: -x, 1: +x, 2: -y, 3: +y, 4: -z, 5: +z). Its four corners in
//    canonical order q = 0..3 are (u, v) = (0,0), (1,0), (1,1), (0,1), so q and q + 2 are
//    diagonal; this order depends only on the grid, so both cells sharing a face agree on it.
// Only bit arithmetic is used (no lookup arrays), so the functions work unchanged in device
// code.
#include <cstdint>

#include "core/hd.hpp"

namespace scanforge::mc {

/// Clamp of the crossing parameter: a vertex never sits closer than 1/64 voxel to a grid
/// point, so vertices on distinct edges are distinct and no triangle is degenerate.
constexpr double kEdgeTMin = 1.0 / 64.0;
constexpr double kEdgeTMax = 63.0 / 64.0;

/// Lower / upper in-plane axis of the plane perpendicular to `axis`.
SF_HD constexpr int axis_u(int axis) { return axis == 0 ? 1 : 0; }
SF_HD constexpr int axis_v(int axis) { return axis == 2 ? 1 : 2; }

SF_HD constexpr int corner_bit(int corner, int axis) { return (corner >> axis) & 1; }

SF_HD constexpr int edge_axis(int e) { return e >> 2; }
/// The end of edge e with the lower coordinate along its axis (cell-local corner index).
SF_HD constexpr int edge_corner0(int e) {
  const int a = e >> 2, k = e & 3;
  return ((k & 1) << axis_u(a)) | ((k >> 1) << axis_v(a));
}
SF_HD constexpr int edge_corner1(int e) { return edge_corner0(e) | (1 << (e >> 2)); }
/// The edge joining two corners that differ in exactly one bit.
SF_HD constexpr int edge_between(int c0, int c1) {
  const int diff = c0 ^ c1;
  const int a = diff == 1 ? 0 : (diff == 2 ? 1 : 2);
  const int lo = c0 & c1;
  return a * 4 + corner_bit(lo, axis_u(a)) + 2 * corner_bit(lo, axis_v(a));
}
/// The two faces containing edge e.
SF_HD constexpr int edge_face0(int e) {
  const int a = e >> 2;
  return axis_u(a) * 2 + (e & 1);
}
SF_HD constexpr int edge_face1(int e) {
  const int a = e >> 2;
  return axis_v(a) * 2 + ((e >> 1) & 1);
}

SF_HD constexpr int face_axis(int f) { return f >> 1; }
SF_HD constexpr int face_side(int f) { return f & 1; }
/// Corner q (0..3, canonical order) of face f.
SF_HD constexpr int face_corner(int f, int q) {
  const int a = f >> 1, s = f & 1;
  const int bu = (q == 1 || q == 2) ? 1 : 0;
  const int bv = q >= 2 ? 1 : 0;
  return (s << a) | (bu << axis_u(a)) | (bv << axis_v(a));
}

/// Sign configuration: bit c set when corner c is inside. A value is inside iff it is < 0,
/// so an exact 0 is outside (symbolic perturbation towards +).
SF_HD constexpr bool is_inside(float value) { return value < 0.0f; }
SF_HD constexpr unsigned cell_config(const float v[8]) {
  unsigned c = 0;
  for (int i = 0; i < 8; ++i) c |= unsigned(is_inside(v[i])) << i;
  return c;
}

/// True when face f of configuration `config` has diagonal corners of equal sign and the two
/// diagonals of opposite sign (the saddle case).
SF_HD constexpr bool face_ambiguous(unsigned config, int f) {
  const unsigned a = (config >> face_corner(f, 0)) & 1u, b = (config >> face_corner(f, 1)) & 1u;
  const unsigned c = (config >> face_corner(f, 2)) & 1u, d = (config >> face_corner(f, 3)) & 1u;
  return a == c && b == d && a != b;
}

/// Asymptotic decider for an ambiguous face, from its corner values in canonical order (a, c
/// one diagonal, b, d the other). The bilinear saddle value is (a c - b d) / (a + c - b - d);
/// for an ambiguous face the denominator is never 0 (it is the sum of two negative and the
/// negation of two non-negative numbers), and the saddle is < 0 exactly when the product of the
/// inside diagonal exceeds the product of the outside one. Products of floats are exact in
/// double, so the comparison is exact; equality (saddle exactly 0, outside by the zero rule)
/// separates. Returns true when the inside corners are connected across the face.
SF_HD constexpr bool face_inside_connected(float a, float b, float c, float d) {
  const double ac = double(a) * double(c);
  const double bd = double(b) * double(d);
  return is_inside(a) ? ac > bd : bd > ac;
}

/// Crossing parameter on an edge from its lower-index end (value v0) to its upper end (v1),
/// one inside and one outside: the zero of the linear interpolant, clamped to
/// [kEdgeTMin, kEdgeTMax]. Always called with the values in grid order, so every cell gets the
/// same bits. v0 - v1 is never 0 for a crossed edge.
SF_HD constexpr double edge_crossing_t(float v0, float v1) {
  const double t = double(v0) / (double(v0) - double(v1));
  return t < kEdgeTMin ? kEdgeTMin : (t > kEdgeTMax ? kEdgeTMax : t);
}

/// Whether edge e of a configuration is crossed (its ends differ in sign).
SF_HD constexpr bool edge_crossed(unsigned config, int e) {
  return ((config >> edge_corner0(e)) & 1u) != ((config >> edge_corner1(e)) & 1u);
}

/// The edges a cell owns (and creates vertices for) are the three at its corner 0: edge 0
/// (x), 4 (y) and 8 (z). Bit `axis` of the result is set when that edge is crossed.
SF_HD constexpr unsigned owned_edge_mask(unsigned config) {
  return unsigned(edge_crossed(config, 0)) | (unsigned(edge_crossed(config, 4)) << 1) |
         (unsigned(edge_crossed(config, 8)) << 2);
}

/// Slot of the owned vertex on `axis` among the owned vertices of a cell with owned-edge mask
/// `mask` (vertices are created in x, y, z order, then the cell's centre vertices).
SF_HD constexpr unsigned owned_slot(unsigned mask, int axis) {
  const unsigned below = mask & ((1u << axis) - 1u);
  return (below & 1u) + ((below >> 1) & 1u);
}
SF_HD constexpr unsigned popcount3(unsigned mask) { return (mask & 1u) + ((mask >> 1) & 1u) + ((mask >> 2) & 1u); }


/// Face-decision bits of a cell: bit i is the asymptotic decision (1 = inside connected) of the
/// i-th ambiguous face of `config`, faces taken in increasing index. `v` are the eight corner
/// values in corner order. `ambiguous_count` receives the number of ambiguous faces and
/// `min_side_ambiguous` how many of them are on the cell's -x, -y or -z side (each grid face
/// is counted by exactly one of its two cells that way).
SF_HD constexpr unsigned face_decision_bits(unsigned config, const float v[8], int& ambiguous_count,
                                  int& min_side_ambiguous) {
  unsigned bits = 0;
  int n = 0, low = 0;
  for (int f = 0; f < 6; ++f) {
    if (!face_ambiguous(config, f)) continue;
    const bool joined = face_inside_connected(v[face_corner(f, 0)], v[face_corner(f, 1)],
                                              v[face_corner(f, 2)], v[face_corner(f, 3)]);
    bits |= unsigned(joined) << n;
    ++n;
    low += face_side(f) == 0 ? 1 : 0;
  }
  ambiguous_count = n;
  min_side_ambiguous = low;
  return bits;
}

}  // namespace scanforge::mc
