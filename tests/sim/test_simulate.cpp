// simulate_capture end to end: the folder is a Stray Scanner capture, and with noise off every
// depth pixel, back-projected with the written K and pose exactly as a capture reader would
// (K rescaled from the RGB size, pixel centres at integer coordinates, c2w in CV axes), lands on
// the written ground truth or the table top. That one check pins down the pose direction, the
// axes, the intrinsics scaling and depth = z (not range) at once.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <tbb/task_arena.h>

#include <csignal>

#include <cmath>
#include <fstream>
#include <sstream>
#include <algorithm>
#include <nlohmann/json.hpp>

#include "common/test_util.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"
#include "scanforge/simulate.hpp"
#include "sim/bvh.hpp"
#include "sim/sim_test_util.hpp"

namespace {
using namespace scanforge;
namespace fs = std::filesystem;

std::string slurp(const fs::path& p) { return io::read_file(p, std::size_t(1) << 28); }

std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

std::vector<double> numbers(const std::string& line) {
  std::vector<double> v;
  std::stringstream ss(line);
  for (std::string f; std::getline(ss, f, ',');) v.push_back(std::stod(f));
  return v;
}

struct ReadCapture {
  double fx, fy, cx, cy;  // at RGB size
  std::vector<Rigid3d> T_world_camera;
  std::vector<double> timestamps;
  std::vector<std::string> frame_field;
};

// An independent reader of the files the simulator writes (not the project's capture reader).
ReadCapture read_back(const fs::path& dir) {
  ReadCapture rc{};
  const auto K = lines_of(slurp(dir / "camera_matrix.csv"));
  EXPECT_EQ(K.size(), 3u);
  const auto r0 = numbers(K.at(0)), r1 = numbers(K.at(1)), r2 = numbers(K.at(2));
  EXPECT_EQ(r0.size(), 3u);
  EXPECT_EQ(r2, (std::vector<double>{0, 0, 1}));
  EXPECT_EQ(r0.at(1), 0.0);
  EXPECT_EQ(r1.at(0), 0.0);
  rc.fx = r0.at(0), rc.cx = r0.at(2), rc.fy = r1.at(1), rc.cy = r1.at(2);
  const auto odo = lines_of(slurp(dir / "odometry.csv"));
  EXPECT_EQ(odo.at(0), "timestamp, frame, x, y, z, qx, qy, qz, qw");
  for (std::size_t i = 1; i < odo.size(); ++i) {
    const auto v = numbers(odo[i]);
    EXPECT_EQ(v.size(), 9u);
    std::stringstream ss(odo[i]);
    std::string ts, fr;
    std::getline(ss, ts, ',');
    std::getline(ss, fr, ',');
    rc.frame_field.push_back(fr);
    rc.timestamps.push_back(v[0]);
    Rigid3d T;
    T.t = {v[2], v[3], v[4]};
    const double n = std::sqrt(v[5] * v[5] + v[6] * v[6] + v[7] * v[7] + v[8] * v[8]);
    EXPECT_NEAR(n, 1.0, 1e-6);
    T.R = quat_to_matrix(v[5] / n, v[6] / n, v[7] / n, v[8] / n);
    rc.T_world_camera.push_back(T);
  }
  return rc;
}

struct BackProjection {
  std::size_t valid = 0, on_object = 0, on_table = 0, off = 0;
  double worst_m = 0;
  std::vector<double> distance[3];  ///< per confidence level: distance to the object or table
  std::vector<double> depth[3];     ///< ... and the pixel's depth
};

// Every valid pixel of every frame must lie on the object (within tol) or on the table top.
BackProjection back_project_all(const fs::path& dir, const Mesh& placed, double table_y, bool table,
                                double tol_m) {
  BackProjection bp;
  const ReadCapture rc = read_back(dir);
  sim::TriangleBvh bvh(placed);
  for (std::size_t f = 0; f < rc.T_world_camera.size(); ++f) {
    char name[32];
    std::snprintf(name, sizeof name, "%06zu.png", f);
    const auto depth = simtest::decode_gray_png(slurp(dir / "depth" / name));
    const auto conf = simtest::decode_gray_png(slurp(dir / "confidence" / name));
    EXPECT_EQ(depth.bit_depth, 16);
    EXPECT_EQ(conf.bit_depth, 8);
    EXPECT_EQ(conf.width, depth.width);
    EXPECT_EQ(conf.height, depth.height);
    const double sx = double(depth.width) / 1920, sy = double(depth.height) / 1440;
    const double fx = rc.fx * sx, fy = rc.fy * sy, cx = rc.cx * sx, cy = rc.cy * sy;
    std::size_t frame_object = 0;
    for (int v = 0; v < depth.height; ++v)
      for (int u = 0; u < depth.width; ++u) {
        const std::size_t i = std::size_t(v) * depth.width + u;
        const int c = conf.pixels[i];
        EXPECT_LE(c, 2);
        if (depth.pixels[i] == 0) {
          EXPECT_EQ(c, 0);
          continue;
        }
        ++bp.valid;
        const double z = depth.pixels[i] * 1e-3;
        const Vec3d p_cam{(u - cx) * z / fx, (v - cy) * z / fy, z};
        const Vec3d p = rc.T_world_camera[f] * p_cam;
        const double d_obj = bvh.closest_point(p)->distance;
        const double d_table = std::abs(p.y - table_y);
        if (d_obj <= tol_m) {
          ++bp.on_object, ++frame_object;
        } else if (table && d_table <= tol_m) {
          ++bp.on_table;
        } else {
          ++bp.off;
        }
        const double d_near = table ? std::min(d_obj, d_table) : d_obj;
        bp.worst_m = std::max(bp.worst_m, d_near);
        bp.distance[c].push_back(d_near);
        bp.depth[c].push_back(z);
      }
    EXPECT_GT(frame_object, 300u) << "frame " << f << ": the object should be in view";
  }
  return bp;
}

Mesh expected_placement(const Mesh& m, double size_m, double table_y) {
  Vec3d lo{1e30, 1e30, 1e30}, hi{-1e30, -1e30, -1e30};
  for (auto p : m.positions)
    for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], double(p[k])), hi[k] = std::max(hi[k], double(p[k]));
  const Vec3d e = hi - lo;
  const double s = size_m / std::max({e.x, e.y, e.z});
  Mesh out = m;
  for (auto& p : out.positions)
    p = to_f({(p.x - 0.5 * (lo.x + hi.x)) * s, (p.y - lo.y) * s + table_y, (p.z - 0.5 * (lo.z + hi.z)) * s});
  return out;
}

