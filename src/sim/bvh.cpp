// A bounding volume hierarchy so that rendering a depth frame (50k rays) or measuring the
// distance from every vertex of a reconstruction to a reference mesh costs O(log n) per query
// instead of O(n). Built with the binned surface-area heuristic, which for scanned meshes gives
// trees within a few percent of a full SAH sweep at a fraction of the build time; the nodes are
// stored depth-first in one array (left child follows its parent) so traversal touches memory
// in order. Everything is double precision: the simulator's "known answer" claims (a rendered
// depth lies on the mesh within a fraction of a millimetre) must not be limited by float
// round-off, and `compare` reports sub-millimetre distances.
//
// Degenerate inputs are handled rather than rejected: zero-area triangles never report a ray
// hit but still take part in closest-point queries (as segments or points), and many triangles
// sharing one centroid fall back to an index split, so the build always terminates with a
// bounded depth (an object-median split is forced below depth 40).
#include "sim/bvh.hpp"

#include <algorithm>
#include <cmath>
#include <string>

#include "scanforge/error.hpp"

namespace scanforge::sim {
namespace {

constexpr int kBins = 16;
constexpr std::size_t kLeafMax = 8;      // a leaf may hold up to this many when splitting does not pay
constexpr std::size_t kAlwaysLeaf = 2;   // nodes this small are always leaves
constexpr int kForceMedianDepth = 40;    // below this depth, split by object median (bounded depth)
constexpr int kStackSize = 128;
constexpr double kBaryTolerance = 1e-9;  // shared edges: tiny overlap instead of cracks

struct Aabb {
  Vec3d lo{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
           std::numeric_limits<double>::infinity()};
  Vec3d hi{-std::numeric_limits<double>::infinity(), -std::numeric_limits<double>::infinity(),
           -std::numeric_limits<double>::infinity()};
  void grow(Vec3d p) {
    lo = {std::min(lo.x, p.x), std::min(lo.y, p.y), std::min(lo.z, p.z)};
    hi = {std::max(hi.x, p.x), std::max(hi.y, p.y), std::max(hi.z, p.z)};
  }
  void grow(const Aabb& b) {
    if (b.empty()) return;  // an empty box is the identity (its lo is +inf, its hi -inf)
    grow(b.lo);
    grow(b.hi);
  }
  bool empty() const { return lo.x > hi.x; }
  double area() const {
    if (empty()) return 0;
    Vec3d d = hi - lo;
    return 2 * (d.x * d.y + d.y * d.z + d.z * d.x);
  }
};

Vec3d closest_on_segment(Vec3d p, Vec3d a, Vec3d b) {
  Vec3d ab = b - a;
  double len2 = dot(ab, ab);
  if (!(len2 > 0)) return a;
  double s = std::clamp(dot(p - a, ab) / len2, 0.0, 1.0);
  return a + ab * s;
}

double dist2(Vec3d a, Vec3d b) {
  Vec3d d = a - b;
  return dot(d, d);
}

}  // namespace

struct TriangleBvh::BuildItem {
  Aabb box;
  Vec3d centroid;
  std::uint32_t id;
};

Vec3d closest_point_on_triangle(Vec3d p, Vec3d a, Vec3d b, Vec3d c) {
  const Vec3d ab = b - a, ac = c - a;
  const Vec3d n = cross(ab, ac);
  const double n2 = dot(n, n);
  // Degenerate (collinear or repeated vertices): the triangle is its three edges.
  if (!(n2 > 1e-24 * dot(ab, ab) * dot(ac, ac)) || !(n2 > 0)) {
    Vec3d best = closest_on_segment(p, a, b);
    double bd = dist2(p, best);
    for (auto [s, e] : {std::pair{b, c}, std::pair{c, a}}) {
      Vec3d q = closest_on_segment(p, s, e);
      double d = dist2(p, q);
      if (d < bd) bd = d, best = q;
    }
    return best;
  }
  // Voronoi regions of the vertices, then the edges, then the face.
  const Vec3d ap = p - a;
  const double d1 = dot(ab, ap), d2 = dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return a;
  const Vec3d bp = p - b;
  const double d3 = dot(ab, bp), d4 = dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return b;
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return a + ab * (d1 / (d1 - d3));
  const Vec3d cp = p - c;
  const double d5 = dot(ab, cp), d6 = dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return c;
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return a + ac * (d2 / (d2 - d6));
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0)
    return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
  // Inside the face: project onto the plane (more accurate than the barycentric sum).
  return p - n * (dot(ap, n) / n2);
}

