// Generation of the Marching Cubes case tables.
//
// The classic 256-entry tables are typed-in data whose ambiguous cases are resolved
// inconsistently between neighbouring cells, which is where holes and non-manifold edges in
// MC meshes come from. Here the tables are derived from one rule that guarantees consistency:
// the surface inside a cell is bounded by the contour drawn on the cell's six faces, and that
// contour depends only on each face's own four corners (and its asymptotic decision), so the
// neighbour across a face draws the same segments, traversed in the opposite direction.
//
// For each configuration and each resolution of its ambiguous faces:
//  1. every face contributes 0, 1 or 2 segments joining its crossed edges (2 on an ambiguous
//     face: they cut off the two corners of the class that is not connected across it);
//  2. each segment is directed: at a crossed edge whose inside -> outside direction is d, on a
//     face with outward normal n, the segment leaves the edge along d x n (it ends at the edge
//     when d x n points out of the face). This orients every loop so that its triangles face
//     from inside to outside, and makes each crossed edge the start of a segment on one of its
//     two faces and the end on the other (the two faces' normals are swapped in the triple
//     product), so segments chain into closed loops;
//  3. each loop is triangulated by dynamic programming over the polygon (minimum total
//     diagonal length, lengths between edge midpoints) where a diagonal between two vertices
//     lying on edges of a common cube face is forbidden: the neighbour across that face could
//     use the same vertex pair, and the mesh edge would then belong to four triangles. A
//     diagonal between vertices sharing no face exists in no other cell. When no allowed
//     triangulation exists the loop is fanned around one extra centre vertex.
// Every case is then checked: each crossed edge is in exactly one loop, and every triangle
// edge is either interior to the case (used twice, in opposite directions) or a face segment
// (used once). Any failure is a generator bug and raises Error(internal) on first use.
#include "extract/mc_tables.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "scanforge/error.hpp"

