// Placement and exact rendering of the simulated scene. The object is put where a person would
// put it to scan it: standing on a table in ARKit's gravity-aligned world, so that the output
// exercises what real captures do (a support plane touching the object, background beyond the
// table edge with no depth at all). Rendering casts one ray per depth pixel through the pixel
// centre; with the ray direction written as (x/z, y/z, 1) in the camera frame the hit parameter
// is the camera z depth itself, which is what depth maps store (not the range along the ray).
#include "sim/scene.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "scanforge/error.hpp"

namespace scanforge::sim {

PinholeK iphone_rgb_intrinsics() {
  // Within the range of real iPhone Pro captures at 1920x1440 (fx 1350-1600), principal point
  // slightly off centre as on real devices.
  return {1445.3, 1445.3, 961.7, 721.9};
}

Scene place_on_table(const Mesh& mesh, const SceneParams& params) {
  if (mesh.triangles.empty())
    throw Error(ErrorKind::invalid_input, "simulate: the mesh has no triangles");
  const double inf0 = std::numeric_limits<double>::infinity();
  Vec3d lo{inf0, inf0, inf0}, hi{-inf0, -inf0, -inf0};
  for (std::size_t vi = 0; vi < mesh.positions.size(); ++vi) {
    const Vec3f p = mesh.positions[vi];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
      throw Error(ErrorKind::invalid_input,
                  "simulate: mesh vertex " + std::to_string(vi) + " has a non-finite coordinate");
  }
  if (!mesh.normals.empty() && mesh.normals.size() != mesh.positions.size())
    throw Error(ErrorKind::invalid_input, "simulate: the mesh has " + std::to_string(mesh.normals.size()) +
                                              " normals for " + std::to_string(mesh.positions.size()) +
                                              " vertices");
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t)
    for (std::uint32_t vi : mesh.triangles[t]) {
      if (vi >= mesh.positions.size())
        throw Error(ErrorKind::invalid_input, "simulate: mesh triangle " + std::to_string(t) +
                                                  " references vertex " + std::to_string(vi) +
                                                  " of " + std::to_string(mesh.positions.size()));
      const Vec3d p = to_d(mesh.positions[vi]);
      for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], p[k]), hi[k] = std::max(hi[k], p[k]);
    }
  const Vec3d ext = hi - lo;
  const double largest = std::max({ext.x, ext.y, ext.z});
  if (!(largest > 0))
    throw Error(ErrorKind::invalid_input, "simulate: the mesh has zero extent (all vertices coincide)");

  Scene s;
  s.scale = params.size_m / largest;
  s.table_height_m = params.table_height_m;
  s.offset = {-s.scale * 0.5 * (lo.x + hi.x), params.table_height_m - s.scale * lo.y,
              -s.scale * 0.5 * (lo.z + hi.z)};
  s.object_world.triangles = mesh.triangles;
  s.object_world.positions.resize(mesh.positions.size());
  for (std::size_t i = 0; i < mesh.positions.size(); ++i)
    s.object_world.positions[i] = to_f(to_d(mesh.positions[i]) * s.scale + s.offset);
  s.object_world.normals = mesh.normals;  // a uniform scale and a translation keep unit normals

  // Bounds of the float positions actually written and rendered.
  const double inf = std::numeric_limits<double>::infinity();
  Vec3d blo{inf, inf, inf}, bhi{-inf, -inf, -inf};
  for (const auto& tri : s.object_world.triangles)
    for (std::uint32_t vi : tri) {
      const Vec3d p = to_d(s.object_world.positions[vi]);
      for (int k = 0; k < 3; ++k) blo[k] = std::min(blo[k], p[k]), bhi[k] = std::max(bhi[k], p[k]);
    }
  s.object_box_world = {blo, bhi};

  // Scene geometry: object, then the table top (a rectangle facing +Y), then the floor.
  Mesh scene = s.object_world;
  scene.normals.clear();
  s.object_triangles = std::uint32_t(scene.triangles.size());
  auto add_quad = [&](double y, double hx, double hz) {
    const auto b = std::uint32_t(scene.positions.size());
    const float fy = float(y);
    scene.positions.push_back({float(-hx), fy, float(hz)});
    scene.positions.push_back({float(hx), fy, float(hz)});
    scene.positions.push_back({float(hx), fy, float(-hz)});
    scene.positions.push_back({float(-hx), fy, float(-hz)});
    scene.triangles.push_back({b, b + 1, b + 2});
    scene.triangles.push_back({b, b + 2, b + 3});
  };
  if (params.table) {
    s.table_half_x_m = std::max(0.6, params.size_m + 0.1);
    s.table_half_z_m = std::max(0.4, 0.75 * params.size_m + 0.1);
    add_quad(params.table_height_m, s.table_half_x_m, s.table_half_z_m);
  }
  if (params.floor) add_quad(0.0, 3.0, 3.0);
  s.bvh = TriangleBvh(scene);
  return s;
}

ExactDepth render_exact(const Scene& scene, const PinholeK& K, int width, int height,
                        const Rigid3d& T_world_camera, double max_range_m) {
  ExactDepth out;
  out.width = width;
  out.height = height;
  const std::size_t n = std::size_t(width) * std::size_t(height);
  out.depth_m.assign(n, 0.0);
  out.cos_incidence.assign(n, 0.0f);
  out.triangle.assign(n, kNoTriangle);
  const Mat3d& R = T_world_camera.R;
  const Vec3d o = T_world_camera.t;
  tbb::parallel_for(tbb::blocked_range<int>(0, height), [&](const tbb::blocked_range<int>& rows) {
    for (int v = rows.begin(); v < rows.end(); ++v)
      for (int u = 0; u < width; ++u) {
        const Vec3d d_cam{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0};
        const Vec3d d = R * d_cam;  // world direction whose parameter is the camera z
        auto hit = scene.bvh.intersect(o, d, 1e-6, max_range_m);
        if (!hit) continue;
        const std::size_t i = std::size_t(v) * width + u;
        out.depth_m[i] = hit->t;
        out.triangle[i] = hit->triangle;
        const Vec3d nrm = scene.bvh.triangle_normal(hit->triangle);
        out.cos_incidence[i] = float(std::abs(dot(normalized(d), nrm)));
      }
  });
  return out;
}

}  // namespace scanforge::sim
