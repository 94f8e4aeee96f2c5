// The printability checker: the project's own judge of "would a slicer accept this mesh".
//
// Everything is derived from one sorted list of half-edges. Each triangle corner contributes
// the directed edge corner -> next corner, keyed by (min vertex, max vertex); once they are
// ordered by key the uses of every undirected edge are adjacent, which gives in one pass the boundary
// edges (one use), non-manifold edges (more than two), misoriented edges (two uses in the same
// direction) and the adjacency used by two union-finds: one over triangles (connected
// components) and one over triangle corners (the fans around each vertex). Two corners at the
// same vertex are joined when their triangles share an edge incident to that vertex, so a
// vertex whose corners end up in more than one set has a neighbourhood made of several fans
// (two cones touching at a tip). Fans are joined across every shared edge, non-manifold ones
// included, so that a non-manifold edge is reported once, as an edge, and not again through
// its two end vertices.
//
// A counting sort on the smaller vertex instead of hashing keeps this linear for meshes whose
// vertices have a bounded number of edges, and the result is independent of the thread count:
// the sort keys are unique and every sum runs in triangle order.
//
// Triangles with a repeated vertex index are reported as degenerate and left out of the
// topology (edges, fans, components, Euler characteristic): their "edges" would be loops.
// Zero-area triangles with three distinct indices stay in the topology. Coincident vertices are
// counted among referenced vertices only (a stray unused vertex cannot reach a slicer), as the
// number of extra copies: two vertices at one position count as one coincident vertex.
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <numeric>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge {
namespace {

/// Union-find where the smaller index always becomes the root: the root of a set is its
/// smallest member, which makes component numbering deterministic.
class UnionFind {
 public:
  explicit UnionFind(std::size_t n) : parent_(n) { std::iota(parent_.begin(), parent_.end(), 0u); }
  std::uint32_t find(std::uint32_t x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  void unite(std::uint32_t a, std::uint32_t b) {
    a = find(a);
    b = find(b);
    if (a == b) return;
    if (a < b)
      parent_[b] = a;
    else
      parent_[a] = b;
  }

 private:
  std::vector<std::uint32_t> parent_;
};

/// A half-edge in the bucket of its smaller vertex.
struct HalfEdge {
  std::uint32_t hi;  ///< the larger vertex
  std::uint32_t he;  ///< 3 * triangle + corner; the edge runs from that corner to the next
};

inline std::uint32_t float_key(float v) {
  if (v == 0.0f) v = 0.0f;  // -0 and +0 are the same position
  return std::bit_cast<std::uint32_t>(v);
}

std::string plural(std::size_t n, const char* one, const char* many) {
  return std::to_string(n) + " " + (n == 1 ? one : many);
}

}  // namespace

MeshCheckReport check_mesh(const Mesh& mesh) {
  MeshCheckReport r;
  const std::size_t V = mesh.positions.size();
  const std::size_t F = mesh.triangles.size();
  r.vertices = V;
  r.triangles = F;
  if (F > std::size_t(std::numeric_limits<std::uint32_t>::max() / 3))
    throw Error(ErrorKind::limit_exceeded,
                "mesh: " + std::to_string(F) + " triangles are more than the checker supports (" +
                    std::to_string(std::numeric_limits<std::uint32_t>::max() / 3) + ")");
  for (std::size_t t = 0; t < F; ++t)
    for (std::uint32_t v : mesh.triangles[t])
      if (v >= V)
        throw Error(ErrorKind::invalid_input, "mesh: triangle " + std::to_string(t) + " uses vertex " +
                                                  std::to_string(v) + " but the mesh has only " +
                                                  std::to_string(V) + " vertices");

  auto pos = [&](std::uint32_t v) { return to_d(mesh.positions[v]); };

  // --- Degenerate triangles ------------------------------------------------------------------
  // (Areas and signed volumes are summed later, per component, in triangle order; a triangle
  // with a repeated index adds nothing to either.)
  std::vector<std::uint8_t> topo(F, 0);  // triangle has three distinct indices
  std::vector<std::uint8_t> referenced(V, 0);
  /// Twice the area and the signed volume (against the origin) of a triangle, in double.
  struct TriMeasure {
    double twice_area, volume;
  };
  auto measure = [&](const std::array<std::uint32_t, 3>& tri) {
    const Vec3d a = pos(tri[0]), b = pos(tri[1]), c = pos(tri[2]);
    return TriMeasure{norm(cross(b - a, c - a)), dot(a, cross(b, c)) / 6.0};
  };
  for (std::size_t t = 0; t < F; ++t) {
    const auto& tri = mesh.triangles[t];
    for (std::uint32_t v : tri) referenced[v] = 1;
    if (tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2]) {
      ++r.degenerate_triangles;
      continue;
    }
    topo[t] = 1;
    if (!(measure(tri).twice_area > 0.0)) ++r.degenerate_triangles;  // zero, or NaN from bad coordinates
  }
  for (std::size_t v = 0; v < V; ++v)
    if (!referenced[v]) ++r.unreferenced_vertices;

  // --- Coincident vertices: referenced vertices sharing bitwise-equal coordinates ----------
  // One pass with an open-addressing hash set of positions (linear probing, at most half
  // full): a vertex whose position is already in the set is an extra copy.
  {
    auto hash = [](std::uint32_t x, std::uint32_t y, std::uint32_t z) {
      std::uint64_t h = (std::uint64_t(x) << 32 | y) * 0x9E3779B97F4A7C15ull;
      h ^= (h >> 29) ^ (std::uint64_t(z) * 0xBF58476D1CE4E5B9ull);
      h *= 0x94D049BB133111EBull;
      return h ^ (h >> 31);
    };
    std::size_t cap = 16;
    while (cap < 2 * V) cap *= 2;
    constexpr std::uint32_t kEmpty = std::numeric_limits<std::uint32_t>::max();
    std::vector<std::uint32_t> slot(cap, kEmpty);
    for (std::size_t v = 0; v < V; ++v) {
      if (!referenced[v]) continue;
      const Vec3f& p = mesh.positions[v];
      const std::uint32_t x = float_key(p.x), y = float_key(p.y), z = float_key(p.z);
      for (std::size_t i = hash(x, y, z) & (cap - 1);; i = (i + 1) & (cap - 1)) {
        if (slot[i] == kEmpty) {
          slot[i] = std::uint32_t(v);
          break;
        }
        const Vec3f& q = mesh.positions[slot[i]];
        if (float_key(q.x) == x && float_key(q.y) == y && float_key(q.z) == z) {
          ++r.coincident_vertices;  // each extra copy
          break;
        }
      }
    }
  }

  // --- Half-edges, grouped by their smaller vertex and ordered so that the uses of each edge
  // are adjacent ------------------------------------------------------------------------------
  // A counting sort on the smaller vertex (linear, one bucket per vertex, filled in half-edge
  // order), then each bucket ordered by (larger vertex, half-edge): the order of a full sort of
  // (edge, half-edge), for a fraction of its cost, since a vertex has only a handful of edges.
  // The bucket holds the smaller vertex, so a half-edge stores only the larger one (8 bytes).
  std::vector<std::uint32_t> start(V + 1, 0);
  for (std::size_t t = 0; t < F; ++t) {
    if (!topo[t]) continue;
    const auto& tri = mesh.triangles[t];
    for (int c = 0; c < 3; ++c) ++start[std::min(tri[c], tri[(c + 1) % 3]) + 1];
  }
  for (std::size_t v = 0; v < V; ++v) start[v + 1] += start[v];
  const std::size_t n_half = start[V];
  std::unique_ptr<HalfEdge[]> edges(new HalfEdge[n_half]);  // every entry is written below
  {
    std::vector<std::uint32_t> fill(start.begin(), start.end() - 1);
    for (std::size_t t = 0; t < F; ++t) {
      if (!topo[t]) continue;
      const auto& tri = mesh.triangles[t];
      for (int c = 0; c < 3; ++c) {
        const std::uint32_t a = tri[c], b = tri[(c + 1) % 3];
        edges[fill[std::min(a, b)]++] = {std::max(a, b), std::uint32_t(3 * t + c)};
      }
    }
    auto less = [](const HalfEdge& x, const HalfEdge& y) { return x.hi != y.hi ? x.hi < y.hi : x.he < y.he; };
    HalfEdge* he = edges.get();
    for (std::size_t v = 0; v < V; ++v) {
      const std::size_t b = start[v], e = start[v + 1];
      if (e - b < 2) continue;
      if (e - b <= 16) {  // insertion sort; half-edges arrive in he order, so ties stay ordered
        for (std::size_t i = b + 1; i < e; ++i)
          for (std::size_t j = i; j > b && less(he[j], he[j - 1]); --j) std::swap(he[j], he[j - 1]);
      } else {
        std::sort(he + b, he + e, less);
      }
    }
  }
  /// Calls body(i, j) for the uses [i, j) of each undirected edge, in edge order.
  auto for_each_edge = [&](auto&& body) {
    for (std::size_t v = 0; v < V; ++v)
      for (std::size_t i = start[v], e = start[v + 1]; i < e;) {
        std::size_t j = i + 1;
        while (j < e && edges[j].hi == edges[i].hi) ++j;
        body(i, j);
        i = j;
      }
  };

  auto from_vertex = [&](std::uint32_t he) { return mesh.triangles[he / 3][he % 3]; };
  auto next_corner = [](std::uint32_t he) { return 3 * (he / 3) + (he % 3 + 1) % 3; };

  UnionFind tri_uf(F);
  UnionFind corner_uf(3 * F);
  std::size_t E = 0;
  for_each_edge([&](std::size_t i, std::size_t j) {
    const std::size_t uses = j - i;
    ++E;
    const std::uint32_t h0 = edges[i].he;
    const std::uint32_t a0 = from_vertex(h0);
    if (uses == 1) ++r.boundary_edges;
    if (uses > 2) ++r.nonmanifold_edges;
    if (uses == 2 && from_vertex(edges[i + 1].he) == a0) ++r.misoriented_edges;
    for (std::size_t k = i + 1; k < j; ++k) {
      const std::uint32_t h = edges[k].he;
      tri_uf.unite(h0 / 3, h / 3);
      if (from_vertex(h) == a0) {  // same direction: corners pair up start-start, end-end
        corner_uf.unite(h, h0);
        corner_uf.unite(next_corner(h), next_corner(h0));
      } else {
        corner_uf.unite(h, next_corner(h0));
        corner_uf.unite(next_corner(h), h0);
      }
    }
  });

  // --- Components, numbered by their first triangle -----------------------------------------
  constexpr std::uint32_t kNone = std::numeric_limits<std::uint32_t>::max();
  std::vector<std::uint32_t> comp_of_tri(F, kNone);
  std::vector<MeshComponentReport> comps;
  struct Flags {
    std::size_t edges = 0, bad_edges = 0, bad_vertices = 0;
  };
  std::vector<Flags> flags;
  {
    std::vector<std::uint32_t> comp_of_root(F, kNone);
    for (std::size_t t = 0; t < F; ++t) {
      if (!topo[t]) continue;
      std::uint32_t root = tri_uf.find(std::uint32_t(t));
      if (comp_of_root[root] == kNone) {
        comp_of_root[root] = std::uint32_t(comps.size());
        comps.emplace_back();
        flags.emplace_back();
      }
      std::uint32_t c = comp_of_root[root];
      comp_of_tri[t] = c;
      comps[c].triangles += 1;
      const TriMeasure m = measure(mesh.triangles[t]);
      const double area = 0.5 * m.twice_area;
      comps[c].area += area;
      comps[c].volume += m.volume;
      r.area += area;
      r.volume += m.volume;
    }
  }
  for_each_edge([&](std::size_t i, std::size_t j) {
    const std::uint32_t c = comp_of_tri[edges[i].he / 3];
    flags[c].edges += 1;
    if (j - i == 1) comps[c].boundary_edges += 1;
    if (j - i > 2 || (j - i == 2 && from_vertex(edges[i + 1].he) == from_vertex(edges[i].he)))
      flags[c].bad_edges += 1;
  });
  edges.reset();

  // --- Vertices per component and fans per vertex ------------------------------------------
  // Nearly every vertex lies in one component and one fan, so only the exceptions are sorted.
  std::size_t topo_vertices = 0;
  {
    std::vector<std::uint32_t> first_comp(V, kNone);
    std::vector<std::uint64_t> extra;  // (component << 32 | vertex) beyond a vertex's first component
    std::vector<std::uint32_t> fans_per_vertex(V, 0);
    for (std::size_t t = 0; t < F; ++t) {
      if (!topo[t]) continue;
      const std::uint32_t c = comp_of_tri[t];
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = mesh.triangles[t][k];
        if (first_comp[v] == kNone) {
          first_comp[v] = c;
          comps[c].vertices += 1;
          ++topo_vertices;
        } else if (first_comp[v] != c) {
          extra.push_back((std::uint64_t(c) << 32) | v);
        }
        const std::uint32_t corner = std::uint32_t(3 * t + k);
        if (corner_uf.find(corner) == corner) fans_per_vertex[v] += 1;
      }
    }
    std::sort(extra.begin(), extra.end());
    for (std::size_t i = 0; i < extra.size(); ++i)
      if (i == 0 || extra[i] != extra[i - 1]) comps[extra[i] >> 32].vertices += 1;
    // A vertex with several fans is non-manifold; it spoils the genus of a component only when
    // two of its fans lie in that same component (two closed parts touching at a vertex are two
    // clean components sharing a point).
    std::vector<std::uint64_t> fan_keys;
    for (std::size_t t = 0; t < F; ++t) {
      if (!topo[t]) continue;
      for (int k = 0; k < 3; ++k) {
        const std::uint32_t v = mesh.triangles[t][k];
        const std::uint32_t corner = std::uint32_t(3 * t + k);
        if (fans_per_vertex[v] > 1 && corner_uf.find(corner) == corner)
          fan_keys.push_back((std::uint64_t(comp_of_tri[t]) << 32) | v);
      }
    }
    std::sort(fan_keys.begin(), fan_keys.end());
    for (std::size_t i = 1; i < fan_keys.size(); ++i)
      if (fan_keys[i] == fan_keys[i - 1]) flags[fan_keys[i] >> 32].bad_vertices += 1;
    for (std::uint32_t n : fans_per_vertex)
      if (n > 1) ++r.nonmanifold_vertices;
  }

  // --- Per-component topology and the global summary ---------------------------------------
  std::size_t topo_triangles = 0;
  std::size_t inward_components = 0, closed_components = 0;
  for (std::size_t c = 0; c < comps.size(); ++c) {
    MeshComponentReport& cr = comps[c];
    cr.euler = (long long)cr.vertices - (long long)flags[c].edges + (long long)cr.triangles;
    const bool closed = cr.boundary_edges == 0;
    const bool manifold = flags[c].bad_edges == 0 && flags[c].bad_vertices == 0;
    cr.genus = closed && manifold && cr.euler % 2 == 0 ? (2 - cr.euler) / 2 : -1;
    topo_triangles += cr.triangles;
    if (closed) {
      ++closed_components;
      if (!(cr.volume > 0)) ++inward_components;
    }
  }
  r.components = comps.size();
  r.euler = (long long)topo_vertices - (long long)E + (long long)topo_triangles;
  r.oriented_outward = closed_components > 0 && inward_components == 0;

  std::vector<std::size_t> order(comps.size());
  std::iota(order.begin(), order.end(), std::size_t(0));
  std::stable_sort(order.begin(), order.end(),
                   [&](std::size_t a, std::size_t b) { return comps[a].triangles > comps[b].triangles; });
  r.component_reports.reserve(comps.size());
  for (std::size_t c : order) r.component_reports.push_back(comps[c]);

  auto& p = r.problems;
  if (F == 0) p.push_back("mesh is empty (no triangles)");
  if (r.boundary_edges)
    p.push_back(plural(r.boundary_edges, "boundary edge", "boundary edges") + " (mesh is not closed)");
  if (r.nonmanifold_edges)
    p.push_back(plural(r.nonmanifold_edges, "non-manifold edge", "non-manifold edges") +
                " (shared by more than two triangles)");
  if (r.nonmanifold_vertices)
    p.push_back(plural(r.nonmanifold_vertices, "non-manifold vertex", "non-manifold vertices") +
                " (surfaces touching at a single vertex)");
  if (r.misoriented_edges)
    p.push_back(plural(r.misoriented_edges, "misoriented edge", "misoriented edges") +
                " (neighbouring triangles wound in opposite senses)");
  if (r.degenerate_triangles)
    p.push_back(plural(r.degenerate_triangles, "degenerate triangle", "degenerate triangles") +
                " (zero area or repeated vertex)");
  if (r.coincident_vertices)
    p.push_back(plural(r.coincident_vertices, "coincident vertex", "coincident vertices") +
                " (distinct vertices at the same position; weld them)");
  if (inward_components)
    p.push_back(plural(inward_components, "closed component encloses", "closed components enclose") +
                " a non-positive volume (triangles wound inward)");
  r.printable = F > 0 && p.empty() && r.oriented_outward;
  if (F > 0 && p.empty() && !r.printable) p.push_back("no closed component encloses a volume");
  return r;
}

