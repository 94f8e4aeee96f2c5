// scanforge compare on pairs with known answers: a box against itself moved by a known offset
// (closed-form mean, share within a threshold and Hausdorff), concentric spheres, a mesh against
// itself, and the same samples measured by an independent brute-force point-to-triangle
// distance over every triangle.
#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>

#include "common/test_util.hpp"
#include "scanforge/compare.hpp"
#include "scanforge/error.hpp"
#include "sim/sim_test_util.hpp"

namespace {
using namespace scanforge;

Mesh moved(Mesh m, Vec3d d) {
  for (auto& p : m.positions) p = to_f(to_d(p) + d);
  return m;
}

// Independent of sim::closest_point_on_triangle: the plane projection when it falls inside the
// triangle (barycentric signs), else the nearest of the three edges.
double brute_point_triangle(Vec3d p, Vec3d a, Vec3d b, Vec3d c) {
  auto seg = [&](Vec3d s, Vec3d e) {
    const Vec3d d = e - s;
    const double l2 = dot(d, d);
    double t = l2 > 0 ? dot(p - s, d) / l2 : 0;
    t = std::max(0.0, std::min(1.0, t));
    return norm(p - (s + d * t));
  };
  const Vec3d n = cross(b - a, c - a);
  const double n2 = dot(n, n);
  double best = std::min({seg(a, b), seg(b, c), seg(c, a)});
  if (n2 > 0) {
    const Vec3d q = p - n * (dot(p - a, n) / n2);
    const double w0 = dot(cross(b - q, c - q), n), w1 = dot(cross(c - q, a - q), n), w2 = dot(cross(a - q, b - q), n);
    if (w0 >= 0 && w1 >= 0 && w2 >= 0) best = std::min(best, norm(p - q));
  }
  return best;
}

double brute_distance(Vec3d p, const Mesh& m) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& t : m.triangles)
    best = std::min(best, brute_point_triangle(p, to_d(m.positions[t[0]]), to_d(m.positions[t[1]]),
                                               to_d(m.positions[t[2]])));
  return best;
}

TEST(Compare, BoxAgainstItselfMovedByAKnownOffset) {
  // A = [0, s]^3, B = A + (d, 0, 0). From A's samples to B:
  //   face x = 0: d;  face x = s: min(d, distance to the face's border);
  //   the four side faces: d - x for x < d, else 0.
  const double s = 0.1, d = 0.003;
  const Mesh A = simtest::box_mesh({0, 0, 0}, {s, s, s});
  const Mesh B = moved(A, {d, 0, 0});
  CompareOptions o;
  o.samples = 400000;
  const CompareReport r = compare_meshes(A, B, o);
  const double far_face = 4 * (s * d * d / 2 - 2 * d * d * d / 3) + d * (s - 2 * d) * (s - 2 * d);
  const double sides = 4 * s * (d * d / 2);
  const double expected_mean = (s * s * d + far_face + sides) / (6 * s * s);
  for (const DistanceStats* st : {&r.mesh_to_reference, &r.reference_to_mesh}) {  // symmetric by construction
    EXPECT_NEAR(st->mean, expected_mean, 0.01 * expected_mean);
    EXPECT_LE(st->max, d + 1e-7);
    EXPECT_GE(st->max, 0.999 * d);
    EXPECT_NEAR(st->area, 6 * s * s, 1e-7);  // float vertices
    ASSERT_EQ(st->within.size(), 3u);
    // Within 1 mm: the border strip of the far face and the side faces beyond x = d - 1 mm.
    const double t = 0.001;
    const double within1 = ((s * s - (s - 2 * t) * (s - 2 * t)) + 4 * s * (s - (d - t))) / (6 * s * s);
    EXPECT_NEAR(st->within[0], within1, 0.005);
    EXPECT_DOUBLE_EQ(st->within[2], 1.0);  // everything is within 5 mm
  }
  EXPECT_NEAR(r.hausdorff, d, 1e-5);
  EXPECT_NEAR(r.chamfer, expected_mean, 0.01 * expected_mean);
}