std::optional<RayHit> intersect_triangle(Vec3d o, Vec3d d, Vec3d a, Vec3d b, Vec3d c, double t_min,
                                         double t_max) {
  const Vec3d e1 = b - a, e2 = c - a;
  const Vec3d pvec = cross(d, e2);
  const double det = dot(e1, pvec);
  if (!(std::abs(det) > 0)) return std::nullopt;
  const double inv = 1.0 / det;
  const Vec3d tvec = o - a;
  const double u = dot(tvec, pvec) * inv;
  if (!(u >= -kBaryTolerance && u <= 1 + kBaryTolerance)) return std::nullopt;
  const Vec3d qvec = cross(tvec, e1);
  const double v = dot(d, qvec) * inv;
  if (!(v >= -kBaryTolerance && u + v <= 1 + kBaryTolerance)) return std::nullopt;
  const double t = dot(e2, qvec) * inv;
  if (!(t > t_min && t < t_max)) return std::nullopt;
  return RayHit{t, 0, u, v};
}

TriangleBvh::TriangleBvh(std::span<const Vec3f> positions,
                         std::span<const std::array<std::uint32_t, 3>> triangles) {
  if (triangles.size() >= std::size_t(std::numeric_limits<std::uint32_t>::max()))
    throw Error(ErrorKind::limit_exceeded, "mesh: " + std::to_string(triangles.size()) +
                                               " triangles is more than the BVH can index");
  std::vector<BuildItem> items(triangles.size());
  for (std::size_t i = 0; i < triangles.size(); ++i) {
    const auto& t = triangles[i];
    for (int k = 0; k < 3; ++k)
      if (t[k] >= positions.size())
        throw Error(ErrorKind::invalid_input,
                    "mesh: triangle " + std::to_string(i) + " references vertex " + std::to_string(t[k]) +
                        " but the mesh has " + std::to_string(positions.size()) + " vertices");
    const Vec3d a = to_d(positions[t[0]]), b = to_d(positions[t[1]]), c = to_d(positions[t[2]]);
    for (Vec3d p : {a, b, c})
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
        throw Error(ErrorKind::invalid_input,
                    "mesh: triangle " + std::to_string(i) + " has a non-finite vertex coordinate");
    BuildItem& it = items[i];
    it.box.grow(a), it.box.grow(b), it.box.grow(c);
    it.centroid = (a + b + c) * (1.0 / 3.0);
    it.id = std::uint32_t(i);
  }
  if (items.empty()) return;
  nodes_.reserve(2 * items.size() / kAlwaysLeaf + 1);
  build(items, 0, items.size(), 0);
  tris_.resize(items.size());
  tri_ids_.resize(items.size());
  slot_of_.resize(items.size());
  for (std::size_t i = 0; i < items.size(); ++i) {
    slot_of_[items[i].id] = std::uint32_t(i);
    const auto& t = triangles[items[i].id];
    tris_[i] = {to_d(positions[t[0]]), to_d(positions[t[1]]), to_d(positions[t[2]])};
    tri_ids_[i] = items[i].id;
  }
}