namespace scanforge::mc {
namespace {

[[noreturn]] void fail(const std::string& what, unsigned config, unsigned bits) {
  throw Error(ErrorKind::internal, "marching cubes table generation: " + what + " (configuration " +
                                       std::to_string(config) + ", face bits " + std::to_string(bits) +
                                       ")");
}

int levi_civita(int i, int j, int k) {
  if (i == j || j == k || i == k) return 0;
  return ((i == 0 && j == 1) || (i == 1 && j == 2) || (i == 2 && j == 0)) ? 1 : -1;
}

/// True when crossed edge e is the start (not the end) of its segment on face f.
bool segment_starts_at(unsigned config, int e, int f) {
  const int a = edge_axis(e), fa = face_axis(f);
  const int w = 3 - a - fa;
  const int d_sign = ((config >> edge_corner0(e)) & 1u) ? 1 : -1;  // inside -> outside along a
  const int n_sign = face_side(f) ? 1 : -1;
  const int to_centre = corner_bit(edge_corner0(e), w) == 0 ? 1 : -1;  // in-face, towards centre
  return d_sign * n_sign * levi_civita(a, fa, w) * to_centre > 0;
}

bool edges_share_face(int e0, int e1) {
  const int a0 = edge_face0(e0), b0 = edge_face1(e0), a1 = edge_face0(e1), b1 = edge_face1(e1);
  return a0 == a1 || a0 == b1 || b0 == a1 || b0 == b1;
}

std::array<double, 3> edge_midpoint(int e) {
  const int c = edge_corner0(e), a = edge_axis(e);
  std::array<double, 3> p{double(c & 1), double((c >> 1) & 1), double((c >> 2) & 1)};
  p[a] += 0.5;
  return p;
}

double distance(const std::array<double, 3>& p, const std::array<double, 3>& q) {
  return std::sqrt((p[0] - q[0]) * (p[0] - q[0]) + (p[1] - q[1]) * (p[1] - q[1]) +
                   (p[2] - q[2]) * (p[2] - q[2]));
}

/// Minimum-length triangulation of a loop avoiding forbidden diagonals. Appends triangles
/// (loop-order preserving) to `out` and returns true, or returns false when every
/// triangulation uses a forbidden diagonal.
bool triangulate_loop(const std::vector<int>& loop, std::vector<std::array<int, 3>>& out) {
  const int n = int(loop.size());
  constexpr double kInf = 1e30;
  auto weight = [&](int i, int j) {
    if (j == i + 1 || (i == 0 && j == n - 1)) return 0.0;
    if (edges_share_face(loop[i], loop[j])) return kInf;
    return distance(edge_midpoint(loop[i]), edge_midpoint(loop[j]));
  };
  std::vector<double> cost(n * n, 0.0);
  std::vector<int> split(n * n, -1);
  for (int len = 2; len < n; ++len) {
    for (int i = 0; i + len < n; ++i) {
      const int j = i + len;
      double best = kInf;
      int best_k = -1;
      for (int k = i + 1; k < j; ++k) {
        const double wik = k - i >= 2 ? weight(i, k) : 0.0;
        const double wkj = j - k >= 2 ? weight(k, j) : 0.0;
        if (wik >= kInf || wkj >= kInf || cost[i * n + k] >= kInf || cost[k * n + j] >= kInf) continue;
        const double c = cost[i * n + k] + cost[k * n + j] + wik + wkj;
        if (c < best) {
          best = c;
          best_k = k;
        }
      }
      cost[i * n + j] = best;
      split[i * n + j] = best_k;
    }
  }
  if (cost[0 * n + (n - 1)] >= kInf) return false;
  // Emit triangles (i, k, j) by walking the split table.
  std::vector<std::array<int, 2>> stack{{0, n - 1}};
  while (!stack.empty()) {
    auto [i, j] = stack.back();
    stack.pop_back();
    if (j - i < 2) continue;
    const int k = split[i * n + j];
    out.push_back({loop[i], loop[k], loop[j]});
    stack.push_back({k, j});
    stack.push_back({i, k});
  }
  return true;
}

void build_case(unsigned config, unsigned bits, Tables& t, Case& out) {
  // 1-2. Directed face segments: next[e] = the edge the contour goes to from e.
  int next[12], prev[12];
  std::fill(next, next + 12, -1);
  std::fill(prev, prev + 12, -1);
  std::vector<std::array<int, 2>> segments;
  int amb_index = 0;
  auto add_segment = [&](int e0, int e1, int f) {
    const bool s0 = segment_starts_at(config, e0, f), s1 = segment_starts_at(config, e1, f);
    if (s0 == s1) fail("a face segment has two starts or two ends", config, bits);
    const int from = s0 ? e0 : e1, to = s0 ? e1 : e0;
    if (next[from] != -1 || prev[to] != -1) fail("an edge starts or ends two segments", config, bits);
    next[from] = to;
    prev[to] = from;
    segments.push_back({from, to});
  };
  for (int f = 0; f < 6; ++f) {
    int fe[4];
    bool crossed[4];
    int ncrossed = 0;
    for (int q = 0; q < 4; ++q) {
      fe[q] = edge_between(face_corner(f, q), face_corner(f, (q + 1) & 3));
      crossed[q] = edge_crossed(config, fe[q]);
      ncrossed += crossed[q];
    }
    if (ncrossed == 0) continue;
    if (ncrossed == 2) {
      int a = -1, b = -1;
      for (int q = 0; q < 4; ++q)
        if (crossed[q]) (a < 0 ? a : b) = fe[q];
      add_segment(a, b, f);
    } else if (ncrossed == 4) {
      if (!face_ambiguous(config, f)) fail("four crossed edges on a non-ambiguous face", config, bits);
      const bool joined = (bits >> amb_index) & 1u;
      ++amb_index;
      // Corner q lies between face edges q-1 and q. Cut off the corners of the class that is
      // not connected across the face: outside corners when the inside ones are joined.
      for (int q = 0; q < 4; ++q) {
        const bool inside = (config >> face_corner(f, q)) & 1u;
        if (inside != joined) add_segment(fe[(q + 3) & 3], fe[q], f);
      }
    } else {
      fail("odd number of crossed edges on a face", config, bits);
    }
  }
  for (int e = 0; e < 12; ++e)
    if (edge_crossed(config, e) != (next[e] >= 0) || edge_crossed(config, e) != (prev[e] >= 0))
      fail("a crossed edge is not on exactly one incoming and one outgoing segment", config, bits);

  // Loops, each started at its lowest edge.
  std::vector<std::vector<int>> loops;
  bool seen[12] = {};
  for (int e = 0; e < 12; ++e) {
    if (!edge_crossed(config, e) || seen[e]) continue;
    std::vector<int> loop;
    for (int x = e; !seen[x]; x = next[x]) {
      seen[x] = true;
      loop.push_back(x);
    }
    if (loop.size() < 3) fail("a loop with fewer than three vertices", config, bits);
    loops.push_back(loop);
  }

  // 3. Triangulation.
  std::vector<std::array<int, 3>> tris;
  for (const auto& loop : loops) {
    ++t.loops_total;
    t.max_loop_size = std::max(t.max_loop_size, int(loop.size()));
    if (triangulate_loop(loop, tris)) continue;
    ++t.loops_with_centre;
    const int k = out.centre_count++;
    if (k >= kMaxCentres) fail("too many centre vertices", config, bits);
    out.centre_size[k] = std::uint8_t(loop.size());
    for (std::size_t i = 0; i < loop.size(); ++i) {
      out.centre_edges[k][i] = std::uint8_t(loop[i]);
      tris.push_back({kCentreCode + k, loop[i], loop[(i + 1) % loop.size()]});
    }
  }
  if (int(tris.size()) > kMaxTriangles) fail("too many triangles", config, bits);
  t.max_triangles = std::max(t.max_triangles, int(tris.size()));
  const int nt = std::min(int(tris.size()), kMaxTriangles);
  out.triangle_count = std::uint8_t(nt);
  for (int i = 0; i < nt && i < kMaxTriangles; ++i)
    for (int j = 0; j < 3; ++j) out.triangles[i][j] = std::uint8_t(tris[std::size_t(i)][std::size_t(j)]);

  // Check: triangle edges are either used twice in opposite directions (interior) or once,
  // and then they are exactly the face segments.
  std::vector<std::array<int, 2>> directed;
  for (const auto& tr : tris)
    for (int j = 0; j < 3; ++j) directed.push_back({tr[j], tr[(j + 1) % 3]});
  std::sort(directed.begin(), directed.end());
  if (std::adjacent_find(directed.begin(), directed.end()) != directed.end())
    fail("a directed triangle edge is used twice", config, bits);
  std::vector<std::array<int, 2>> boundary;
  for (const auto& d : directed)
    if (!std::binary_search(directed.begin(), directed.end(), std::array<int, 2>{d[1], d[0]}))
      boundary.push_back(d);
  std::sort(segments.begin(), segments.end());
  if (boundary != segments) fail("the triangles' boundary is not the face contour", config, bits);
}

Tables* generate() {
  auto* t = new Tables();
  int base = 0;
  for (unsigned config = 0; config < 256; ++config) {
    int n = 0;
    for (int f = 0; f < 6; ++f)
      if (face_ambiguous(config, f)) t->ambiguous_faces[config][n++] = std::uint8_t(f);
    t->ambiguous_count[config] = std::uint8_t(n);
    t->case_base[config] = std::uint16_t(base);
    for (unsigned bits = 0; bits < (1u << n); ++bits) build_case(config, bits, *t, t->cases[base + bits]);
    base += 1 << n;
  }
  if (base != kCaseCount) fail("case count mismatch", 0, 0);
  return t;
}

}  // namespace

const Tables& tables() {
  static const Tables* t = generate();  // generated once, never freed (POD, lives to exit)
  return *t;
}

}  // namespace scanforge::mc