TEST(Compare, ConcentricSpheres) {
  // Icospheres of radius 10 and 10.3 cm: 3 mm apart everywhere up to the faceting (a few
  // hundredths of a millimetre at 20480 triangles).
  const Mesh inner = simtest::icosphere(5, 0.100), outer = simtest::icosphere(5, 0.103);
  CompareOptions o;
  o.samples = 50000;
  const CompareReport r = compare_meshes(outer, inner, o);
  for (const DistanceStats* st : {&r.mesh_to_reference, &r.reference_to_mesh}) {
    EXPECT_NEAR(st->mean, 0.003, 1e-4);
    EXPECT_NEAR(st->median, 0.003, 1e-4);
    EXPECT_NEAR(st->p95, 0.003, 1e-4);
    EXPECT_NEAR(st->rms, 0.003, 1e-4);
    EXPECT_EQ(st->within[0], 0.0);
    EXPECT_EQ(st->within[1], 0.0);
    EXPECT_EQ(st->within[2], 1.0);
  }
  EXPECT_NEAR(r.mesh_to_reference.signed_mean, +0.003, 1e-4) << "the outer sphere lies outside the inner";
  EXPECT_NEAR(r.reference_to_mesh.signed_mean, -0.003, 1e-4) << "the inner sphere lies inside the outer";
  EXPECT_NEAR(r.mesh_to_reference.area, 4 * M_PI * 0.103 * 0.103, 0.01 * 4 * M_PI * 0.103 * 0.103);
  EXPECT_EQ(r.fscore[2], 1.0);
  EXPECT_EQ(r.fscore[0], 0.0);
}

TEST(Compare, MeshAgainstItselfIsZero) {
  const Mesh m = simtest::icosphere(3, 0.07, {0.1, 0.8, -0.2}, 0.2);
  CompareOptions o;
  o.samples = 20000;
  const CompareReport r = compare_meshes(m, m, o);
  EXPECT_LT(r.hausdorff, 1e-9);
  for (double c : r.completeness) EXPECT_EQ(c, 1.0);
  for (double p : r.precision) EXPECT_EQ(p, 1.0);
}

TEST(Compare, AgreesWithBruteForceOnTheSameSamples) {
  // Two unrelated jittered spheres, one rotated and shifted: no structure to lean on.
  const Mesh a = simtest::icosphere(2, 0.05, {0, 0, 0}, 0.25, 3);
  Mesh b = simtest::icosphere(2, 0.045, {0.004, -0.002, 0.003}, 0.3, 9);
  CompareOptions o;
  o.samples = 3000;
  o.seed = 42;
  const CompareReport r = compare_meshes(a, b, o);
  // compare_meshes samples the mesh with stream 0 and the reference with stream 1.
  const auto pa = sample_surface(a, o.samples, o.seed, 0), pb = sample_surface(b, o.samples, o.seed, 1);
  auto check = [&](const std::vector<Vec3d>& pts, const Mesh& other, const DistanceStats& st) {
    std::vector<double> d;
    double sum = 0, sum2 = 0;
    for (const auto& p : pts) {
      d.push_back(brute_distance(p, other));
      sum += d.back();
      sum2 += d.back() * d.back();
    }
    std::sort(d.begin(), d.end());
    const double n = double(d.size());
    EXPECT_NEAR(st.mean, sum / n, 1e-12);
    EXPECT_NEAR(st.rms, std::sqrt(sum2 / n), 1e-12);
    EXPECT_NEAR(st.max, d.back(), 1e-12);
    EXPECT_NEAR(st.p95, d[std::size_t(std::ceil(0.95 * n)) - 1], 1e-12);
    const double share2 = double(std::upper_bound(d.begin(), d.end(), 0.002) - d.begin()) / n;
    EXPECT_NEAR(st.within[1], share2, 1e-12);
  };
  check(pa, b, r.mesh_to_reference);
  check(pb, a, r.reference_to_mesh);
  EXPECT_GT(r.mesh_to_reference.mean, 0.001);  // the pair really differs
}

TEST(Compare, SamplesAreUniformByAreaAndOnTheSurface) {
  // Two triangles, areas 1 and 3: a quarter of the samples fall on the first.
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 2, 0}, {5, 0, 1}, {8, 0, 1}, {5, 2, 1}};
  m.triangles = {{0, 1, 2}, {3, 4, 5}};
  std::vector<std::uint32_t> tri;
  const auto pts = sample_surface(m, 40000, 7, 0, &tri);
  std::size_t first = 0;
  double mean_x = 0;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    if (tri[i] == 0) {
      ++first;
      EXPECT_NEAR(pts[i].z, 0.0, 1e-12);
      EXPECT_GE(pts[i].x, -1e-12);
      EXPECT_GE(pts[i].y, -1e-12);
      EXPECT_LE(pts[i].x / 1.0 + pts[i].y / 2.0, 1 + 1e-12);
      mean_x += pts[i].x;
    } else {
      EXPECT_NEAR(pts[i].z, 1.0, 1e-12);
    }
  }
  EXPECT_NEAR(double(first) / 40000, 0.25, 0.01);
  EXPECT_NEAR(mean_x / double(first), 1.0 / 3.0, 0.01);  // the centroid: uniform inside the triangle
}

