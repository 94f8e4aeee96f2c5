// Incomplete coverage: surfaces leaving the volume (flat caps), one-sided observation, the
// TSDF band of a fully observed object (no inner shell), untouched blocks, exact zeros, the
// no-surface error and small-component cleanup.
#include <gtest/gtest.h>

#include <cstring>
#include <numbers>
#include <random>

#include "extract/extract_cpu.hpp"
#include "extract/extract_fixtures.hpp"

namespace {

using namespace scanforge;
using namespace sfx;
constexpr double kPi = std::numbers::pi;

/// Volume of the part of a ball (radius r) on the centre's side of a plane at distance d.
double ball_minus_cap(double r, double d) {
  const double hc = r - d;
  return 4.0 / 3.0 * kPi * r * r * r - kPi * hc * hc * (3 * r - hc) / 3.0;
}

void expect_printable(const Mesh& m) {
  const MeshCheckReport rep = check_mesh(m);
  EXPECT_TRUE(rep.printable) << problems(rep);
  const MeshCheckReport mm = check_mesh(to_millimetres(m));
  EXPECT_TRUE(mm.printable) << "after conversion to mm: " << problems(mm);
}

bool same_mesh(const Mesh& a, const Mesh& b) {
  return a.positions.size() == b.positions.size() && a.triangles.size() == b.triangles.size() &&
         a.normals.size() == b.normals.size() &&
         std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * sizeof(Vec3f)) == 0 &&
         std::memcmp(a.normals.data(), b.normals.data(), a.normals.size() * sizeof(Vec3f)) == 0 &&
         std::memcmp(a.triangles.data(), b.triangles.data(), a.triangles.size() * sizeof(a.triangles[0])) == 0;
}

/// Weight 0 (never observed) for every voxel with z index below kc.
void unobserve_layers_below(TsdfVolume& vol, int kc) {
  const VolumeGeometry& g = vol.geometry();
  for (int k = 0; k < kc; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) vol.at(i, j, k).weight = 0.0f;
}

TEST(ExtractCoverage, SphereCrossingTheBoundaryIsClosedByAFlatCap) {
  const double h = 0.002, r = 20 * h;
  const VolumeGeometry g = make_geometry(40, 48, 48, h, {0.1, 0.2, 0.3});
  const Vec3d c = voxel_centre(g, 6, 24, 24) + Vec3d{0.0003, 0.0002, -0.0004};  // 6.15 voxels inside
  const TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) { return sphere_sdf(p, c, r); });
  ExtractParams p;
  p.support_face = 0;
  p.min_weight = 0.5f;
  const ExtractResult res = extract_surface_cpu(vol, p);
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 2);
  // The cap is exactly the plane half a voxel outside the -x face.
  const float cap_x = float(g.origin_m.x - 0.5 * h);
  std::size_t on_cap = 0;
  for (const Vec3f& q : res.mesh.positions)
    if (q.x < g.origin_m.x) {
      EXPECT_EQ(q.x, cap_x);
      ++on_cap;
    }
  EXPECT_GT(on_cap, 100u);
  // Its area: the disc cut from the sphere near that plane, less or more one voxel of rim.
  const double d = c.x - (g.origin_m.x - 0.5 * h);
  const double rho = std::sqrt(r * r - d * d);
  EXPECT_GT(res.stats.area_closed_box_m2, kPi * (rho - 2 * h) * (rho - 2 * h));
  EXPECT_LT(res.stats.area_closed_box_m2, kPi * (rho + h) * (rho + h));
  EXPECT_EQ(res.stats.area_base_m2, res.stats.area_closed_box_m2);  // only the -x face is cut
  EXPECT_EQ(res.stats.area_closed_unobserved_m2, 0.0);
  EXPECT_NEAR(rep.volume / ball_minus_cap(r, d), 1.0, 0.015);
  expect_printable(res.mesh);
  // Another support face: the same cap is not a base.
  p.support_face = 4;
  EXPECT_EQ(extract_surface_cpu(vol, p).stats.area_base_m2, 0.0);
}