void TriangleBvh::build(std::vector<BuildItem>& items, std::size_t begin, std::size_t end, int depth) {
  const std::size_t index = nodes_.size();
  nodes_.push_back({});
  Aabb box, cbox;
  for (std::size_t i = begin; i < end; ++i) {
    box.grow(items[i].box);
    cbox.grow(items[i].centroid);
  }
  auto set_box = [&](Node& nd) {
    for (int k = 0; k < 3; ++k) nd.bmin[k] = box.lo[k], nd.bmax[k] = box.hi[k];
  };
  auto make_leaf = [&] {
    Node& nd = nodes_[index];
    set_box(nd);
    nd.offset = std::uint32_t(begin);
    nd.count = std::uint32_t(end - begin);
    nd.axis = 0;
  };
  const std::size_t n = end - begin;
  if (n <= kAlwaysLeaf) return make_leaf();

  const Vec3d cext = cbox.hi - cbox.lo;
  int axis = 0;
  if (cext.y > cext[axis]) axis = 1;
  if (cext.z > cext[axis]) axis = 2;
  std::size_t mid = begin;

  bool median = depth >= kForceMedianDepth || !(cext[axis] > 0) || !(box.area() > 0);
  if (!median) {
    // Binned SAH over the three axes.
    double best_cost = std::numeric_limits<double>::infinity();
    int best_axis = -1, best_split = -1;
    for (int ax = 0; ax < 3; ++ax) {
      if (!(cext[ax] > 0)) continue;
      Aabb bin_box[kBins];
      std::size_t bin_count[kBins] = {};
      const double scale = kBins / cext[ax];
      for (std::size_t i = begin; i < end; ++i) {
        int b = std::min(kBins - 1, int((items[i].centroid[ax] - cbox.lo[ax]) * scale));
        bin_box[b].grow(items[i].box);
        ++bin_count[b];
      }
      double right_area[kBins];
      std::size_t right_count[kBins];
      Aabb acc;
      std::size_t cnt = 0;
      for (int b = kBins - 1; b > 0; --b) {
        acc.grow(bin_box[b]);
        cnt += bin_count[b];
        right_area[b] = acc.area();
        right_count[b] = cnt;
      }
      acc = Aabb{};
      cnt = 0;
      for (int s = 1; s < kBins; ++s) {  // left = bins [0, s), right = [s, kBins)
        acc.grow(bin_box[s - 1]);
        cnt += bin_count[s - 1];
        if (cnt == 0 || right_count[s] == 0) continue;
        double cost = 1.0 + (acc.area() * double(cnt) + right_area[s] * double(right_count[s])) / box.area();
        if (cost < best_cost) best_cost = cost, best_axis = ax, best_split = s;
      }
    }
    if (best_axis < 0) {
      median = true;
    } else if (best_cost >= double(n) && n <= kLeafMax) {
      return make_leaf();
    } else {
      const double scale = kBins / cext[best_axis];
      const double lo = cbox.lo[best_axis];
      auto it = std::partition(items.begin() + std::ptrdiff_t(begin), items.begin() + std::ptrdiff_t(end),
                               [&](const BuildItem& item) {
                                 int b = std::min(kBins - 1, int((item.centroid[best_axis] - lo) * scale));
                                 return b < best_split;
                               });
      mid = std::size_t(it - items.begin());
      axis = best_axis;
      if (mid == begin || mid == end) median = true;  // cannot happen with non-empty bins; be safe
    }
  }
  if (median) {
    if (!(cext[axis] > 0) && n <= kLeafMax) return make_leaf();
    mid = begin + n / 2;
    std::nth_element(items.begin() + std::ptrdiff_t(begin), items.begin() + std::ptrdiff_t(mid),
                     items.begin() + std::ptrdiff_t(end), [axis](const BuildItem& a, const BuildItem& b) {
                       if (a.centroid[axis] != b.centroid[axis]) return a.centroid[axis] < b.centroid[axis];
                       return a.id < b.id;
                     });
  }
  build(items, begin, mid, depth + 1);
  const std::size_t right = nodes_.size();
  build(items, mid, end, depth + 1);
  Node& nd = nodes_[index];
  set_box(nd);
  nd.offset = std::uint32_t(right);
  nd.count = 0;
  nd.axis = std::uint32_t(axis);
}

Box3d TriangleBvh::bounds() const {
  if (nodes_.empty()) return {};
  const Node& r = nodes_[0];
  return {{r.bmin[0], r.bmin[1], r.bmin[2]}, {r.bmax[0], r.bmax[1], r.bmax[2]}};
}

Vec3d TriangleBvh::triangle_normal(std::uint32_t triangle) const {
  if (triangle >= slot_of_.size()) return {};
  const auto& t = tris_[slot_of_[triangle]];
  const Vec3d n = cross(t[1] - t[0], t[2] - t[0]);
  const double len = norm(n);
  return len > 0 ? n * (1.0 / len) : Vec3d{};
}