std::vector<std::string> listing(const fs::path& dir) {
  std::vector<std::string> names;
  for (const auto& e : fs::recursive_directory_iterator(dir)) names.push_back(fs::relative(e.path(), dir).string());
  std::sort(names.begin(), names.end());
  return names;
}

TEST(Simulate, WritesAStrayScannerFolder) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(3, 2.0, {3, -2, 5});
  SimulateOptions o;
  o.frames = 12;
  o.noise_scale = 0;
  const fs::path out = tmp / "cap";
  const SimulateReport r = simulate_capture(mesh, out, o);
  EXPECT_EQ(r.frames_written, 12);

  // The Stray layout plus the known answers: the placed mesh, its visible part and the
  // settings (no odometry_true.csv: pose noise is off by default, the written poses are true).
  std::vector<std::string> expected = {"camera_matrix.csv", "confidence",         "depth",
                                       "ground_truth.ply",  "ground_truth_visible.ply", "odometry.csv",
                                       "scanforge_sim.json"};
  for (int f = 0; f < 12; ++f) {
    char n[32];
    std::snprintf(n, sizeof n, "%06d.png", f);
    expected.push_back(std::string("confidence/") + n);
    expected.push_back(std::string("depth/") + n);
  }
  std::sort(expected.begin(), expected.end());
  EXPECT_EQ(listing(out), expected);
  EXPECT_EQ(listing(tmp.path()).size(), expected.size() + 1);  // no temporary left beside it

  const ReadCapture rc = read_back(out);
  ASSERT_EQ(rc.T_world_camera.size(), 12u);
  for (std::size_t i = 0; i < 12; ++i) {
    char n[16];
    std::snprintf(n, sizeof n, " %06zu", i);
    EXPECT_EQ(rc.frame_field[i], n);
    if (i) { EXPECT_NEAR(rc.timestamps[i] - rc.timestamps[i - 1], 0.1, 1e-6); }
    EXPECT_GT(norm(rc.T_world_camera[i].t), 0.1);  // no leading zero poses
  }
  EXPECT_GE(rc.fx, 1350);
  EXPECT_LE(rc.fx, 1600);
  EXPECT_NEAR(rc.cx, 960, 20);
  EXPECT_NEAR(rc.cy, 720, 20);

  const auto d0 = simtest::decode_gray_png(slurp(out / "depth" / "000000.png"));
  EXPECT_EQ(d0.width, 256);
  EXPECT_EQ(d0.height, 192);

  // The known answers: the object box of the report and a volume box that encloses it.
  const auto meta = nlohmann::json::parse(slurp(out / "scanforge_sim.json"));
  EXPECT_EQ(meta.at("frames").get<int>(), 12);
  EXPECT_EQ(meta.at("noise_profile").get<std::string>(), "measured");
  const auto ob = meta.at("object_box_world");
  EXPECT_NEAR(ob.at(0).get<double>(), r.object_box_world.min.x, 1e-5);
  EXPECT_NEAR(ob.at(4).get<double>(), r.object_box_world.max.y, 1e-5);
  const auto box = numbers(meta.at("suggested_box").get<std::string>());
  ASSERT_EQ(box.size(), 6u);
  for (int k = 0; k < 3; ++k) {
    EXPECT_LE(box[k], r.object_box_world.min[k] + 0.0011);  // the base face may sit 1 mm above the table
    EXPECT_GT(box[3 + k], r.object_box_world.max[k]);
    // The report's box is the one the file suggests (written with four decimals).
    EXPECT_NEAR(box[k], r.suggested_box.min[k], 5.1e-5);
    EXPECT_NEAR(box[3 + k], r.suggested_box.max[k], 5.1e-5);
  }
  EXPECT_NEAR(r.suggested_box.min.y, r.table_height_m + 0.001, 1e-9);  // just above the table top
  // Visible truth: a non-empty subset of the truth's triangles.
  const Mesh gt = read_mesh(out / "ground_truth.ply"), vis = read_mesh(out / "ground_truth_visible.ply");
  EXPECT_GT(vis.triangles.size(), 0u);
  EXPECT_LE(vis.triangles.size(), gt.triangles.size());

  // With pose noise on, the written trajectory is the noisy one and the true one sits beside it.
  o.pose_noise_scale = 1;
  const fs::path noisy = tmp / "noisy";
  simulate_capture(mesh, noisy, o);
  ASSERT_TRUE(fs::exists(noisy / "odometry_true.csv"));
  const ReadCapture rn = read_back(noisy);
  ASSERT_EQ(rn.T_world_camera.size(), 12u);
  double moved = 0;
  for (std::size_t i = 0; i < 12; ++i) moved = std::max(moved, norm(rn.T_world_camera[i].t - rc.T_world_camera[i].t));
  EXPECT_GT(moved, 1e-4);  // the reported poses really carry an error
  EXPECT_LT(moved, 0.05);  // of millimetres, not of a different trajectory
}