TEST(Compare, DeterministicForASeedAndAnyThreadCount) {
  const Mesh a = simtest::icosphere(3, 0.05, {}, 0.1, 1), b = simtest::icosphere(3, 0.05, {}, 0.1, 2);
  CompareOptions o;
  o.samples = 20000;
  const std::string j1 = compare_meshes(a, b, o).to_json();
  std::string j2;
  {
    tbb::task_arena one(1);
    one.execute([&] { j2 = compare_meshes(a, b, o).to_json(); });
  }
  EXPECT_EQ(j1, j2);
  o.seed = 2;
  const CompareReport r3 = compare_meshes(a, b, o);
  EXPECT_NE(j1, r3.to_json());
  CompareOptions o1;
  o1.samples = 20000;
  const CompareReport r1 = compare_meshes(a, b, o1);
  EXPECT_NEAR(r3.mesh_to_reference.mean, r1.mesh_to_reference.mean, 0.05 * r1.mesh_to_reference.mean);
}

TEST(Compare, ClipBoxAndVisibleReference) {
  const Mesh sphere = simtest::icosphere(4, 0.1);
  const Mesh bigger = simtest::icosphere(4, 0.102);
  CompareOptions o;
  o.samples = 40000;
  o.clip_box = Box3d{{-1, 0, -1}, {1, 1, 1}};  // the upper half only
  // The "visible" part of the reference: its upper-half triangles.
  Mesh upper = sphere;
  upper.triangles.clear();
  for (const auto& t : sphere.triangles)
    if (sphere.positions[t[0]].y > 0.05f && sphere.positions[t[1]].y > 0.05f && sphere.positions[t[2]].y > 0.05f)
      upper.triangles.push_back(t);
  o.visible_reference = upper;
  const CompareReport r = compare_meshes(bigger, sphere, o);
  EXPECT_NEAR(r.mesh_to_reference.area, 2 * M_PI * 0.102 * 0.102, 0.02 * 2 * M_PI * 0.102 * 0.102);
  EXPECT_NEAR(double(r.mesh_to_reference.samples) / 40000, 0.5, 0.01);
  ASSERT_TRUE(r.visible_reference_to_mesh.has_value());
  EXPECT_NEAR(r.visible_reference_to_mesh->mean, 0.002, 1e-4);
  ASSERT_EQ(r.completeness_visible.size(), 3u);
  EXPECT_EQ(r.completeness_visible[2], 1.0);
  const auto j = nlohmann::json::parse(r.to_json());
  EXPECT_NEAR(j["visible_reference_to_mesh"]["mean_mm"].get<double>(), 2.0, 0.1);
  EXPECT_EQ(j["completeness_visible"]["5mm"].get<double>(), 1.0);

  o.clip_box = Box3d{{5, 5, 5}, {6, 6, 6}};  // misses both
  EXPECT_THROW(compare_meshes(bigger, sphere, o), Error);
}

TEST(Compare, RejectsUnusableInput) {
  const Mesh m = simtest::icosphere(1, 1.0);
  EXPECT_THROW(compare_meshes(Mesh{}, m), Error);
  EXPECT_THROW(compare_meshes(m, Mesh{}), Error);
  Mesh flat;
  flat.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}};
  flat.triangles = {{0, 1, 2}};
  EXPECT_THROW(compare_meshes(flat, m), Error);
  Mesh bad = m;
  bad.triangles[0][0] = 12345;
  EXPECT_THROW(compare_meshes(bad, m), Error);
  CompareOptions o;
  o.samples = 10;
  EXPECT_THROW(compare_meshes(m, m, o), Error);
  o = {};
  o.thresholds = {0.001, -1};
  EXPECT_THROW(compare_meshes(m, m, o), Error);
}

