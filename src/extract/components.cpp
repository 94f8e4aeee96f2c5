// Small-component cleanup: sensor noise and floaters in free space integrate into tiny closed
// blobs. Each blob is itself a valid closed surface, so removing whole components keeps the
// guarantee; nothing is ever cut. Components are found by a union-find over vertices (the mesh
// is manifold, so sharing a vertex is sharing an edge's worth of connectivity) and numbered in
// order of their first triangle, which makes the choice deterministic.
#include "extract/components.hpp"

#include <algorithm>
#include <array>
#include <numeric>

namespace scanforge::extract_detail {

CleanupCounts drop_small_components(Mesh& mesh, std::vector<std::uint8_t>& vertex_flags,
                                    const ExtractParams& params) {
  CleanupCounts out;
  const std::size_t V = mesh.positions.size(), F = mesh.triangles.size();
  if (F == 0) return out;
  std::vector<std::uint32_t> parent(V);
  std::iota(parent.begin(), parent.end(), 0u);
  auto find = [&](std::uint32_t x) {
    while (parent[x] != x) {
      parent[x] = parent[parent[x]];
      x = parent[x];
    }
    return x;
  };
  auto unite = [&](std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a < b)
      parent[b] = a;
    else if (b < a)
      parent[a] = b;
  };
  for (const auto& t : mesh.triangles) {
    unite(t[0], t[1]);
    unite(t[0], t[2]);
  }
  constexpr std::uint32_t kNone = 0xFFFFFFFFu;
  std::vector<std::uint32_t> comp_of_root(V, kNone);
  std::vector<std::uint32_t> tri_comp(F);
  std::vector<std::size_t> size;
  for (std::size_t i = 0; i < F; ++i) {
    const std::uint32_t r = find(mesh.triangles[i][0]);
    if (comp_of_root[r] == kNone) {
      comp_of_root[r] = std::uint32_t(size.size());
      size.push_back(0);
    }
    tri_comp[i] = comp_of_root[r];
    ++size[tri_comp[i]];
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

  // Compact, preserving the order of the surviving vertices and triangles.
  // In place: triangle i moves to slot k <= i, so no second triangle array is touched.
  std::vector<std::uint32_t> remap(V, kNone);
  auto& tris = mesh.triangles;
  std::size_t k = 0;
  for (std::size_t i = 0; i < F; ++i) {
    if (!keep[tri_comp[i]]) {
      ++out.triangles_dropped;
      continue;
    }
    const std::array<std::uint32_t, 3> t = tris[i];
    tris[k++] = t;
    for (std::uint32_t v : t) remap[v] = 0;
  }
  tris.resize(k);
  std::uint32_t n = 0;
  const bool has_normals = mesh.normals.size() == V;
  for (std::size_t v = 0; v < V; ++v) {
    if (remap[v] == kNone) continue;
    remap[v] = n;
    mesh.positions[n] = mesh.positions[v];
    if (has_normals) mesh.normals[n] = mesh.normals[v];
    vertex_flags[n] = vertex_flags[v];
    ++n;
  }
  mesh.positions.resize(n);
  if (has_normals) mesh.normals.resize(n);
  vertex_flags.resize(n);
  for (auto& t : tris)
    for (auto& v : t) v = remap[v];
  return out;
}

}  // namespace scanforge::extract_detail