TEST(Simulate, NoiselessDepthBackProjectsOntoTheMeshOrTable) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(3, 1.0, {0.5, 0.2, -0.3}, 0.1);
  SimulateOptions o;
  o.frames = 12;
  o.noise_scale = 0;
  o.size_m = 0.2;
  const SimulateReport r = simulate_capture(mesh, tmp / "cap", o);
  const Mesh placed = expected_placement(mesh, 0.2, r.table_height_m);
  const BackProjection bp = back_project_all(tmp / "cap", placed, r.table_height_m, true, 0.001);
  EXPECT_EQ(bp.off, 0u) << "worst distance " << bp.worst_m;
  EXPECT_LE(bp.worst_m, 0.001);
  EXPECT_GT(bp.on_object, 12u * 1000);
  EXPECT_GT(bp.on_table, 12u * 1000);
}

TEST(Simulate, ReportAndGroundTruthMatchThePlacedMesh) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::box_mesh({-1, 2, 0}, {3, 4, 1});  // 4 x 2 x 1
  SimulateOptions o;
  o.frames = 3;
  o.size_m = 0.3;
  const SimulateReport r = simulate_capture(mesh, tmp / "cap", o);
  EXPECT_NEAR(r.table_height_m, 0.75, 1e-12);
  const Box3d b = r.object_box_world;
  EXPECT_NEAR(b.max.x - b.min.x, 0.3, 1e-6);
  EXPECT_NEAR(b.max.y - b.min.y, 0.15, 1e-6);
  EXPECT_NEAR(b.max.z - b.min.z, 0.075, 1e-6);
  EXPECT_NEAR(b.min.y, r.table_height_m, 1e-6);
  EXPECT_NEAR(b.min.x + b.max.x, 0, 1e-6);
  EXPECT_NEAR(b.min.z + b.max.z, 0, 1e-6);

  const Mesh gt = read_mesh(tmp / "cap" / "ground_truth.ply");
  const Mesh expected = expected_placement(mesh, 0.3, r.table_height_m);
  ASSERT_EQ(gt.positions.size(), expected.positions.size());
  ASSERT_EQ(gt.triangles, expected.triangles);
  for (std::size_t i = 0; i < gt.positions.size(); ++i)
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(gt.positions[i][k], expected.positions[i][k], 1e-6);
  EXPECT_TRUE(check_mesh(gt).printable);
}