TEST(ExtractCoverage, SphereObservedFromOneSideIsClosed) {
  const double h = 0.002, r = 20 * h;
  const VolumeGeometry g = make_geometry(48, 48, 48, h, {-0.047, -0.047, -0.047});
  const Vec3d c{0.0003, -0.0004, 0.0002};
  TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) { return sphere_sdf(p, c, r); });
  const int kc = 24;  // voxels below this layer were never seen
  unobserve_layers_below(vol, kc);
  ExtractParams p;
  p.min_weight = 0.5f;
  const ExtractResult res = extract_surface_cpu(vol, p);
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 2);
  EXPECT_GT(res.stats.area_closed_unobserved_m2, 0.0);
  EXPECT_EQ(res.stats.area_closed_box_m2, 0.0);
  // Closed half a voxel below the first observed layer (deep inside, t = 1/2).
  const double z_cap = voxel_centre(g, 0, 0, kc).z - 0.5 * h;
  EXPECT_NEAR(rep.volume / ball_minus_cap(r, z_cap - c.z), 1.0, 0.03);
  expect_printable(res.mesh);
}

// What placed each vertex: a sphere cut by the -x face of the box, its lower half (z below the
// centre layer) never observed. Every vertex left of the box face is the cut, every vertex
// the policy placed lies in the unobserved half, the observed half is measured, and asking for
// the evidence changes nothing of the mesh.
TEST(ExtractCoverage, VertexEvidenceSaysWhatPlacedEachVertex) {
  const double h = 0.002, r = 16 * h;
  const VolumeGeometry g = make_geometry(40, 48, 48, h, {0.1, 0.2, 0.3});
  const Vec3d c = voxel_centre(g, 8, 24, 24) + Vec3d{0.0003, 0.0002, -0.0004};
  TsdfVolume vol = sample_sdf(g, 4 * h, [&](Vec3d p) { return sphere_sdf(p, c, r); });
  const int kc = 24;
  unobserve_layers_below(vol, kc);
  ExtractParams p;
  p.min_weight = 0.5f;
  const ExtractResult plain = extract_surface_cpu(vol, p);
  EXPECT_TRUE(plain.vertex_evidence.empty());
  p.vertex_evidence = true;
  const ExtractResult res = extract_surface_cpu(vol, p);
  EXPECT_TRUE(same_mesh(plain.mesh, res.mesh));
  ASSERT_EQ(res.vertex_evidence.size(), res.mesh.positions.size());
  const double z_first = voxel_centre(g, 0, 0, kc).z;  // the first observed layer
  std::size_t n[4] = {0, 0, 0, 0};
  for (std::size_t v = 0; v < res.mesh.positions.size(); ++v) {
    const Vec3f q = res.mesh.positions[v];
    const VertexEvidence e = res.vertex_evidence[v];
    ++n[int(e)];
    if (q.x < g.origin_m.x) {
      EXPECT_EQ(e, VertexEvidence::box) << "vertex " << v << " lies on the box cut";
      continue;
    }
    EXPECT_NE(e, VertexEvidence::box) << "vertex " << v << " is inside the box";
    if (q.z > z_first + h) {
      EXPECT_NE(e, VertexEvidence::unobserved) << "vertex " << v << " lies among observed voxels";
    }
    if (e == VertexEvidence::unobserved) {
      EXPECT_LT(q.z, z_first + 1e-9) << "vertex " << v;
    }
  }
  EXPECT_GT(n[int(VertexEvidence::measured)], 1000u);
  EXPECT_GT(n[int(VertexEvidence::unobserved)], 100u);
  EXPECT_GT(n[int(VertexEvidence::box)], 50u);
  // The observed surface of an analytic field is measured everywhere: no clamped value is
  // within a voxel of the zero crossing when the truncation spans four voxels.
  for (std::size_t v = 0; v < res.mesh.positions.size(); ++v)
    if (res.mesh.positions[v].z > z_first + h && res.mesh.positions[v].x > g.origin_m.x) {
      EXPECT_EQ(res.vertex_evidence[v], VertexEvidence::measured) << "vertex " << v;
    }
  // A solid seen from one side with its back assumed: a slab of -1 (what the occupied band
  // writes) against +1 is all inferred.
  TsdfVolume slab(make_geometry(20, 20, 20, h));
  for (int k = 0; k < 20; ++k)
    for (int j = 0; j < 20; ++j)
      for (int i = 0; i < 20; ++i)
        slab.at(i, j, k) = Voxel{(i >= 5 && i < 15 && j >= 5 && j < 15 && k >= 5 && k < 15) ? -1.0f : 1.0f, 1.0f};
  slab.mark_all_touched();
  const ExtractResult sr = extract_surface_cpu(slab, p);
  ASSERT_EQ(sr.vertex_evidence.size(), sr.mesh.positions.size());
  for (VertexEvidence e : sr.vertex_evidence) EXPECT_EQ(e, VertexEvidence::inferred);
  EXPECT_DOUBLE_EQ(sr.stats.area_inferred_m2, sr.stats.area_m2);
  EXPECT_EQ(sr.stats.area_closed_unobserved_m2, 0.0);
  // The analytic sphere's observed half adds nothing inferred; its closure is unobserved.
  EXPECT_GT(res.stats.area_closed_unobserved_m2, 0.0);
  EXPECT_LT(res.stats.area_inferred_m2, 0.05 * res.stats.area_m2);
}

