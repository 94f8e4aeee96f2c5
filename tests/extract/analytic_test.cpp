// Extraction of analytic signed distance fields: topology (Euler characteristic, genus),
// enclosed volume against the closed-form value, normals against the analytic gradient, and
// the printability guarantee on each.
#include <gtest/gtest.h>

#include <numbers>

#include "extract/extract_cpu.hpp"
#include "extract/extract_fixtures.hpp"

namespace {

using namespace scanforge;
using namespace sfx;
constexpr double kPi = std::numbers::pi;

ExtractParams keep_everything() {
  ExtractParams p;
  p.keep_all = true;
  p.min_weight = 0.5f;
  return p;
}

// Independent oracle on a fully observed volume: with keep_all, exactly one vertex per crossed
// grid edge (plus cell-centre vertices), none on a grid point, none twice on an edge.
void expect_one_vertex_per_crossed_edge(const TsdfVolume& vol, const ExtractResult& r, float min_weight) {
  const ReferenceField ref = reference_field(vol, min_weight);
  const VertexPlacement vp = check_vertex_placement(r.mesh, vol.geometry());
  ASSERT_TRUE(vp.ok) << vp.message;
  EXPECT_EQ(vp.on_edges, crossed_edges(ref));
}

void expect_printable(const Mesh& m) {
  const MeshCheckReport rep = check_mesh(m);
  EXPECT_TRUE(rep.printable) << problems(rep);
  const MeshCheckReport mm = check_mesh(to_millimetres(m));
  EXPECT_TRUE(mm.printable) << "after conversion to mm: " << problems(mm);
}

TEST(ExtractAnalytic, SphereIsGenusZeroWithAccurateVolume) {
  // r = 20 voxels. Vertices come from linear interpolation of the exact distance along grid
  // edges (error O(h^2 / r)), and flat triangles of size ~h cut chords of depth ~h^2 / (8 r):
  // the relative volume error is of order 3 (h / r)^2 / 8 ~ 0.1 % here; 1 % leaves margin.
  const double h = 0.002, r = 0.040, mu = 3 * h;
  const VolumeGeometry g = make_geometry(48, 48, 48, h, {-0.047, -0.047, -0.047});
  const Vec3d c{0.0003, -0.0007, 0.0011};  // off the grid's symmetry
  const TsdfVolume vol = sample_sdf(g, mu, [&](Vec3d p) { return sphere_sdf(p, c, r); });
  const ExtractResult res = extract_surface_cpu(vol, keep_everything());
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 2);
  const double exact = 4.0 / 3.0 * kPi * r * r * r;
  EXPECT_NEAR(rep.volume / exact, 1.0, 0.01);
  EXPECT_NEAR(res.stats.area_m2, rep.area, 1e-9 * rep.area);
  EXPECT_EQ(res.stats.vertices, res.mesh.positions.size());
  EXPECT_EQ(res.stats.triangles, res.mesh.triangles.size());
  EXPECT_EQ(res.stats.area_closed_box_m2, 0.0);
  EXPECT_EQ(res.stats.area_closed_unobserved_m2, 0.0);
  EXPECT_GT(res.stats.cells_visited, 0u);
  expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
  expect_printable(res.mesh);
  // Normals: unit, and within a few degrees of the analytic radial direction.
  ASSERT_EQ(res.mesh.normals.size(), res.mesh.positions.size());
  double worst = 1.0;
  for (std::size_t i = 0; i < res.mesh.positions.size(); ++i) {
    const Vec3d n = to_d(res.mesh.normals[i]);
    EXPECT_NEAR(norm(n), 1.0, 1e-5);
    worst = std::min(worst, dot(n, normalized(to_d(res.mesh.positions[i]) - c)));
  }
  EXPECT_GT(worst, std::cos(5.0 * kPi / 180.0));
}

TEST(ExtractAnalytic, TorusHasEulerZero) {
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(56, 56, 24, h, {-0.055, -0.055, -0.023});
  const TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) { return torus_sdf(p, {0.0004, 0.0002, 0.0003}, 0.032, 0.011); });
  const ExtractResult res = extract_surface_cpu(vol, keep_everything());
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 0);
  const double exact = 2 * kPi * kPi * 0.032 * 0.011 * 0.011;  // 2 pi^2 R r^2
  EXPECT_NEAR(rep.volume / exact, 1.0, 0.02);  // tube radius only 5.5 voxels
  expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
  expect_printable(res.mesh);
}

TEST(ExtractAnalytic, SlabWithTwoHolesHasGenusTwo) {
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(52, 32, 20, h, {-0.051, -0.031, -0.019});
  auto sdf = [](Vec3d p) {
    const double slab = box_sdf(p, {-0.04, -0.02, -0.01}, {0.04, 0.02, 0.01});
    const double c1 = std::hypot(p.x + 0.018, p.y) - 0.008;
    const double c2 = std::hypot(p.x - 0.018, p.y) - 0.008;
    return std::max(slab, std::max(-c1, -c2));
  };
  const TsdfVolume vol = sample_sdf(g, 3 * h, sdf);
  const ExtractResult res = extract_surface_cpu(vol, keep_everything());
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, -2);
  ASSERT_EQ(rep.component_reports.size(), 1u);
  EXPECT_EQ(rep.component_reports[0].genus, 2);
  const double exact = 0.08 * 0.04 * 0.02 - 2 * kPi * 0.008 * 0.008 * 0.02;
  EXPECT_NEAR(rep.volume / exact, 1.0, 0.03);  // sharp edges are bevelled by up to ~h
  expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
  expect_printable(res.mesh);
}