TEST(Simulate, WithoutTableOnlyTheObjectHasDepth) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(3, 1.0);
  SimulateOptions o;
  o.frames = 4;
  o.noise_scale = 0;
  o.table = false;
  o.size_m = 0.15;
  const SimulateReport r = simulate_capture(mesh, tmp / "cap", o);
  const Mesh placed = read_mesh(tmp / "cap" / "ground_truth.ply");
  const BackProjection bp = back_project_all(tmp / "cap", placed, r.table_height_m, false, 0.001);
  EXPECT_EQ(bp.off, 0u);
  EXPECT_EQ(bp.on_table, 0u);
  EXPECT_EQ(bp.valid, bp.on_object);
}

// The measured noise model (docs/NOISE_MODEL.md) on an object at 0.3-0.5 m: high-confidence
// depths are accurate to about a millimetre with a heavy tail, medium and low confidence are
// much noisier, and every confidence level occurs with high the most common.
TEST(Simulate, NoiseFollowsTheMeasuredModelAndConfidenceMostlyHigh) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(3, 1.0);
  SimulateOptions o;
  o.frames = 8;
  o.noise_scale = 1;
  const SimulateReport r = simulate_capture(mesh, tmp / "cap", o);
  const Mesh placed = read_mesh(tmp / "cap" / "ground_truth.ply");
  const BackProjection bp = back_project_all(tmp / "cap", placed, r.table_height_m, true, 0.015);
  auto quantile = [](std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[std::size_t(q * double(v.size() - 1))];
  };
  const auto& hi = bp.distance[2];
  ASSERT_GT(hi.size(), 10000u);
  // sigma_high(z) is 1.5-2 mm at 0.3-0.5 m (the c/z term). The distance to the surface is the
  // depth error times the cosine of incidence: its median sits well under sigma, but above the
  // float16 + mm storage step.
  const double med = quantile(hi, 0.5);
  EXPECT_GT(med, 0.0002);
  EXPECT_LT(med, 0.003);
  // Heavy tail: a few per cent of high-confidence pixels are off by more than 5 sigma (the real
  // captures: 9.7 %), but not most of them.
  std::size_t far = 0;
  for (std::size_t i = 0; i < hi.size(); ++i) {
    const double z = bp.depth[2][i];
    const double sigma = 0.0001 + 0.00043 * z * z + 0.00052 / z;
    far += hi[i] > 5 * sigma;
  }
  EXPECT_GT(double(far), 0.005 * double(hi.size()));
  EXPECT_LT(double(far), 0.35 * double(hi.size()));
  // Medium and low confidence are the noisy ones (sigma 6 mm and 4 cm at these ranges).
  ASSERT_GT(bp.distance[1].size(), 100u);
  ASSERT_GT(bp.distance[0].size(), 100u);
  EXPECT_GT(quantile(bp.distance[1], 0.9), quantile(hi, 0.9));
  EXPECT_GT(quantile(bp.distance[0], 0.9), quantile(bp.distance[1], 0.9));
  // Confidence: high is the majority at these ranges, and every level occurs.
  EXPECT_GT(hi.size(), bp.distance[1].size() + bp.distance[0].size());
  // ARKit returns a depth everywhere it looks (measured dropout: none): almost every pixel that
  // sees the object or the table has a depth.
  EXPECT_GT(bp.valid, std::size_t(8) * 256 * 192 / 2);
}

