#pragma once
// Bounding volume hierarchy over a triangle mesh: closest ray hit (rendering simulated depth)
// and closest point on the surface (surface-distance metrics such as `compare`).
#include <array>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "scanforge/geometry.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::sim {

/// Closest intersection of a ray o + t * d with the mesh.
struct RayHit {
  double t = 0;                ///< ray parameter (units of |d|; with d = (x/z, y/z, 1) in a
                               ///< camera frame, t is the camera z depth)
  std::uint32_t triangle = 0;  ///< index into the input mesh's triangles
  double u = 0, v = 0;         ///< barycentric: hit = (1-u-v) a + u b + v c
};

/// Closest point of the mesh to a query point.
struct ClosestPoint {
  Vec3d point;                 ///< on the surface, mesh units
  double distance = 0;         ///< |point - query|, mesh units
  std::uint32_t triangle = 0;  ///< index into the input mesh's triangles
};

/// Static BVH over triangles (binned SAH build, flattened depth-first nodes, double precision).
/// Built once, then queried concurrently from any number of threads (all queries are const).
/// The build is sequential and deterministic: same mesh -> same tree -> same answers.
class TriangleBvh {
 public:
  TriangleBvh() = default;
  /// Throws Error(invalid_input) if a triangle references a vertex past `positions`.
  TriangleBvh(std::span<const Vec3f> positions, std::span<const std::array<std::uint32_t, 3>> triangles);
  explicit TriangleBvh(const Mesh& mesh) : TriangleBvh(mesh.positions, mesh.triangles) {}

  std::size_t triangle_count() const { return tri_ids_.size(); }
  bool empty() const { return tri_ids_.empty(); }
  /// Bounds of all triangles (invalid box when empty).
  Box3d bounds() const;

  /// Closest hit with t in (t_min, t_max), both faces of every triangle (no culling).
  /// `direction` need not be unit length. Möller-Trumbore in double precision with a tiny
  /// tolerance on the barycentric bounds so rays through shared edges do not fall through.
  std::optional<RayHit> intersect(Vec3d origin, Vec3d direction, double t_min = 0,
                                  double t_max = std::numeric_limits<double>::infinity()) const;

  /// Exact closest point on the mesh to `query`, searched within `max_distance` (nullopt if
  /// the mesh is empty or nothing lies within it). Ties between triangles at the same
  /// distance resolve to the first triangle in tree order (deterministic).
  std::optional<ClosestPoint> closest_point(
      Vec3d query, double max_distance = std::numeric_limits<double>::infinity()) const;

  /// Unit geometric normal of input triangle `triangle` (b - a) x (c - a), or zero if degenerate.
  Vec3d triangle_normal(std::uint32_t triangle) const;

 private:
  struct Node {
    double bmin[3], bmax[3];
    std::uint32_t offset;  ///< leaf: first triangle slot; inner: index of the right child
    std::uint32_t count;   ///< leaf: number of triangles; inner: 0 (left child = this + 1)
    std::uint32_t axis;    ///< inner: split axis (traversal order)
  };
  struct BuildItem;
  void build(std::vector<BuildItem>& items, std::size_t begin, std::size_t end, int depth);

  std::vector<Node> nodes_;
  std::vector<std::array<Vec3d, 3>> tris_;  ///< triangle vertices in tree order
  std::vector<std::uint32_t> tri_ids_;      ///< tree order -> input triangle index
  std::vector<std::uint32_t> slot_of_;      ///< input triangle index -> tree order
};

/// Exact closest point on triangle (a, b, c) to p (handles degenerate triangles).
Vec3d closest_point_on_triangle(Vec3d p, Vec3d a, Vec3d b, Vec3d c);

/// Möller-Trumbore ray/triangle test (t in (t_min, t_max)); the building block of
/// TriangleBvh::intersect, exposed for brute-force checks.
std::optional<RayHit> intersect_triangle(Vec3d origin, Vec3d direction, Vec3d a, Vec3d b, Vec3d c,
                                         double t_min, double t_max);

}  // namespace scanforge::sim
