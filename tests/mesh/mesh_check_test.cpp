// check_mesh on hand-built meshes whose answers are known analytically.
#include <cstdio>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <oneapi/tbb/global_control.h>

#include <array>
#include <chrono>
#include <cmath>
#include <numbers>
#include <set>

#include "mesh/mesh_fixtures.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

using namespace scanforge;
using namespace sftest;

namespace {

bool has_problem(const MeshCheckReport& r, const std::string& word) {
  for (const auto& p : r.problems)
    if (p.find(word) != std::string::npos) return true;
  return false;
}

void expect_clean_topology(const MeshCheckReport& r) {
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  EXPECT_EQ(r.nonmanifold_vertices, 0u);
  EXPECT_EQ(r.misoriented_edges, 0u);
  EXPECT_EQ(r.degenerate_triangles, 0u);
  EXPECT_EQ(r.coincident_vertices, 0u);
}

}  // namespace

TEST(CheckMesh, CubeIsPrintableGenusZero) {
  MeshCheckReport r = check_mesh(make_cube(2.0f));
  expect_clean_topology(r);
  EXPECT_TRUE(r.printable);
  EXPECT_TRUE(r.oriented_outward);
  EXPECT_TRUE(r.problems.empty());
  EXPECT_EQ(r.vertices, 8u);
  EXPECT_EQ(r.triangles, 12u);
  EXPECT_EQ(r.components, 1u);
  EXPECT_EQ(r.euler, 2);
  ASSERT_EQ(r.component_reports.size(), 1u);
  EXPECT_EQ(r.component_reports[0].genus, 0);
  EXPECT_EQ(r.component_reports[0].euler, 2);
  EXPECT_EQ(r.component_reports[0].vertices, 8u);
  EXPECT_EQ(r.component_reports[0].triangles, 12u);
  EXPECT_DOUBLE_EQ(r.volume, 8.0);
  EXPECT_DOUBLE_EQ(r.area, 24.0);
  EXPECT_DOUBLE_EQ(r.component_reports[0].volume, 8.0);
}

TEST(CheckMesh, VolumeIsTranslationInvariantForClosedMeshes) {
  MeshCheckReport r = check_mesh(make_cube(1.0f, {10.0f, -20.0f, 5.0f}));
  EXPECT_TRUE(r.printable);
  EXPECT_NEAR(r.volume, 1.0, 1e-9);
}

TEST(CheckMesh, IcosahedronExactVolumeAndArea) {
  Mesh m = make_icosahedron();
  ASSERT_EQ(m.triangles.size(), 20u);
  MeshCheckReport r = check_mesh(m);
  expect_clean_topology(r);
  EXPECT_TRUE(r.printable);
  EXPECT_EQ(r.euler, 2);
  EXPECT_EQ(r.component_reports[0].genus, 0);
  const double a = 2.0;
  EXPECT_NEAR(r.volume, 5.0 / 12.0 * (3 + std::sqrt(5.0)) * a * a * a, 1e-5);
  EXPECT_NEAR(r.area, 5.0 * std::sqrt(3.0) * a * a, 1e-5);
}

TEST(CheckMesh, TorusHasGenusOne) {
  const double R = 1.0, rr = 0.3;
  MeshCheckReport r = check_mesh(make_torus(48, 24, R, rr));
  expect_clean_topology(r);
  EXPECT_TRUE(r.printable);
  EXPECT_EQ(r.euler, 0);
  ASSERT_EQ(r.components, 1u);
  EXPECT_EQ(r.component_reports[0].genus, 1);
  // The inscribed polyhedron is slightly smaller than the smooth torus 2 pi^2 R r^2.
  const double smooth = 2 * std::numbers::pi * std::numbers::pi * R * rr * rr;
  EXPECT_LT(r.volume, smooth);
  EXPECT_GT(r.volume, 0.97 * smooth);
}

TEST(CheckMesh, CubeMissingOneTriangleHasThreeBoundaryEdges) {
  Mesh m = make_cube();
  m.triangles.pop_back();
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.boundary_edges, 3u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  EXPECT_EQ(r.nonmanifold_vertices, 0u);
  EXPECT_EQ(r.misoriented_edges, 0u);
  EXPECT_FALSE(r.printable);
  EXPECT_EQ(r.euler, 1);  // a disk
  EXPECT_EQ(r.component_reports[0].boundary_edges, 3u);
  EXPECT_EQ(r.component_reports[0].genus, -1);
  EXPECT_TRUE(has_problem(r, "3 boundary edges (mesh is not closed)"));
}