TEST(ExtractCoverage, FullyObservedBandGivesOneSolidWithoutInnerShell) {
  // What integration leaves for an object seen from all sides: weights only within +-mu of
  // the surface. The unobserved interior is enclosed by the negative band and must become
  // solid: one shell, the sphere's volume, nothing closed against unobserved space.
  const double h = 0.002, r = 20 * h, mu = 3 * h;
  const VolumeGeometry g = make_geometry(56, 56, 56, h, {-0.055, -0.055, -0.055});
  const Vec3d c{0.0002, 0.0005, -0.0003};
  TsdfVolume band(g);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        const double d = sphere_sdf(voxel_centre(g, i, j, k), c, r);
        if (std::abs(d) <= mu) band.at(i, j, k) = Voxel{float(std::clamp(d / mu, -1.0, 1.0)), 1.0f};
      }
  band.mark_all_touched();
  ExtractParams p;
  p.min_weight = 0.5f;
  p.keep_all = true;  // an inner shell would show up as a second component
  const ExtractResult res = extract_surface_cpu(band, p);
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 2);
  EXPECT_NEAR(rep.volume / (4.0 / 3.0 * kPi * r * r * r), 1.0, 0.01);
  EXPECT_EQ(res.stats.area_closed_unobserved_m2, 0.0);
  expect_printable(res.mesh);
  // The same volume with the blocks that hold no band voxel left untouched (as integration
  // leaves them): block-level labelling must give the same bytes.
  TsdfVolume sparse = band;
  auto& touched = sparse.touched_blocks();
  std::fill(touched.begin(), touched.end(), 0);
  std::size_t untouched = g.block_count();
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i)
        if (sparse.at(i, j, k).weight > 0) {
          auto& t = touched[std::size_t(i / 8) + std::size_t(g.bx()) * (j / 8 + std::size_t(g.by()) * (k / 8))];
          untouched -= t == 0;
          t = 1;
        }
  EXPECT_GT(untouched, 0u);
  const ExtractResult res2 = extract_surface_cpu(sparse, p);
  EXPECT_TRUE(same_mesh(res.mesh, res2.mesh));
}

TEST(ExtractCoverage, EnclosedVoidsAreFilled) {
  // An observed hollow ball (shell between radii 12 and 20 voxels, air inside) with a small
  // solid ball floating in the cavity. The cavity's surface would be a separate shell wound
  // inward (negative volume, not printable as meant): it is filled, island included.
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(48, 48, 48, h, {-0.047, -0.047, -0.047});
  const Vec3d c{0.0003, 0.0001, -0.0002};
  const double r_out = 20 * h, r_in = 12 * h;
  for (bool island : {false, true}) {
    const TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) {
      const double d = norm(p - c);
      double s = std::max(d - r_out, r_in - d);
      if (island) s = std::min(s, d - 4 * h);
      return s;
    });
    ExtractParams p;
    p.keep_all = true;
    p.min_weight = 0.5f;
    const ExtractResult res = extract_surface_cpu(vol, p);
    const MeshCheckReport rep = check_mesh(res.mesh);
    EXPECT_TRUE(rep.printable) << problems(rep);
    EXPECT_EQ(rep.components, 1u);
    EXPECT_NEAR(rep.volume / (4.0 / 3.0 * kPi * r_out * r_out * r_out), 1.0, 0.01);
    EXPECT_EQ(crossed_edges(reference_field(vol, 0.5f)), check_vertex_placement(res.mesh, g).on_edges);
  }
}