std::map<std::string, std::string> all_files(const fs::path& dir) {
  std::map<std::string, std::string> m;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) m[fs::relative(e.path(), dir).string()] = slurp(e.path());
  return m;
}

TEST(Simulate, DeterministicForASeedAndAnyThreadCount) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(2, 1.0);
  SimulateOptions o;
  o.frames = 3;
  o.seed = 21;
  simulate_capture(mesh, tmp / "a", o);
  {
    tbb::task_arena one(1);
    one.execute([&] { simulate_capture(mesh, tmp / "b", o); });
  }
  o.seed = 22;
  simulate_capture(mesh, tmp / "c", o);
  const auto a = all_files(tmp / "a"), b = all_files(tmp / "b"), c = all_files(tmp / "c");
  EXPECT_EQ(a, b);
  ASSERT_EQ(a.size(), c.size());
  EXPECT_NE(a.at("depth/000000.png"), c.at("depth/000000.png"));
  EXPECT_EQ(a.at("ground_truth.ply"), c.at("ground_truth.ply"));  // the seed changes noise and path only
}

TEST(Simulate, RefusesANonEmptyOrNonFolderTarget) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(1, 1.0);
  SimulateOptions o;
  o.frames = 1;
  fs::create_directory(tmp / "full");
  std::ofstream(tmp / "full" / "keep.txt") << "precious";
  try {
    simulate_capture(mesh, tmp / "full", o);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
    EXPECT_NE(std::string(e.what()).find((tmp / "full").string()), std::string::npos) << e.what();
  }
  EXPECT_EQ(slurp(tmp / "full" / "keep.txt"), "precious");
  EXPECT_EQ(listing(tmp / "full").size(), 1u);
  std::ofstream(tmp / "file") << "x";
  EXPECT_THROW(simulate_capture(mesh, tmp / "file", o), Error);
  EXPECT_EQ(listing(tmp.path()).size(), 3u);  // full, full/keep.txt, file: nothing else created

  // An existing empty folder is fine, and so is a trailing slash and missing parents.
  fs::create_directory(tmp / "empty");
  EXPECT_EQ(simulate_capture(mesh, tmp / "empty", o).frames_written, 1);
  EXPECT_TRUE(fs::exists(tmp / "empty" / "odometry.csv"));
  simulate_capture(mesh, (tmp / "new" / "deeper" / "cap").string() + "/", o);
  EXPECT_TRUE(fs::exists(tmp / "new" / "deeper" / "cap" / "depth" / "000000.png"));
}

TEST(Simulate, AFailedWriteLeavesNothing) {
  // A file-size limit makes the first depth PNG fail to write, as a full disk would.
  sftest::TempDir tmp("sim");
  struct Guard {
    rlimit old{};
    void (*old_handler)(int) = nullptr;
    Guard() {
      getrlimit(RLIMIT_FSIZE, &old);
      old_handler = std::signal(SIGXFSZ, SIG_IGN);
      rlimit lim = old;
      lim.rlim_cur = 2048;
      setrlimit(RLIMIT_FSIZE, &lim);
    }
    ~Guard() {
      setrlimit(RLIMIT_FSIZE, &old);
      std::signal(SIGXFSZ, old_handler);
    }
  };
  SimulateOptions o;
  o.frames = 3;
  {
    Guard g;
    try {
      simulate_capture(simtest::icosphere(2, 1.0), tmp / "parent" / "cap", o);
      ADD_FAILURE() << "expected an error";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::io) << e.what();
    }
  }
  EXPECT_TRUE(fs::is_empty(tmp.path()));  // no capture, no temporary, no created parent
}