TEST(CheckMesh, FlippedTriangleGivesMisorientedEdges) {
  Mesh m = make_cube();
  std::swap(m.triangles[5][1], m.triangles[5][2]);
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.misoriented_edges, 3u);
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  EXPECT_EQ(r.nonmanifold_vertices, 0u);
  EXPECT_FALSE(r.printable);
  EXPECT_EQ(r.component_reports[0].genus, -1);
  EXPECT_TRUE(has_problem(r, "misoriented"));
}

TEST(CheckMesh, TwoTetrahedraSharingAVertexAreNonManifold) {
  Mesh a = make_tetrahedron();
  // Point reflection through vertex 0 reverses orientation, so flip to stay outward.
  Mesh b = flipped(make_tetrahedron());
  for (auto& p : b.positions) p = {-p.x, -p.y, -p.z};
  Mesh m = concat(a, b);
  // Weld b's vertex 0 onto a's vertex 0 and drop it.
  for (auto& t : m.triangles)
    for (auto& v : t) {
      if (v == 4) v = 0;
      else if (v > 4) v -= 1;
    }
  m.positions.erase(m.positions.begin() + 4);
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.nonmanifold_vertices, 1u);
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  EXPECT_EQ(r.misoriented_edges, 0u);
  EXPECT_EQ(r.coincident_vertices, 0u);
  EXPECT_EQ(r.components, 2u);
  EXPECT_FALSE(r.printable);
  EXPECT_TRUE(has_problem(r, "non-manifold vert"));
  EXPECT_EQ(r.euler, 7 - 12 + 8);
  for (const auto& c : r.component_reports) {
    EXPECT_EQ(c.euler, 2);
    EXPECT_NEAR(c.volume, 1.0 / 6.0, 1e-12);
  }
}

TEST(CheckMesh, BowtieInsideOneComponentIsNonManifold) {
  // Two cubes touching at one corner and also joined by nothing else: one shared vertex.
  Mesh a = make_cube();
  Mesh b = make_cube(1.0f, {1.0f, 1.0f, 1.0f});
  Mesh m = concat(a, b);
  // b's vertex 0 (index 8) sits at a's vertex 7: weld it.
  for (auto& t : m.triangles)
    for (auto& v : t) {
      if (v == 8) v = 7;
      else if (v > 8) v -= 1;
    }
  m.positions.erase(m.positions.begin() + 8);
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.nonmanifold_vertices, 1u);
  EXPECT_EQ(r.components, 2u);
  EXPECT_FALSE(r.printable);
}

TEST(CheckMesh, ThreeTrianglesOnOneEdge) {
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}, {0, -1, 0}};
  m.triangles = {{0, 1, 2}, {1, 0, 3}, {1, 0, 4}};
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.nonmanifold_edges, 1u);
  EXPECT_EQ(r.boundary_edges, 6u);
  EXPECT_EQ(r.components, 1u);
  EXPECT_FALSE(r.printable);
  EXPECT_TRUE(has_problem(r, "1 non-manifold edge "));
}

TEST(CheckMesh, CoincidentVerticesAreReported) {
  // Two closed tetrahedra whose tips sit at the same point but are separate vertices.
  Mesh b = flipped(make_tetrahedron());
  for (auto& p : b.positions) p = {-p.x, -p.y, -p.z};  // b's vertex 0 is at -0.0: same point
  Mesh m = concat(make_tetrahedron(), b);
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.coincident_vertices, 1u);
  EXPECT_EQ(r.nonmanifold_vertices, 0u);
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.components, 2u);
  EXPECT_FALSE(r.printable);
  EXPECT_TRUE(has_problem(r, "1 coincident vertex"));
}