TEST(ExtractCoverage, SeenEmptyBlocksAreOutside) {
  // A solid block of observed inside voxels filling the volume, except a column of untouched
  // blocks through it. Unobserved, the column votes inside (its sides touch the solid, only its
  // ends the boundary) and the volume is all inside. Marked seen empty by space carving, it is
  // outside: a square tunnel through a solid whose outer faces are closed by the box caps.
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(24, 24, 24, h, {0.0, 0.0, 0.0});
  TsdfVolume vol(g);
  for (std::size_t n = 0; n < vol.size(); ++n) vol.data()[n] = Voxel{-1.0f, 1.0f};
  auto& touched = vol.touched_blocks();
  std::fill(touched.begin(), touched.end(), 1);
  for (int bz = 0; bz < g.bz(); ++bz) {
    const std::size_t b = 1 + std::size_t(g.bx()) * (1 + std::size_t(g.by()) * bz);
    touched[b] = 0;  // its memory still says -1: untouched blocks are (1, 0) regardless
  }
  ExtractParams p;
  p.min_weight = 0.5f;
  try {
    extract_surface_cpu(vol, p);
    ADD_FAILURE() << "expected no_surface";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::no_surface);
  }
  for (int bz = 0; bz < g.bz(); ++bz) vol.free_blocks()[1 + std::size_t(g.bx()) * (1 + std::size_t(g.by()) * bz)] = 1;
  const ExtractResult res = extract_surface_cpu(vol, p);
  const MeshCheckReport rep = check_mesh(res.mesh);
  ASSERT_TRUE(rep.printable) << problems(rep);
  EXPECT_EQ(rep.components, 1u);
  EXPECT_EQ(rep.euler, 0);  // genus 1
  EXPECT_EQ(res.stats.area_closed_unobserved_m2, 0.0);
  EXPECT_GT(res.stats.area_closed_box_m2, 0.0);
  EXPECT_EQ(crossed_edges(reference_field(vol, 0.5f)), check_vertex_placement(res.mesh, g).on_edges);
}

TEST(ExtractCoverage, FieldsWithExactZerosArePrintable) {
  const double h = 0.001;
  const VolumeGeometry g = make_geometry(16, 16, 16, h, {-0.3, 0.7, 1.1});
  // (a) Integer planes through grid points: many values exactly 0 (outside by the zero rule).
  for (int plane = 0; plane < 4; ++plane) {
    TsdfVolume vol(g);
    for (int k = 0; k < 16; ++k)
      for (int j = 0; j < 16; ++j)
        for (int i = 0; i < 16; ++i) {
          int s = 0;
          switch (plane) {
            case 0: s = i - 7; break;
            case 1: s = i + j - 15; break;
            case 2: s = i + 2 * j - 3 * k - 4; break;
            default: s = (i - 8) * (j - 7);  // two planes crossing: a saddle of zeros
          }
          vol.at(i, j, k) = Voxel{std::clamp(0.25f * float(s), -1.0f, 1.0f), 1.0f};
        }
    vol.mark_all_touched();
    ExtractParams p;
    p.keep_all = true;
    p.min_weight = 0.0f;
    const ExtractResult res = extract_surface_cpu(vol, p);
    SCOPED_TRACE("plane " + std::to_string(plane));
    expect_printable(res.mesh);
    const VertexPlacement vp = check_vertex_placement(res.mesh, g);
    EXPECT_TRUE(vp.ok) << vp.message;
    EXPECT_EQ(vp.on_edges, crossed_edges(reference_field(vol, 0.0f)));
  }
  // (b) Values in {-1, 0, 1} only, and in {-0.5, 0, 0.5}: zeros everywhere.
  std::mt19937 rng(12345);
  for (int trial = 0; trial < 20; ++trial) {
    TsdfVolume vol(g);
    for (std::size_t n = 0; n < vol.size(); ++n)
      vol.data()[n] = Voxel{0.5f * float(int(rng() % 3) - 1) * (trial % 2 ? 1.0f : 2.0f), 1.0f};
    vol.mark_all_touched();
    ExtractParams p;
    p.keep_all = true;
    p.min_weight = 1.0f;
    const ExtractResult res = extract_surface_cpu(vol, p);
    SCOPED_TRACE("trial " + std::to_string(trial));
    expect_printable(res.mesh);
    const VertexPlacement vp = check_vertex_placement(res.mesh, g);
    EXPECT_TRUE(vp.ok) << vp.message;
  }
}