std::optional<RayHit> TriangleBvh::intersect(Vec3d o, Vec3d d, double t_min, double t_max) const {
  if (nodes_.empty()) return std::nullopt;
  double inv[3];
  for (int k = 0; k < 3; ++k) inv[k] = 1.0 / (d[k] != 0 ? d[k] : 1e-300);
  const double org[3] = {o.x, o.y, o.z};
  // Entry distance of the ray into a node's box, or +inf if it misses within (t_min, t_max).
  auto enter = [&](const Node& nd, double tmax) {
    double tn = t_min, tf = tmax;
    for (int k = 0; k < 3; ++k) {
      double t0 = (nd.bmin[k] - org[k]) * inv[k], t1 = (nd.bmax[k] - org[k]) * inv[k];
      if (t0 > t1) std::swap(t0, t1);
      tn = std::max(tn, t0);
      tf = std::min(tf, t1 + 1e-12 * std::abs(t1));  // conservative: never miss a face-on triangle
    }
    return tn <= tf ? tn : std::numeric_limits<double>::infinity();
  };

  std::optional<RayHit> best;
  double best_t = t_max;
  struct Entry {
    std::uint32_t node;
    double t_enter;
  };
  Entry stack[kStackSize];
  int sp = 0;
  if (enter(nodes_[0], best_t) == std::numeric_limits<double>::infinity()) return std::nullopt;
  stack[sp++] = {0, t_min};
  while (sp > 0) {
    Entry e = stack[--sp];
    if (e.t_enter > best_t) continue;
    std::uint32_t idx = e.node;
    for (;;) {
      const Node& nd = nodes_[idx];
      if (nd.count > 0) {
        for (std::uint32_t i = nd.offset; i < nd.offset + nd.count; ++i) {
          const auto& tri = tris_[i];
          if (auto h = intersect_triangle(o, d, tri[0], tri[1], tri[2], t_min, best_t)) {
            best_t = h->t;
            h->triangle = tri_ids_[i];
            best = h;
          }
        }
        break;
      }
      const std::uint32_t l = idx + 1, r = nd.offset;
      const double tl = enter(nodes_[l], best_t), tr = enter(nodes_[r], best_t);
      const bool hl = tl != std::numeric_limits<double>::infinity();
      const bool hr = tr != std::numeric_limits<double>::infinity();
      if (hl && hr) {
        const bool left_first = tl <= tr;
        if (sp >= kStackSize) throw Error(ErrorKind::internal, "BVH traversal stack overflow");
        stack[sp++] = left_first ? Entry{r, tr} : Entry{l, tl};
        idx = left_first ? l : r;
      } else if (hl) {
        idx = l;
      } else if (hr) {
        idx = r;
      } else {
        break;
      }
    }
  }
  return best;
}

std::optional<ClosestPoint> TriangleBvh::closest_point(Vec3d q, double max_distance) const {
  if (nodes_.empty() || !(max_distance >= 0)) return std::nullopt;
  const double qa[3] = {q.x, q.y, q.z};
  auto box_d2 = [&](const Node& nd) {
    double s = 0;
    for (int k = 0; k < 3; ++k) {
      double e = qa[k] < nd.bmin[k] ? nd.bmin[k] - qa[k] : (qa[k] > nd.bmax[k] ? qa[k] - nd.bmax[k] : 0);
      s += e * e;
    }
    return s;
  };
  const double max_d2 = max_distance * max_distance;
  double best_d2 = max_d2;
  bool found = false;
  ClosestPoint best;
  struct Entry {
    std::uint32_t node;
    double d2;
  };
  Entry stack[kStackSize];
  int sp = 0;
  stack[sp++] = {0, box_d2(nodes_[0])};
  while (sp > 0) {
    Entry e = stack[--sp];
    if (e.d2 > best_d2 || (found && e.d2 == best_d2)) continue;
    const Node& nd = nodes_[e.node];
    if (nd.count > 0) {
      for (std::uint32_t i = nd.offset; i < nd.offset + nd.count; ++i) {
        const auto& tri = tris_[i];
        Vec3d p = closest_point_on_triangle(q, tri[0], tri[1], tri[2]);
        double d2 = dist2(p, q);
        if (d2 < best_d2 || (!found && d2 <= max_d2)) {
          best_d2 = d2;
          found = true;
          best.point = p;
          best.triangle = tri_ids_[i];
        }
      }
      continue;
    }
    const std::uint32_t l = e.node + 1, r = nd.offset;
    const double dl = box_d2(nodes_[l]), dr = box_d2(nodes_[r]);
    if (sp + 2 > kStackSize) throw Error(ErrorKind::internal, "BVH traversal stack overflow");
    // Push the farther child first so the nearer one is searched first.
    if (dl <= dr) {
      if (dr <= best_d2) stack[sp++] = {r, dr};
      if (dl <= best_d2) stack[sp++] = {l, dl};
    } else {
      if (dl <= best_d2) stack[sp++] = {l, dl};
      if (dr <= best_d2) stack[sp++] = {r, dr};
    }
  }
  if (!found) return std::nullopt;
  best.distance = std::sqrt(best_d2);
  return best;
}

}  // namespace scanforge::sim