TEST(CheckMesh, CoincidentCountIsReferencedVerticesLessDistinctPositions) {
  // Random vertices on a coarse grid (many share a position, some at -0), random triangles
  // that leave some vertices unreferenced: the count must match a set-based oracle.
  std::uint64_t s = 12345;
  auto next = [&s] {
    s = s * 6364136223846793005ull + 1442695040888963407ull;
    return std::uint32_t(s >> 33);
  };
  Mesh m;
  for (int i = 0; i < 5000; ++i) {
    auto c = [&] { return float(int(next() % 7) - 3) * (next() % 2 ? 1.0f : -1.0f) * 0.5f; };
    m.positions.push_back({c(), c(), c()});
  }
  for (int i = 0; i < 3000; ++i) m.triangles.push_back({next() % 4000, next() % 4000, next() % 4000});
  std::vector<char> used(m.positions.size(), 0);
  for (const auto& t : m.triangles)
    for (std::uint32_t v : t) used[v] = 1;
  std::set<std::array<float, 3>> distinct;
  std::size_t referenced = 0;
  for (std::size_t v = 0; v < m.positions.size(); ++v)
    if (used[v]) {
      ++referenced;
      const Vec3f& p = m.positions[v];
      distinct.insert({p.x + 0.0f, p.y + 0.0f, p.z + 0.0f});  // -0 + 0 is +0
    }
  ASSERT_LT(distinct.size(), referenced);
  EXPECT_EQ(check_mesh(m).coincident_vertices, referenced - distinct.size());
}

TEST(CheckMesh, ZeroAreaAndRepeatedIndexTrianglesAreDegenerate) {
  Mesh m = make_tetrahedron();
  m.positions.push_back({0.5f, 0.0f, 0.0f});  // on edge 0-1
  m.triangles.push_back({0, 1, 4});           // collinear: zero area
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.degenerate_triangles, 1u);
  EXPECT_FALSE(r.printable);
  EXPECT_TRUE(has_problem(r, "1 degenerate triangle"));

  Mesh m2 = make_tetrahedron();
  m2.triangles.push_back({1, 1, 2});
  MeshCheckReport r2 = check_mesh(m2);
  EXPECT_EQ(r2.degenerate_triangles, 1u);
  // The repeated-index triangle is left out of the topology: the rest is a clean tetrahedron.
  EXPECT_EQ(r2.boundary_edges, 0u);
  EXPECT_EQ(r2.nonmanifold_edges, 0u);
  EXPECT_EQ(r2.euler, 2);
  EXPECT_FALSE(r2.printable);
}

TEST(CheckMesh, InsideOutCubeIsNotPrintable) {
  MeshCheckReport r = check_mesh(flipped(make_cube()));
  expect_clean_topology(r);
  EXPECT_DOUBLE_EQ(r.volume, -1.0);
  EXPECT_FALSE(r.oriented_outward);
  EXPECT_FALSE(r.printable);
  EXPECT_EQ(r.component_reports[0].genus, 0);  // topology is still a sphere
  EXPECT_TRUE(has_problem(r, "non-positive volume"));
}

TEST(CheckMesh, OneInsideOutComponentSpoilsOrientation) {
  Mesh m = concat(make_cube(), flipped(make_cube(1.0f, {3, 0, 0})));
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.components, 2u);
  EXPECT_FALSE(r.oriented_outward);
  EXPECT_FALSE(r.printable);
  EXPECT_NEAR(r.volume, 0.0, 1e-12);
}

TEST(CheckMesh, UnreferencedVerticesAreReportedButDoNotFail) {
  Mesh m = make_cube();
  m.positions.push_back({5, 5, 5});
  m.positions.push_back({0, 0, 0});  // also coincides with vertex 0 but is unused
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.unreferenced_vertices, 2u);
  EXPECT_EQ(r.coincident_vertices, 0u);
  EXPECT_EQ(r.vertices, 10u);
  EXPECT_EQ(r.euler, 2);
  EXPECT_TRUE(r.printable);
}

TEST(CheckMesh, EmptyMeshIsNotPrintable) {
  MeshCheckReport r = check_mesh(Mesh{});
  EXPECT_FALSE(r.printable);
  EXPECT_EQ(r.components, 0u);
  EXPECT_TRUE(has_problem(r, "empty"));
}

TEST(CheckMesh, ComponentsAreListedLargestFirst) {
  Mesh m = concat(make_tetrahedron(), make_torus(8, 6));
  m = concat(m, make_cube(1.0f, {5, 5, 5}));
  MeshCheckReport r = check_mesh(m);
  ASSERT_EQ(r.components, 3u);
  EXPECT_TRUE(r.printable);
  EXPECT_EQ(r.component_reports[0].triangles, 96u);
  EXPECT_EQ(r.component_reports[0].genus, 1);
  EXPECT_EQ(r.component_reports[1].triangles, 12u);
  EXPECT_EQ(r.component_reports[2].triangles, 4u);
  EXPECT_EQ(r.euler, 2 + 0 + 2);
}

TEST(CheckMesh, OutOfRangeIndexThrows) {
  Mesh m = make_tetrahedron();
  m.triangles.push_back({0, 1, 9});
  EXPECT_THROW(check_mesh(m), Error);
}