TEST(CompareCli, JsonReportOfShiftedMeshes) {
  if (!std::filesystem::exists(sftest::cli_path())) GTEST_SKIP() << "CLI not built: " << sftest::cli_path();
  sftest::TempDir tmp("sf-compare");
  const Mesh a = simtest::icosphere(4, 0.08, {0, 0.8, 0});
  write_mesh(tmp / "a.ply", a);
  write_mesh(tmp / "b.ply", moved(a, {0, 0.0015, 0}));
  std::string out;
  const std::string cmd = sftest::cli_path().string() + " compare " + (tmp / "a.ply").string() + " " +
                          (tmp / "b.ply").string() + " --json --samples 20000";
  ASSERT_EQ(sftest::run_command(cmd, &out), 0) << out;
  const auto j = nlohmann::json::parse(out);
  EXPECT_LE(j["hausdorff_mm"].get<double>(), 1.5 + 1e-3);
  EXPECT_GT(j["hausdorff_mm"].get<double>(), 1.4);
  EXPECT_GT(j["mesh_to_reference"]["mean_mm"].get<double>(), 0.5);
  EXPECT_LT(j["mesh_to_reference"]["mean_mm"].get<double>(), 1.5);
  EXPECT_EQ(j["completeness"]["2mm"].get<double>(), 1.0);
  // The same, in millimetres: identical shares.
  write_mesh(tmp / "a_mm.stl", transformed(a, Rigid3d::identity(), 1000.0));
  write_mesh(tmp / "b_mm.stl", transformed(moved(a, {0, 0.0015, 0}), Rigid3d::identity(), 1000.0));
  std::string out_mm;
  ASSERT_EQ(sftest::run_command(sftest::cli_path().string() + " compare " + (tmp / "a_mm.stl").string() + " " +
                                    (tmp / "b_mm.stl").string() + " --json --samples 20000 --units mm",
                                &out_mm),
            0)
      << out_mm;
  const auto k = nlohmann::json::parse(out_mm);
  EXPECT_NEAR(k["mesh_to_reference"]["mean_mm"].get<double>(), j["mesh_to_reference"]["mean_mm"].get<double>(), 0.01);
  // Errors: a missing file, a bad clip box.
  EXPECT_EQ(sftest::run_command(sftest::cli_path().string() + " compare " + (tmp / "nope.ply").string() + " " +
                                    (tmp / "b.ply").string(),
                                &out),
            2)
      << out;
  EXPECT_EQ(sftest::run_command(sftest::cli_path().string() + " compare " + (tmp / "a.ply").string() + " " +
                                    (tmp / "b.ply").string() + " --clip-box 1,2,3",
                                &out),
            2)
      << out;
}

}  // namespace

namespace {
using namespace scanforge;

// The acceptance asks that `compare` agree with an independent distance computation: Open3D's
// RaycastingScene.compute_distance (Debian's python3-open3d, run with /usr/bin/python3) on the
// very samples compare_meshes draws, for a real mesh (Spot) against a warped, shifted copy of
// itself. Skipped, visibly, when python3-open3d is not installed.
TEST(Compare, AgreesWithOpen3dRaycastingDistance) {
  const std::string py = "/usr/bin/python3";
  if (sftest::run_command(py + " -c 'import open3d' >/dev/null 2>&1") != 0)
    GTEST_SKIP() << "python3-open3d is not installed (apt-get install python3-open3d): the Open3D "
                    "cross-check of compare did not run";
  const Mesh spot = read_mesh(sftest::source_dir() / "data/spot.obj");
  // Scale to 20 cm around the origin (float32 in Open3D: keep coordinates small), then a warped
  // copy: a smooth radial bump of up to 3 mm plus a 1.5 mm shift, so distances vary.
  Mesh a = spot;
  Vec3d lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
  for (const auto& p : a.positions)
    for (int k = 0; k < 3; ++k) {
      lo[k] = std::min(lo[k], double(p[k]));
      hi[k] = std::max(hi[k], double(p[k]));
    }
  const Vec3d c = (lo + hi) * 0.5;
  const double s = 0.2 / std::max({hi.x - lo.x, hi.y - lo.y, hi.z - lo.z});
  for (auto& p : a.positions) p = to_f((to_d(p) - c) * s);
  Mesh b = a;
  for (auto& p : b.positions) {
    const Vec3d q = to_d(p);
    const double bump = 0.003 * std::sin(40 * q.x) * std::cos(30 * q.y);
    p = to_f(q * (1 + bump / std::max(1e-6, norm(q))) + Vec3d{0.0015, 0, -0.001});
  }
  CompareOptions o;
  o.samples = 20000;
  o.seed = 7;
  const CompareReport r = compare_meshes(a, b, o);

  sftest::TempDir tmp("cmp-o3d");
  auto write_obj = [](const Mesh& m, const std::filesystem::path& path) {
    std::ofstream f(path);
    f.precision(9);
    for (const auto& p : m.positions) f << "v " << p[0] << ' ' << p[1] << ' ' << p[2] << '\n';
    for (const auto& t : m.triangles) f << "f " << t[0] + 1 << ' ' << t[1] + 1 << ' ' << t[2] + 1 << '\n';
  };
  auto open3d_stats = [&](const std::vector<Vec3d>& pts, const Mesh& other, const std::string& tag) {
    write_obj(other, tmp / (tag + ".obj"));
    {
      std::ofstream f(tmp / (tag + "_pts.txt"));
      f.precision(12);
      for (const auto& p : pts) f << p.x << ' ' << p.y << ' ' << p.z << '\n';
    }
    const std::string cmd = py + " " + (sftest::source_dir() / "tests/compare/open3d_distance.py").string() + " " +
                            (tmp / (tag + ".obj")).string() + " " + (tmp / (tag + "_pts.txt")).string() + " " +
                            (tmp / (tag + "_d.txt")).string();
    std::string out;
    const int rc = sftest::run_command(cmd + " 2>&1", &out);
    EXPECT_EQ(rc, 0) << out;
    std::vector<double> d;
    std::ifstream f(tmp / (tag + "_d.txt"));
    for (double x; f >> x;) d.push_back(x);
    EXPECT_EQ(d.size(), pts.size());
    return d;
  };
  auto check = [&](const std::vector<double>& d_in, const DistanceStats& st) {
    ASSERT_FALSE(d_in.empty());
    std::vector<double> d = d_in;
    double sum = 0, sum2 = 0;
    for (double x : d) sum += x, sum2 += x * x;
    std::sort(d.begin(), d.end());
    const double n = double(d.size());
    // Open3D works in float32 on coordinates of about 0.1 m: agreement to a micrometre.
    EXPECT_NEAR(st.mean, sum / n, 1e-6);
    EXPECT_NEAR(st.rms, std::sqrt(sum2 / n), 1e-6);
    EXPECT_NEAR(st.p95, d[std::size_t(std::ceil(0.95 * n)) - 1], 1e-6);
    EXPECT_NEAR(st.max, d.back(), 1e-6);
    const double share2 = double(std::upper_bound(d.begin(), d.end(), 0.002) - d.begin()) / n;
    EXPECT_NEAR(st.within[1], share2, 2.0 / n);  // a sample exactly at 2 mm may round either way
  };
  const auto pa = sample_surface(a, o.samples, o.seed, 0), pb = sample_surface(b, o.samples, o.seed, 1);
  check(open3d_stats(pa, b, "ref"), r.mesh_to_reference);
  check(open3d_stats(pb, a, "mesh"), r.reference_to_mesh);
  EXPECT_GT(r.mesh_to_reference.mean, 0.0005);  // the pair really differs
  EXPECT_GT(r.hausdorff, 0.002);
}

}  // namespace