TEST(Simulate, RejectsBadOptionsAndMeshesLeavingNothing) {
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(1, 1.0);
  auto expect_invalid = [&](const SimulateOptions& o, const Mesh& m, const char* needle) {
    try {
      simulate_capture(m, tmp / "sub" / "cap", o);
      ADD_FAILURE() << "expected an error mentioning " << needle;
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::invalid_input) << e.what();
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  SimulateOptions o;
  o.frames = 0;
  expect_invalid(o, mesh, "frames");
  o = {};
  o.size_m = -1;
  expect_invalid(o, mesh, "size");
  o = {};
  o.size_m = std::nan("");
  expect_invalid(o, mesh, "size");
  o = {};
  o.width = 2;
  expect_invalid(o, mesh, "width");
  o = {};
  o.noise_scale = -0.5;
  expect_invalid(o, mesh, "noise");
  o = {};
  o.orbit_radius_m = 0.05;
  expect_invalid(o, mesh, "orbit radius");
  o = {};
  o.arc_deg = 0;
  expect_invalid(o, mesh, "arc");
  o.arc_deg = 400;
  expect_invalid(o, mesh, "arc");
  expect_invalid({}, Mesh{}, "no triangles");
  Mesh point;
  point.positions = {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}};
  point.triangles = {{0, 1, 2}};
  expect_invalid({}, point, "zero extent");
  Mesh bad = mesh;
  bad.triangles[0][1] = 9999;
  expect_invalid({}, bad, "9999");
  Mesh nan_vertex = mesh;
  nan_vertex.positions.push_back({std::nanf(""), 0, 0});  // even unreferenced: it would be written
  expect_invalid({}, nan_vertex, "non-finite");
  EXPECT_TRUE(fs::is_empty(tmp.path()));
}

TEST(Simulate, SteepTurnsKeepTheCameraAtArmsLength) {
  // The automatic radius keeps 25 cm between the camera and the object's box in 3D: a turn
  // looking almost straight down passes above a small object, at the usual 30-60 cm, not metres.
  sftest::TempDir tmp("sim");
  const Mesh mesh = simtest::icosphere(1, 1.0);
  SimulateOptions o;
  o.frames = 2;
  o.size_m = 0.15;
  for (const std::vector<double>& pitches : {std::vector<double>{27}, {15, 40}, {80}, {10, 75}}) {
    o.pitch_deg = pitches;
    const fs::path out = tmp / ("cap" + std::to_string(int(pitches.back())) + "-" + std::to_string(pitches.size()));
    simulate_capture(mesh, out, o);
    const double r = nlohmann::json::parse(slurp(out / "scanforge_sim.json")).at("orbit_radius_m").get<double>();
    EXPECT_GE(r, 0.3) << pitches.back();
    EXPECT_LE(r, 0.6) << pitches.back();
  }
  // A radius given by hand that would touch the object is refused, naming the angles.
  o.pitch_deg = {15, 40};
  o.orbit_radius_m = 0.1;
  try {
    simulate_capture(mesh, tmp / "near", o);
    ADD_FAILURE() << "a 10 cm orbit around a 15 cm object was accepted";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("15,40 degrees"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("give at least"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(fs::exists(tmp / "near"));
}

TEST(Simulate, SpotCowAtTwentyCentimetres) {
  SF_REQUIRE_SHARED(spot_path, "meshes/spot.obj");
  const Mesh spot = read_mesh(spot_path);
  sftest::TempDir tmp("sim");
  SimulateOptions o;
  o.frames = 4;
  o.size_m = 0.2;
  o.noise_scale = 0;
  const SimulateReport r = simulate_capture(spot, tmp / "spot", o);
  const Box3d b = r.object_box_world;
  EXPECT_NEAR(std::max({b.size().x, b.size().y, b.size().z}), 0.2, 1e-6);
  const Mesh placed = read_mesh(tmp / "spot" / "ground_truth.ply");
  EXPECT_EQ(placed.triangles.size(), spot.triangles.size());
  const BackProjection bp = back_project_all(tmp / "spot", placed, r.table_height_m, true, 0.001);
  EXPECT_EQ(bp.off, 0u) << "worst distance " << bp.worst_m;
  EXPECT_GT(bp.on_object, 4u * 1000);
}

}  // namespace