TEST(CheckMesh, JsonHasEveryField) {
  Mesh m = make_cube();
  m.triangles.pop_back();
  MeshCheckReport r = check_mesh(m);
  nlohmann::json j = nlohmann::json::parse(to_json(r));
  for (const char* k : {"vertices", "triangles", "components", "boundary_edges", "nonmanifold_edges",
                        "nonmanifold_vertices", "degenerate_triangles", "coincident_vertices",
                        "misoriented_edges", "unreferenced_vertices", "euler", "volume", "area",
                        "oriented_outward", "printable", "component_reports", "problems"})
    EXPECT_TRUE(j.contains(k)) << k;
  EXPECT_EQ(j["boundary_edges"].get<std::size_t>(), 3u);
  EXPECT_FALSE(j["printable"].get<bool>());
  ASSERT_TRUE(j["component_reports"].is_array());
  ASSERT_EQ(j["component_reports"].size(), 1u);
  for (const char* k : {"vertices", "triangles", "boundary_edges", "euler", "genus", "volume", "area"})
    EXPECT_TRUE(j["component_reports"][0].contains(k)) << k;
  EXPECT_EQ(j["problems"].size(), r.problems.size());
}

// Timing is printed, never asserted (the machines are shared; see BENCHMARKS.md).
TEST(CheckMesh, HighDegreeVerticesAreJudgedLikeAnyOther) {
  // A bipyramid over a 40-gon: both apexes have 40 edges, more than the checker's per-vertex
  // insertion sort handles (it falls back to a full sort), the equator vertices 4 each. The
  // apexes come first, so that their edges are filed under them (the smaller index).
  const int n = 40;
  Mesh m;
  const std::uint32_t top = 0, bottom = 1;
  m.positions.push_back({0, 0, 1});
  m.positions.push_back({0, 0, -1});
  for (int i = 0; i < n; ++i) {
    const double a = 2 * std::numbers::pi * i / n;
    m.positions.push_back({float(std::cos(a)), float(std::sin(a)), 0.0f});
  }
  for (std::uint32_t k = 0; k < std::uint32_t(n); ++k) {
    const std::uint32_t i = 2 + k, j = 2 + (k + 1) % n;
    m.triangles.push_back({i, j, top});
    m.triangles.push_back({j, i, bottom});
  }
  const MeshCheckReport r = check_mesh(m);
  expect_clean_topology(r);
  EXPECT_TRUE(r.printable);
  EXPECT_EQ(r.euler, 2);
  ASSERT_EQ(r.component_reports.size(), 1u);
  EXPECT_EQ(r.component_reports[0].genus, 0);
  // One apex triangle flipped: its three edges are used twice in the same direction.
  Mesh turned = m;
  std::swap(turned.triangles[6][0], turned.triangles[6][1]);
  EXPECT_EQ(check_mesh(turned).misoriented_edges, 3u);
  // A second copy of an apex triangle: three edges shared by three triangles.
  Mesh doubled = m;
  doubled.triangles.push_back(m.triangles[10]);
  EXPECT_EQ(check_mesh(doubled).nonmanifold_edges, 3u);
  // One apex triangle removed: a hole with three boundary edges.
  Mesh holed = m;
  holed.triangles.erase(holed.triangles.begin() + 4);
  EXPECT_EQ(check_mesh(holed).boundary_edges, 3u);
}

TEST(CheckMesh, OnlyRepeatedIndexTrianglesLeaveNoTopology) {
  // No triangle with three distinct corners: no half-edges at all (the fuzzers' meshes that
  // made the per-vertex sort offset a null pointer, under UBSan).
  Mesh m = make_tetrahedron();
  for (auto& t : m.triangles) t[2] = t[1];
  const MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.degenerate_triangles, m.triangles.size());
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.components, 0u);
  EXPECT_FALSE(r.printable);
}

TEST(CheckMesh, LargeMeshIsThreadCountIndependent) {
  Mesh m = make_torus(1000, 500);  // 1 M triangles
  auto t0 = std::chrono::steady_clock::now();
  MeshCheckReport r = check_mesh(m);
  double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  EXPECT_TRUE(r.printable);
  EXPECT_EQ(r.component_reports[0].genus, 1);
  std::printf("[ timing   ] check_mesh: %.3f s for 1 M triangles\n", s);
  std::string one;
  {
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, 1);
    one = to_json(check_mesh(m));
  }
  EXPECT_EQ(one, to_json(r));
}
