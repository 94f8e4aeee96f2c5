// The checker and readers on real meshes from ../shared/data (skipped when absent). Expected
// topology comes from the data's own documentation (DATA.md), not from a previous run.
#include <gtest/gtest.h>

#include "common/test_util.hpp"
#include "scanforge/mesh.hpp"

using namespace scanforge;

namespace {
void expect_closed_genus(const MeshCheckReport& r, long long genus) {
  EXPECT_EQ(r.boundary_edges, 0u);
  EXPECT_EQ(r.nonmanifold_edges, 0u);
  EXPECT_EQ(r.nonmanifold_vertices, 0u);
  EXPECT_EQ(r.misoriented_edges, 0u);
  EXPECT_EQ(r.components, 1u);
  ASSERT_FALSE(r.component_reports.empty());
  EXPECT_EQ(r.component_reports[0].genus, genus);
  EXPECT_EQ(r.euler, 2 - 2 * genus);
  EXPECT_TRUE(r.oriented_outward) << to_json(r);
  EXPECT_GT(r.volume, 0);
}
}  // namespace

TEST(SharedMeshes, SpotIsClosedGenusZero) {
  SF_REQUIRE_SHARED(p, "meshes/spot.obj");
  Mesh m = read_mesh(p);
  MeshCheckReport r = check_mesh(m);
  expect_closed_genus(r, 0);
  EXPECT_TRUE(r.printable) << to_json(r);
}

TEST(SharedMeshes, BunnyIsClosedGenusZero) {
  SF_REQUIRE_SHARED(p, "meshes/bunny.off");
  Mesh m = read_mesh(p);
  EXPECT_EQ(m.positions.size(), 3485u);  // DATA.md
  MeshCheckReport r = check_mesh(m);
  expect_closed_genus(r, 0);
  EXPECT_TRUE(r.printable) << to_json(r);
}

TEST(SharedMeshes, FertilityIsClosedGenusFour) {
  SF_REQUIRE_SHARED(p, "meshes/fertility.off");
  MeshCheckReport r = check_mesh(read_mesh(p));
  expect_closed_genus(r, 4);
  EXPECT_TRUE(r.printable) << to_json(r);
}

TEST(SharedMeshes, RawBunnyScanIsOpen) {
  SF_REQUIRE_SHARED(p, "meshes/stanford-bunny-raw-open.obj");
  Mesh m = read_mesh(p);
  EXPECT_EQ(m.positions.size(), 35947u);  // DATA.md
  MeshCheckReport r = check_mesh(m);
  EXPECT_EQ(r.boundary_edges, 223u);      // DATA.md
  EXPECT_FALSE(r.printable);
  EXPECT_NE(to_json(r).find("not closed"), std::string::npos);
}

TEST(SharedMeshes, RoundTripThroughEveryFormatKeepsTheCheck) {
  SF_REQUIRE_SHARED(p, "meshes/fertility.off");
  Mesh m = read_mesh(p);
  MeshCheckReport ref = check_mesh(m);
  sftest::TempDir dir("sf-mesh-shared");
  for (const char* name : {"f.stl", "f.obj", "f.ply", "f.off"}) {
    SCOPED_TRACE(name);
    write_mesh(dir / name, m);
    Mesh back = read_mesh(dir / name);
    MeshCheckReport r = check_mesh(back);
    EXPECT_EQ(r.triangles, ref.triangles);
    EXPECT_EQ(r.vertices, ref.vertices);
    EXPECT_EQ(r.euler, ref.euler);
    EXPECT_EQ(r.printable, ref.printable);
    EXPECT_DOUBLE_EQ(r.volume, ref.volume);
  }
}