std::string to_json(const MeshCheckReport& r) {
  nlohmann::json j;
  j["vertices"] = r.vertices;
  j["triangles"] = r.triangles;
  j["components"] = r.components;
  j["boundary_edges"] = r.boundary_edges;
  j["nonmanifold_edges"] = r.nonmanifold_edges;
  j["nonmanifold_vertices"] = r.nonmanifold_vertices;
  j["degenerate_triangles"] = r.degenerate_triangles;
  j["coincident_vertices"] = r.coincident_vertices;
  j["misoriented_edges"] = r.misoriented_edges;
  j["unreferenced_vertices"] = r.unreferenced_vertices;
  j["euler"] = r.euler;
  j["volume"] = r.volume;
  j["area"] = r.area;
  j["oriented_outward"] = r.oriented_outward;
  j["printable"] = r.printable;
  nlohmann::json comps = nlohmann::json::array();
  for (const auto& c : r.component_reports) {
    comps.push_back({{"vertices", c.vertices},
                     {"triangles", c.triangles},
                     {"boundary_edges", c.boundary_edges},
                     {"euler", c.euler},
                     {"genus", c.genus},
                     {"volume", c.volume},
                     {"area", c.area}});
  }
  j["component_reports"] = std::move(comps);
  j["problems"] = r.problems;
  return j.dump(2);
}

}  // namespace scanforge