TEST(ExtractAnalytic, TwoTouchingSpheresAreClosedWhateverTheContact) {
  // Tangent at a grid point, between grid points, slightly overlapping, slightly apart.
  const double h = 0.002, r = 0.012;
  const VolumeGeometry g = make_geometry(36, 20, 20, h, {-0.035, -0.019, -0.019});
  for (double gap_vox : {-0.3, -0.01, 0.0, 0.01, 0.2, 0.5}) {
    for (double shift_vox : {0.0, 0.25, 0.5}) {
      const Vec3d c1{-r - 0.5 * gap_vox * h + shift_vox * h, 0, 0};
      const Vec3d c2{r + 0.5 * gap_vox * h + shift_vox * h, 0, 0};
      const TsdfVolume vol = sample_sdf(g, 2 * h, [&](Vec3d p) {
        return std::min(sphere_sdf(p, c1, r), sphere_sdf(p, c2, r));
      });
      const ExtractResult res = extract_surface_cpu(vol, keep_everything());
      SCOPED_TRACE("gap " + std::to_string(gap_vox) + " shift " + std::to_string(shift_vox));
      const MeshCheckReport rep = check_mesh(res.mesh);
      EXPECT_TRUE(rep.printable) << problems(rep);
      EXPECT_GE(rep.components, 1u);
      EXPECT_LE(rep.components, 2u);
      EXPECT_EQ(rep.euler, 2 * (long long)rep.components);  // one or two spheres, no handles
      expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
      expect_printable(res.mesh);
    }
  }
}

TEST(ExtractAnalytic, PlateThinnerThanAVoxelIsClosed) {
  // One layer of inside voxels (tsdf -0.3) between outside layers (+0.3): a slab thinner than a
  // voxel, once inside the volume and once reaching through the -x and +x faces. Then a slab
  // three layers thick through the same faces, whose caps have an exact area.
  const double h = 0.001;
  for (int variant = 0; variant < 3; ++variant) {
    SCOPED_TRACE("variant " + std::to_string(variant));
    const VolumeGeometry g = make_geometry(14, 12, 9, h, {0.1, 0.2, 0.3});
    TsdfVolume vol(g);
    for (int k = 0; k < g.nz; ++k)
      for (int j = 0; j < g.ny; ++j)
        for (int i = 0; i < g.nx; ++i) {
          bool in = false;
          if (variant == 0) in = k == 4 && i >= 2 && i <= 11 && j >= 3 && j <= 8;
          if (variant == 1) in = k == 4 && j >= 2 && j <= 9;
          if (variant == 2) in = k >= 3 && k <= 5 && j >= 2 && j <= 9;
          vol.at(i, j, k) = Voxel{in ? -0.3f : 0.3f, 1.0f};
        }
    vol.mark_all_touched();
    ExtractParams p = keep_everything();
    p.support_face = 0;
    const ExtractResult res = extract_surface_cpu(vol, p);
    const MeshCheckReport rep = check_mesh(res.mesh);
    EXPECT_TRUE(rep.printable) << problems(rep);
    EXPECT_EQ(rep.components, 1u);
    EXPECT_EQ(rep.euler, 2);
    EXPECT_GT(rep.volume, 0.0);
    if (variant < 2) {
      // A single row of inside voxels on a face gives a rim of sloped triangles, no triangle
      // lying in the cap plane.
      EXPECT_EQ(res.stats.area_closed_box_m2, 0.0);
    } else {
      // Each cap: 7 x 2 cells whose four face corners are inside, each an h x h square on the
      // plane half a voxel outside the face.
      EXPECT_NEAR(res.stats.area_base_m2, 14 * h * h, 1e-3 * 14 * h * h);
      EXPECT_NEAR(res.stats.area_closed_box_m2, 28 * h * h, 1e-3 * 28 * h * h);
    }
    expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
    expect_printable(res.mesh);
  }
}

TEST(ExtractAnalytic, SingleVoxelBlobsAreSeparateClosedComponents) {
  // Isolated inside voxels, including pairs that touch only along a grid edge or at a grid
  // corner (the face decider and the interior rule keep them apart).
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(12, 12, 12, h, {0.5, -0.25, 0.125});
  TsdfVolume vol(g);
  for (int k = 0; k < 12; ++k)
    for (int j = 0; j < 12; ++j)
      for (int i = 0; i < 12; ++i) vol.at(i, j, k) = Voxel{1.0f, 1.0f};
  const int blobs[][3] = {{1, 1, 1}, {4, 1, 1}, {5, 2, 1}, {8, 8, 8}, {9, 9, 9}, {1, 8, 4}, {0, 5, 5}, {11, 11, 0}};
  for (const auto& b : blobs) vol.at(b[0], b[1], b[2]) = Voxel{-1.0f, 1.0f};
  vol.mark_all_touched();
  const ExtractResult res = extract_surface_cpu(vol, keep_everything());
  const MeshCheckReport rep = check_mesh(res.mesh);
  EXPECT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, std::size(blobs));
  EXPECT_EQ(rep.euler, 2 * (long long)std::size(blobs));
  EXPECT_EQ(res.stats.components_kept, std::size(blobs));
  EXPECT_GT(res.stats.ambiguous_faces, 0u);  // (4,1,1)-(5,2,1) share an ambiguous face
  expect_one_vertex_per_crossed_edge(vol, res, 0.5f);
  expect_printable(res.mesh);
  // Without keep_all the tiny blobs are below min_component_triangles: only the largest stays.
  ExtractParams p;
  const ExtractResult one = extract_surface_cpu(vol, p);
  EXPECT_EQ(one.stats.components_kept, 1u);
  EXPECT_EQ(one.stats.components_dropped, std::size(blobs) - 1);
  EXPECT_EQ(one.stats.triangles_dropped + one.stats.triangles, res.stats.triangles);
  EXPECT_TRUE(check_mesh(one.mesh).printable);
}

}  // namespace
