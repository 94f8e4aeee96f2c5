#pragma once
// Hand-built meshes with known answers for the mesh tests (outward, counter-clockwise).
#include <cmath>
#include <numbers>

#include "scanforge/mesh.hpp"

namespace sftest {

using scanforge::Mesh;
using scanforge::Vec3f;

/// Axis-aligned cube [0, side]^3 plus `offset`: 8 vertices, 12 triangles, outward.
inline Mesh make_cube(float side = 1.0f, Vec3f offset = {}) {
  Mesh m;
  for (int i = 0; i < 8; ++i)
    m.positions.push_back({offset.x + side * float(i & 1), offset.y + side * float((i >> 1) & 1),
                           offset.z + side * float((i >> 2) & 1)});
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                           {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    m.triangles.push_back({std::uint32_t(q[0]), std::uint32_t(q[1]), std::uint32_t(q[2])});
    m.triangles.push_back({std::uint32_t(q[0]), std::uint32_t(q[2]), std::uint32_t(q[3])});
  }
  return m;
}

/// Regular icosahedron with vertices (0, +-1, +-phi) and cyclic permutations: edge length 2.
/// Faces are found as the vertex triples at mutual distance 2 and oriented away from the
/// centre, so the face list is derived, not typed in.
inline Mesh make_icosahedron() {
  const float phi = float((1.0 + std::sqrt(5.0)) / 2.0);
  Mesh m;
  for (int s1 : {-1, 1})
    for (int s2 : {-1, 1}) {
      m.positions.push_back({0.0f, float(s1), s2 * phi});
      m.positions.push_back({float(s1), s2 * phi, 0.0f});
      m.positions.push_back({s2 * phi, 0.0f, float(s1)});
    }
  auto d = [&](int a, int b) { return scanforge::norm(scanforge::to_d(m.positions[a]) - scanforge::to_d(m.positions[b])); };
  for (int a = 0; a < 12; ++a)
    for (int b = a + 1; b < 12; ++b)
      for (int c = b + 1; c < 12; ++c) {
        if (std::abs(d(a, b) - 2) > 1e-4 || std::abs(d(b, c) - 2) > 1e-4 || std::abs(d(a, c) - 2) > 1e-4)
          continue;
        auto pa = scanforge::to_d(m.positions[a]), pb = scanforge::to_d(m.positions[b]),
             pc = scanforge::to_d(m.positions[c]);
        if (scanforge::dot(scanforge::cross(pb - pa, pc - pa), pa + pb + pc) > 0)
          m.triangles.push_back({std::uint32_t(a), std::uint32_t(b), std::uint32_t(c)});
        else
          m.triangles.push_back({std::uint32_t(a), std::uint32_t(c), std::uint32_t(b)});
      }
  return m;
}

/// Torus from an n x k quad grid (major radius R around z, minor radius r), outward.
inline Mesh make_torus(int n, int k, double R = 1.0, double r = 0.3) {
  Mesh m;
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      double u = 2 * std::numbers::pi * i / n, v = 2 * std::numbers::pi * j / k;
      m.positions.push_back({float((R + r * std::cos(v)) * std::cos(u)),
                             float((R + r * std::cos(v)) * std::sin(u)), float(r * std::sin(v))});
    }
  auto id = [&](int i, int j) { return std::uint32_t(((i + n) % n) * k + (j + k) % k); };
  for (int i = 0; i < n; ++i)
    for (int j = 0; j < k; ++j) {
      // d p/du x d p/dv points outward, so (i,j) -> (i+1,j) -> (i+1,j+1) is counter-clockwise.
      m.triangles.push_back({id(i, j), id(i + 1, j), id(i + 1, j + 1)});
      m.triangles.push_back({id(i, j), id(i + 1, j + 1), id(i, j + 1)});
    }
  return m;
}

/// Unit right tetrahedron at the origin (volume 1/6), outward.
inline Mesh make_tetrahedron() {
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}

/// Appends `b` to `a` (indices shifted).
inline Mesh concat(Mesh a, const Mesh& b) {
  std::uint32_t off = std::uint32_t(a.positions.size());
  a.positions.insert(a.positions.end(), b.positions.begin(), b.positions.end());
  for (auto t : b.triangles) a.triangles.push_back({t[0] + off, t[1] + off, t[2] + off});
  return a;
}

inline Mesh flipped(Mesh m) {
  for (auto& t : m.triangles) std::swap(t[1], t[2]);
  return m;
}

}  // namespace sftest