namespace {
using namespace scanforge;

// The observed-part accuracy: only mesh samples whose closest reference point lies on the
// visible reference count. A sphere whose upper half is 1 mm out and lower half 5 mm out,
// against the unit-less truth with only its upper half visible: the observed accuracy is the
// upper half's 1 mm, the overall one mixes both.
TEST(Compare, ObservedAccuracyCountsOnlyTheVisiblePart) {
  const double R = 0.05;
  const Mesh ref = simtest::icosphere(4, R);
  Mesh vis;
  vis.positions = ref.positions;
  for (const auto& t : ref.triangles)
    if (ref.positions[t[0]].y > 0.01 && ref.positions[t[1]].y > 0.01 && ref.positions[t[2]].y > 0.01)
      vis.triangles.push_back(t);
  ASSERT_GT(vis.triangles.size(), ref.triangles.size() / 4);
  Mesh m = ref;
  for (auto& p : m.positions) {
    const Vec3d q = to_d(p);
    p = to_f(q * ((R + (q.y > 0 ? 0.001 : 0.005)) / norm(q)));
  }
  CompareOptions o;
  o.samples = 20000;
  o.visible_reference = vis;
  const CompareReport r = compare_meshes(m, ref, o);
  ASSERT_TRUE(r.observed_mesh_to_reference.has_value());
  const DistanceStats& obs = *r.observed_mesh_to_reference;
  // Samples of the upper half that face the visible band (y > 0.01 R-ish): about 1 mm away
  // (the polyhedral truth adds a little), none of the 5 mm lower half.
  EXPECT_NEAR(obs.mean, 0.001, 0.0003);
  EXPECT_LT(obs.max, 0.0025);
  EXPECT_GT(r.mesh_to_reference.mean, 0.0025);
  EXPECT_LT(double(obs.samples), 0.5 * double(r.mesh_to_reference.samples));
  EXPECT_GT(double(obs.samples), 0.3 * double(r.mesh_to_reference.samples));
  const auto j = nlohmann::json::parse(r.to_json());
  EXPECT_NEAR(j.at("observed_mesh_to_reference").at("mean_mm").get<double>(), obs.mean * 1e3, 1e-9);
  // Without a visible reference there is no observed part to report.
  o.visible_reference.reset();
  EXPECT_FALSE(compare_meshes(m, ref, o).observed_mesh_to_reference.has_value());
}

}  // namespace