TEST(ExtractCoverage, AllInsideOrAllOutsideIsNoSurface) {
  const VolumeGeometry g = make_geometry(20, 9, 17, 0.003, {1, 2, 3});
  auto expect_no_surface = [](const TsdfVolume& vol, float min_weight) {
    ExtractParams p;
    p.min_weight = min_weight;
    try {
      extract_surface_cpu(vol, p);
      ADD_FAILURE() << "expected no_surface";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::no_surface) << e.what();
      EXPECT_EQ(std::string(e.what()).rfind("no surface found: ", 0), 0u) << e.what();
    }
  };
  TsdfVolume fresh(g);  // (1, 0) everywhere, untouched
  expect_no_surface(fresh, 1.0f);
  expect_no_surface(fresh, 0.0f);
  fresh.mark_all_touched();
  expect_no_surface(fresh, 1.0f);
  expect_no_surface(fresh, -1.0f);
  TsdfVolume inside(g);
  for (std::size_t n = 0; n < inside.size(); ++n) inside.data()[n] = Voxel{-0.7f, 2.0f};
  inside.mark_all_touched();
  expect_no_surface(inside, 1.0f);
  TsdfVolume zeros(g);  // exactly 0 is outside
  for (std::size_t n = 0; n < zeros.size(); ++n) zeros.data()[n] = Voxel{0.0f, 2.0f};
  zeros.mark_all_touched();
  expect_no_surface(zeros, 1.0f);
  // Observed inside everywhere except an unobserved pocket, which votes inside as well.
  inside.at(5, 4, 8).weight = 0.0f;
  expect_no_surface(inside, 1.0f);
}

TEST(ExtractCoverage, InvalidParametersAreRejected) {
  const VolumeGeometry g = make_geometry(4, 4, 4, 0.01);
  TsdfVolume vol(g);
  ExtractParams p;
  p.min_weight = std::numeric_limits<float>::quiet_NaN();
  try {
    extract_surface_cpu(vol, p);
    ADD_FAILURE() << "expected invalid_input";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
  }
}

TEST(ExtractCoverage, SmallComponentsAreDroppedUnlessKeepAll) {
  const double h = 0.002;
  const VolumeGeometry g = make_geometry(40, 40, 40, h, {-0.039, -0.039, -0.039});
  const TsdfVolume vol = sample_sdf(g, 3 * h, [&](Vec3d p) {
    return std::min(sphere_sdf(p, {-0.01, 0, 0}, 0.02), sphere_sdf(p, {0.03, 0.03, 0.03}, 0.003));
  });
  ExtractParams p;
  p.min_weight = 0.5f;
  const ExtractResult dropped = extract_surface_cpu(vol, p);
  EXPECT_EQ(dropped.stats.components_kept, 1u);
  EXPECT_EQ(dropped.stats.components_dropped, 1u);
  EXPECT_GT(dropped.stats.triangles_dropped, 0u);
  p.keep_all = true;
  const ExtractResult all = extract_surface_cpu(vol, p);
  EXPECT_EQ(all.stats.components_kept, 2u);
  EXPECT_EQ(all.stats.components_dropped, 0u);
  EXPECT_EQ(all.stats.triangles, dropped.stats.triangles + dropped.stats.triangles_dropped);
  const MeshCheckReport r1 = check_mesh(dropped.mesh), r2 = check_mesh(all.mesh);
  EXPECT_TRUE(r1.printable) << problems(r1);
  EXPECT_TRUE(r2.printable) << problems(r2);
  EXPECT_EQ(r1.components, 1u);
  EXPECT_EQ(r2.components, 2u);
  // Dropping keeps the vertex order: the kept mesh is a prefix-order subsequence.
  EXPECT_EQ(r1.vertices, dropped.mesh.positions.size());
  EXPECT_EQ(r1.unreferenced_vertices, 0u);
}

}  // namespace
