// Small-component cleanup: sensor noise and floaters in free space integrate into tiny closed
// blobs. Each blob is itself a valid closed surface, so removing whole components keeps the
// guarantee; nothing is ever cut. Components are found by a union-find over vertices (the mesh
// is manifold, so sharing a vertex is sharing an edge's worth of connectivity) and numbered in
// order of their first triangle, which makes the choice deterministic.
//
// Parallel (oneTBB) without changing the result: the unions run concurrently on a lock-free
// union-find (util/atomic_union_find.hpp) whose links always point from the larger root to the
// smaller one, so when they are done every component's root is its smallest vertex, whatever
// the order of the unions.
// Numbering, sizes and the choice run over the triangles in order; the compaction keeps the
// order of what survives. The output depends only on the mesh, never on the thread count.
#include "extract/components.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <array>
#include <numeric>

#include "util/atomic_union_find.hpp"

namespace scanforge::extract_detail {
namespace {

constexpr std::uint32_t kNone = 0xFFFFFFFFu;
constexpr std::size_t kGrain = 8192;

/// Moves the elements of v whose index i has keep(i) to the front, keeping their order, and
/// shrinks v. Runs of kept elements are moved with one copy each.
template <class T, class Keep>
void compact(std::vector<T>& v, const Keep& keep) {
  std::size_t out = 0, i = 0;
  const std::size_t n = v.size();
  while (i < n) {
    while (i < n && !keep(i)) ++i;
    const std::size_t b = i;
    while (i < n && keep(i)) ++i;
    if (out != b) std::copy(v.begin() + std::ptrdiff_t(b), v.begin() + std::ptrdiff_t(i), v.begin() + std::ptrdiff_t(out));
    out += i - b;
  }
  v.resize(out);
}

}  // namespace

CleanupCounts drop_small_components(Mesh& mesh, std::vector<std::uint8_t>& vertex_flags,
                                    const ExtractParams& params) {
  CleanupCounts out;
  const std::size_t V = mesh.positions.size(), F = mesh.triangles.size();
  if (F == 0) return out;
  auto& tris = mesh.triangles;
  // Unions, then every vertex's parent set to its root (the component's smallest vertex).
  std::vector<std::uint32_t> parent(V);
  std::iota(parent.begin(), parent.end(), 0u);
  std::uint32_t* par = parent.data();
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, F, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i) {
      util::uf_unite(par, tris[i][0], tris[i][1]);
      util::uf_unite(par, tris[i][0], tris[i][2]);
    }
  });
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, V, kGrain), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t v = r.begin(); v != r.end(); ++v) __atomic_store_n(par + v, util::uf_find(par, std::uint32_t(v)), __ATOMIC_RELAXED);
  });
  // Components in order of their first triangle, with their sizes.
  std::vector<std::uint32_t> comp_of_root(V, kNone);
  std::vector<std::size_t> size;
  for (std::size_t i = 0; i < F; ++i) {
    std::uint32_t& c = comp_of_root[par[tris[i][0]]];
    if (c == kNone) {
      c = std::uint32_t(size.size());
      size.push_back(0);
    }
    ++size[c];
  }
  std::size_t largest = 0;
  for (std::size_t c = 0; c < size.size(); ++c)
    if (size[c] > size[largest]) largest = c;
  const double threshold = std::max(double(params.min_component_triangles),
                                    params.min_component_fraction * double(size[largest]));
  std::vector<std::uint8_t> keep(size.size(), 1);
  std::size_t kept = 0;
  for (std::size_t c = 0; c < size.size(); ++c) {
    keep[c] = params.keep_all || !(double(size[c]) < threshold);
    kept += keep[c];
  }
  if (kept == 0) {
    keep[largest] = 1;
    kept = 1;
  }
  out.kept = kept;
  out.dropped = size.size() - kept;
  if (out.dropped == 0) return out;

  // Compact, preserving the order of the surviving vertices and triangles. Every vertex is a
  // corner of some triangle, so a vertex survives with its component.
  auto vertex_kept = [&](std::size_t v) { return keep[comp_of_root[par[v]]] != 0; };
  std::vector<std::uint32_t> remap(V);
  std::uint32_t n = 0;
  for (std::size_t v = 0; v < V; ++v) remap[v] = vertex_kept(v) ? n++ : kNone;
  // compact() tests an element before it moves the run holding it, and runs only move down,
  // so the triangle test reads each triangle in its original slot.
  const std::size_t tris_before = tris.size();
  compact(tris, [&](std::size_t i) { return vertex_kept(tris[i][0]); });
  out.triangles_dropped = tris_before - tris.size();
  compact(mesh.positions, vertex_kept);
  if (mesh.normals.size() == V) compact(mesh.normals, vertex_kept);
  compact(vertex_flags, vertex_kept);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, tris.size(), kGrain),
                    [&](const tbb::blocked_range<std::size_t>& r) {
                      for (std::size_t i = r.begin(); i != r.end(); ++i)
                        for (auto& v : tris[i]) v = remap[v];
                    });
  return out;
}

}  // namespace scanforge::extract_detail
