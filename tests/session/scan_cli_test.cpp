// `scanforge scan` end to end on simulated captures it has never seen (the simulator's known
// answers are the oracle) and on the real captures: the box encloses the object and excludes the
// table, the run finishes exactly when the gate opens, a partial orbit reports its missing
// sectors exactly, and the mesh is printable.
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <map>
#include <optional>
#include <sstream>

#include "common/test_util.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/color.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/session.hpp"
#include "scanforge/simulate.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using sftest::run_command;
using namespace scanforge;

namespace {
constexpr double kPi = 3.14159265358979323846;
std::string cli() { return sftest::cli_path().string(); }

struct SimCapture {
  fs::path dir;
  SimulateReport truth;
  Mesh ground_truth;  // world metres
};

/// A simulated orbit of `mesh` (shared across tests: simulating is the slow part).
const SimCapture& simulated(const std::string& key, const fs::path& mesh, double size_m, std::uint64_t seed,
                            int frames = 150) {
  static sftest::TempDir root("sf-scan-cli");
  static std::map<std::string, SimCapture> cache;
  auto it = cache.find(key);
  if (it != cache.end()) return it->second;
  SimCapture c;
  c.dir = root / key;
  SimulateOptions o;
  o.size_m = size_m;
  o.frames = frames;
  o.seed = seed;
  c.truth = simulate_capture(read_mesh(mesh), c.dir, o);
  c.ground_truth = read_mesh(c.dir / "ground_truth.ply");
  return cache.emplace(key, std::move(c)).first->second;
}

/// A copy of a Stray capture with only its first `n` frames (a partial orbit).
fs::path truncated_copy(const fs::path& src, int n, const fs::path& dst) {
  fs::create_directories(dst / "depth");
  fs::create_directories(dst / "confidence");
  fs::copy_file(src / "camera_matrix.csv", dst / "camera_matrix.csv");
  std::ifstream in(src / "odometry.csv");
  std::ofstream out(dst / "odometry.csv");
  std::string line;
  for (int row = 0; std::getline(in, line) && row <= n; ++row) out << line << "\n";
  for (int i = 0; i < n; ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%06d.png", i);
    fs::copy_file(src / "depth" / name, dst / "depth" / name);
    fs::copy_file(src / "confidence" / name, dst / "confidence" / name);
  }
  return dst;
}

json read_json(const fs::path& p) {
  std::ifstream in(p);
  return json::parse(in);
}

ScanBox box_of(const json& b) {
  ScanBox box;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) box.T_world_box.R.m[r][c] = b["T_world_box"][r][c].get<double>();
    box.T_world_box.t[r] = b["T_world_box"][r][3].get<double>();
  }
  for (int a = 0; a < 3; ++a) box.size_m[a] = b["size_m"][a].get<double>();
  return box;
}

/// The box encloses every ground-truth vertex and its bottom face lies on the table.
void expect_box_encloses_object_and_excludes_table(const ScanBox& box, const SimCapture& c) {
  std::size_t outside = 0;
  for (const Vec3f& p : c.ground_truth.positions) outside += !contains(box, to_d(p), 0.002);
  EXPECT_EQ(outside, 0u) << "of " << c.ground_truth.positions.size() << " ground-truth vertices";
  const Vec3d up = box.T_world_box.R * Vec3d{0, 0, 1};
  EXPECT_GT(up.y, std::cos(1.0 * kPi / 180)) << "box +Z is world up";
  EXPECT_NEAR(box.T_world_box.t.y, c.truth.table_height_m, 0.003) << "bottom face on the table";
}

/// Replays the frame log's integrated frames: the gate condition (all sectors, >= needed
/// frames) must first hold at the last integrated frame, and the CLI must have stopped there.
void expect_finished_exactly_when_gate_opened(const json& r) {
  const int sectors = r["coverage"]["sectors"].get<int>();
  const int needed = r["options"]["min_frames"].get<int>();
  std::vector<int> counts(std::size_t(sectors), 0);
  int frames = 0, opened_at = -1;
  std::size_t last_index = 0;
  for (const auto& e : r["frame_log"]) {
    last_index = e["index"].get<std::size_t>();
    if (e["outcome"] != "integrated") continue;
    counts[std::size_t(e["sector"].get<int>() - 1)]++;
    ++frames;
    const bool open = frames >= needed && std::all_of(counts.begin(), counts.end(), [](int n) { return n > 0; });
    if (open && opened_at < 0) opened_at = int(e["index"].get<std::size_t>());
  }
  ASSERT_GE(opened_at, 0) << "the gate never opened in the log";
  EXPECT_EQ(std::size_t(opened_at), last_index) << "no frame was used after the gate opened";
  EXPECT_EQ(r["gate"]["opened_at_frame_index"].get<int>(), opened_at);
  EXPECT_EQ(r["frames"]["integrated"].get<int>(), frames);
  EXPECT_EQ(r["frames"]["read"].get<std::size_t>(), last_index + 1) << "the replay stopped at the gate";
}

TEST(ScanCli, SimulatedSpotFinishesWhenTheGateOpensWithAPrintableMesh) {
  const SimCapture& c = simulated("spot", sftest::source_dir() / "data" / "spot.obj", 0.2, 11);
  sftest::TempDir tmp("sf-scan");
  const fs::path stl = tmp / "spot.stl", report = tmp / "spot.json", events = tmp / "events.jsonl";
  std::string out;
  int rc = run_command(cli() + " scan " + c.dir.string() + " -o " + stl.string() + " --report " + report.string() +
                           " --events " + events.string(),
                       &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("scanning [############] 12/12 sectors"), std::string::npos) << out;

  const json r = read_json(report);
  EXPECT_EQ(r["phase"], "complete");
  EXPECT_EQ(r["box"]["source"], "fitted");
  expect_box_encloses_object_and_excludes_table(box_of(r["box"]), c);
  expect_finished_exactly_when_gate_opened(r);
  EXPECT_GE(r["frames"]["integrated"].get<int>(), 60);
  EXPECT_EQ(r["coverage"]["per_sector"].size(), 12u);
  EXPECT_EQ(r["coverage"]["per_band"].size(), 3u);

  // The mesh: printable, millimetres, about the object's size, resting on z = 0.
  Mesh m = read_mesh(stl);
  MeshCheckReport chk = check_mesh(m);
  EXPECT_TRUE(chk.printable) << to_json(chk);
  float lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
  for (const Vec3f& p : m.positions)
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  EXPECT_NEAR(lo[2], 0.0f, 1e-3);
  const Vec3d truth = c.truth.object_box_world.size();
  EXPECT_NEAR(hi[2] - lo[2], 1000 * truth.y, 12.0) << "height";
  const double foot_truth = std::max(truth.x, truth.z) * 1000, foot = std::max(hi[0] - lo[0], hi[1] - lo[1]);
  EXPECT_NEAR(foot, foot_truth, 15.0) << "footprint";
  EXPECT_GT(r["mesh"]["flat_base_m2"].get<double>(), 0.0);

  // The object as reconstructed: within a few millimetres of the truth on every face, in the
  // box's own frame (the fitted box itself can only bound the back hidden in the first frames).
  {
    const ScanBox mo = box_of(r["object_measured"]);
    const Rigid3d T = mo.T_world_box.inverse();
    Vec3d lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
    for (const Vec3f& p : c.ground_truth.positions) {
      const Vec3d q = T * to_d(p);
      for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], q[a]), hi[a] = std::max(hi[a], q[a]);
    }
    EXPECT_NEAR(lo.x, -0.5 * mo.size_m.x, 0.008);
    EXPECT_NEAR(hi.x, 0.5 * mo.size_m.x, 0.008);
    EXPECT_NEAR(lo.y, -0.5 * mo.size_m.y, 0.008);
    EXPECT_NEAR(hi.y, 0.5 * mo.size_m.y, 0.008);
    EXPECT_NEAR(hi.z, mo.size_m.z, 0.008);
    EXPECT_NEAR(mo.T_world_box.t.y, c.truth.table_height_m, 0.003);
  }

  // Every transition as one JSON line, in the paper's phase order.
  std::ifstream ev(events);
  std::string line;
  std::vector<std::string> phases;
  std::vector<double> progress;
  std::uint64_t seq = 0;
  while (std::getline(ev, line)) {
    json e = json::parse(line);
    EXPECT_EQ(e["seq"].get<std::uint64_t>(), seq++);
    if (phases.empty() || phases.back() != e["phase"]) phases.push_back(e["phase"]);
    if (e.contains("progress")) progress.push_back(e["progress"].get<double>());
    if (e["phase"] == "complete") {
      EXPECT_EQ(e["output"], stl.string());
    }
  }
  EXPECT_EQ(phases, (std::vector<std::string>{"placing_box", "scanning", "processing", "complete"}));
  // Processing reports its stages: progress rises from 0 to 1 in several steps.
  ASSERT_GE(progress.size(), 6u);
  EXPECT_EQ(progress.front(), 0.0);
  EXPECT_EQ(progress.back(), 1.0);
  for (std::size_t i = 1; i < progress.size(); ++i) EXPECT_GT(progress[i], progress[i - 1]);
  EXPECT_EQ(r["timeline"].size(), 4u);
}

TEST(ScanCli, PartialOrbitFailsNamingTheMissingSectorsExactly) {
  const SimCapture& c = simulated("spot", sftest::source_dir() / "data" / "spot.obj", 0.2, 11);
  sftest::TempDir tmp("sf-scan-half");
  const fs::path half = truncated_copy(c.dir, 75, tmp / "half");  // half of the orbit
  const fs::path stl = tmp / "half.stl", report = tmp / "half.json";
  std::string out;
  int rc = run_command(cli() + " scan " + half.string() + " -o " + stl.string() + " --report " + report.string() +
                           " -q",
                       &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_FALSE(fs::exists(stl)) << "no mesh without --force";
  const json r = read_json(report);
  EXPECT_EQ(r["phase"], "failed");

  // Oracle: the sectors of the integrated frames from their poses and the reported box.
  const ScanBox box = box_of(r["box"]);
  const Rigid3d T_box_world = box.T_world_box.inverse();
  auto src = open_capture(half);
  std::map<std::size_t, Rigid3d> pose;
  Frame f;
  while (src->next(f)) pose[f.index] = f.T_world_camera;
  std::vector<int> counts(12, 0);
  std::optional<double> origin;
  int frames = 0;
  for (const auto& e : r["frame_log"]) {
    if (e["outcome"] != "integrated") continue;
    const Vec3d cam = T_box_world * pose.at(e["index"].get<std::size_t>()).t;
    const double b = std::atan2(cam.y, cam.x);
    if (!origin) origin = b;
    double d = std::fmod(b - *origin + 4 * kPi, 2 * kPi);
    counts[std::size_t(std::lround(d / (2 * kPi / 12)) % 12)]++;
    ++frames;
  }
  std::vector<int> missing;
  for (int k = 0; k < 12; ++k)
    if (!counts[std::size_t(k)]) missing.push_back(k + 1);
  ASSERT_FALSE(missing.empty());
  EXPECT_GE(missing.size(), 5u);
  EXPECT_LE(missing.size(), 7u);
  const std::string expected = "coverage incomplete at the end of the capture: " +
                               std::string(missing.size() == 1 ? "sector " : "sectors ") +
                               format_sector_runs(missing) + " of 12 not yet seen; " + std::to_string(frames) +
                               " of 60 frames";
  EXPECT_NE(out.find(expected), std::string::npos) << "expected: " << expected << "\ngot: " << out;
  EXPECT_EQ(r["gate"]["missing_sectors"].get<std::vector<int>>(), missing);

  // --force meshes what was seen.
  rc = run_command(cli() + " scan " + half.string() + " -o " + stl.string() + " --report " + report.string() +
                       " -q --force",
                   &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_TRUE(check_mesh(read_mesh(stl)).printable);
}

TEST(ScanCli, OneSidedSimulatedScanSaysWhichSideIsMissingAndMeshesWithForce) {
  // simulate --arc: the camera goes a third of the way round (an object against a wall), at
  // two heights, sweeping back; every frame sees the object, but the far side never.
  sftest::TempDir tmp("sf-scan-arc");
  const fs::path cap = tmp / "cap", stl = tmp / "arc.stl", report = tmp / "arc.json";
  std::string out;
  ASSERT_EQ(run_command(cli() + " simulate " + (sftest::source_dir() / "data" / "spot.obj").string() + " -o " +
                            cap.string() + " --size 0.2 --frames 120 --seed 5 --arc 120 --pitch 20,40 -q",
                        &out),
            0)
      << out;
  const json truth = read_json(cap / "scanforge_sim.json");
  EXPECT_EQ(truth["arc_deg"].get<double>(), 120.0);
  int rc = run_command(cli() + " scan " + cap.string() + " -o " + stl.string() + " --report " + report.string() +
                           " -q",
                       &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_FALSE(fs::exists(stl)) << "no mesh without --force";
  EXPECT_NE(out.find("not yet seen"), std::string::npos) << out;
  const json r = read_json(report);
  const auto missing = r["gate"]["missing_sectors"].get<std::vector<int>>();
  // 120 degrees of 360 seen: at most 5 of the 12 sectors (of 30 degrees), so 7 or more missing,
  // and they run together (the far side).
  EXPECT_GE(missing.size(), 7u);
  for (std::size_t i = 1; i < missing.size(); ++i) EXPECT_EQ(missing[i], missing[i - 1] + 1) << i;
  rc = run_command(cli() + " scan " + cap.string() + " -o " + stl.string() + " --report " + report.string() +
                       " -q --force",
                   &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_TRUE(check_mesh(read_mesh(stl)).printable);
}

TEST(ScanCli, GivenBoxMarginAndRealtime) {
  const SimCapture& c = simulated("spot", sftest::source_dir() / "data" / "spot.obj", 0.2, 11);
  sftest::TempDir tmp("sf-scan-opts");
  const Box3d& b = c.truth.object_box_world;
  char box[256];
  std::snprintf(box, sizeof box, "%.4f,%.4f,%.4f,%.4f,%.4f,%.4f", b.min.x - 0.02, c.truth.table_height_m,
                b.min.z - 0.02, b.max.x + 0.02, b.max.y + 0.02, b.max.z + 0.02);
  std::string out;
  int rc = run_command(cli() + " scan " + c.dir.string() + " -o " + (tmp / "g.ply").string() + " --box " + box + " -q",
                       &out);
  ASSERT_EQ(rc, 0) << out;
  json r = read_json(tmp / "g.scan.json");  // the default report path
  EXPECT_EQ(r["box"]["source"], "given");
  const Box3d wb = world_bounds(box_of(r["box"]));
  EXPECT_NEAR(wb.min.y, c.truth.table_height_m, 1e-4);
  EXPECT_NEAR(wb.max.x, b.max.x + 0.02, 1e-4);
  expect_finished_exactly_when_gate_opened(r);

  rc = run_command(cli() + " scan " + c.dir.string() + " -o " + (tmp / "m.stl").string() + " --margin 10% -q", &out);
  ASSERT_EQ(rc, 0) << out;
  r = read_json(tmp / "m.scan.json");
  const json& ob = r["box_fit"]["object_box"]["size_m"];
  const double largest = std::max({ob[0].get<double>(), ob[1].get<double>(), ob[2].get<double>()});
  // y: across the view (x may also hold the hidden back)
  EXPECT_NEAR(r["box"]["size_m"][1].get<double>() - ob[1].get<double>(), 0.2 * largest, 1e-9);
  EXPECT_NEAR(r["box"]["size_m"][2].get<double>() - ob[2].get<double>(), 0.1 * largest, 1e-9);

  // --realtime paces the replay by the timestamps: 25 frames at 10 Hz take about 2.4 s.
  const fs::path short_cap = truncated_copy(c.dir, 25, tmp / "short");
  const auto t0 = std::chrono::steady_clock::now();
  rc = run_command(cli() + " scan " + short_cap.string() + " -o " + (tmp / "rt.stl").string() +
                       " --realtime --force --min-frames 5 -q",
                   &out);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_EQ(rc, 0) << out;
  EXPECT_GE(wall, 2.3);
}

TEST(ScanCli, ClearFailures) {
  sftest::TempDir tmp("sf-scan-bad");
  std::string out;
  // Unknown output format: refused before any work.
  int rc = run_command(cli() + " scan " + tmp.path().string() + " -o " + (tmp / "x.xyz").string(), &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("unknown mesh format"), std::string::npos) << "the format, not the empty capture: " << out;
  // No table: nothing to stand on (or only the floor far below the object).
  SimulateOptions o;
  o.frames = 40;
  o.table = false;
  simulate_capture(read_mesh(sftest::source_dir() / "data" / "spot.obj"), tmp / "notable", o);
  rc = run_command(cli() + " scan " + (tmp / "notable").string() + " -o " + (tmp / "n.stl").string() + " -q", &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_TRUE(out.find("no support plane found") != std::string::npos ||
              out.find("no object found standing on the plane near the image centre") != std::string::npos)
      << out;
  EXPECT_FALSE(fs::exists(tmp / "n.stl"));
  EXPECT_TRUE(fs::exists(tmp / "n.scan.json")) << "the report records the failure";
  EXPECT_EQ(read_json(tmp / "n.scan.json")["phase"], "failed");
}

TEST(ScanCli, ColorFromTheCapturesImagesAfterTheScan) {
  sftest::TempDir tmp("sf-scan-color");
  SimulateOptions o;
  o.frames = 120;
  o.seed = 2;
  o.color = true;
  const SimulateReport truth = simulate_capture(read_mesh(sftest::source_dir() / "data" / "spot.obj"), tmp / "cap", o);
  std::string out;
  const fs::path ply = tmp / "s.ply";
  int rc = run_command(cli() + " scan " + (tmp / "cap").string() + " -o " + ply.string() + " --color --world-frame", &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("colour      "), std::string::npos) << out;
  const json r = read_json(tmp / "s.scan.json");
  EXPECT_EQ(r["color"]["frames_with_color"].get<int>(), 120);
  const Mesh m = read_mesh(ply);
  ASSERT_EQ(m.colors.size(), m.positions.size());
  // The known answer (simulated_color) at the vertices, world frame: close on average.
  double err = 0;
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    const auto want = simulated_color(to_d(m.positions[i]), truth.object_box_world);
    for (int k = 0; k < 3; ++k) err += std::abs(m.colors[i][k] - want[std::size_t(k)]);
  }
  EXPECT_LT(err / (3.0 * double(m.positions.size())), 10.0);
  // Colour in STL, or from a capture without colour images: refused before the scan.
  rc = run_command(cli() + " scan " + (tmp / "cap").string() + " -o " + (tmp / "s.stl").string() + " --color", &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("vertex colours need a .ply or .obj"), std::string::npos) << out;
  const SimCapture& plain = simulated("spot-color-none", sftest::source_dir() / "data" / "spot.obj", 0.2, 3, 20);
  rc = run_command(cli() + " scan " + plain.dir.string() + " -o " + (tmp / "p.ply").string() + " --color", &out);
  EXPECT_EQ(rc, 2) << out;
  EXPECT_NE(out.find("no colour images"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(tmp / "s.stl"));
  EXPECT_FALSE(fs::exists(tmp / "p.ply"));
  EXPECT_FALSE(fs::exists(tmp / "p.scan.json")) << "refused before the scan: no record of a scan";
}

TEST(ScanCli, RefinePosesFollowsADriftingTrajectory) {
  // The measured ARKit drift on the written trajectory: the capture's poses wander by
  // centimetres over the orbit. --refine-poses aligns each frame to the model fused so far.
  sftest::TempDir tmp("sf-scan-refine");
  SimulateOptions o;
  o.frames = 150;
  o.seed = 2;
  o.color = true;
  o.pose_noise_scale = 1;
  simulate_capture(read_mesh(sftest::source_dir() / "data" / "spot.obj"), tmp / "cap", o);
  std::string out;
  const std::string cap = (tmp / "cap").string();
  int rc = run_command(cli() + " scan " + cap + " -o " + (tmp / "plain.ply").string() + " --world-frame -q", &out);
  ASSERT_EQ(rc, 0) << out;
  rc = run_command(cli() + " scan " + cap + " -o " + (tmp / "refined.ply").string() +
                       " --world-frame --refine-poses --color",
                   &out);
  ASSERT_EQ(rc, 0) << out;
  EXPECT_NE(out.find("aligned to the model"), std::string::npos) << out;
  const json plain = read_json(tmp / "plain.scan.json"), refined = read_json(tmp / "refined.scan.json");
  EXPECT_FALSE(plain.contains("pose_refinement"));
  ASSERT_TRUE(refined.contains("pose_refinement")) << refined.dump(1);
  EXPECT_GT(refined["pose_refinement"]["frames_refined"].get<int>(), 0);
  EXPECT_TRUE(refined["options"]["refine_poses"].get<bool>());
  // Closer to the truth (in the capture's world, where the truth is), by `scanforge compare`.
  auto chamfer_mm = [&](const fs::path& mesh) {
    std::string js;
    EXPECT_EQ(run_command(cli() + " compare " + mesh.string() + " " + (tmp / "cap" / "ground_truth.ply").string() +
                              " --samples 40000 --json",
                          &js),
              0)
        << js;
    return json::parse(js.substr(js.find('{')))["chamfer_mm"].get<double>();
  };
  const double e_plain = chamfer_mm(tmp / "plain.ply"), e_refined = chamfer_mm(tmp / "refined.ply");
  std::printf("chamfer to the truth: capture poses %.2f mm, refined %.2f mm\n", e_plain, e_refined);
  EXPECT_LT(e_refined, e_plain);
  Mesh m = read_mesh(tmp / "refined.ply");
  // The colour pass used the poses the depths were fused with: the same mesh coloured with the
  // capture's own poses finds fewer of its vertices on the frames' surfaces.
  const auto src = open_capture(tmp / "cap");
  const ColorStats own = color_mesh_from_capture(m, Rigid3d::identity(), *src);
  EXPECT_GT(refined["color"]["vertices_seen"].get<double>(), double(own.vertices_seen));
}

TEST(ScanCli, SimulatedBunnyFromSharedData) {
  SF_REQUIRE_SHARED(bunny, "meshes/bunny.off");
  const SimCapture& c = simulated("bunny", bunny, 0.25, 4, 100);
  sftest::TempDir tmp("sf-scan-bunny");
  std::string out;
  int rc = run_command(cli() + " scan " + c.dir.string() + " -o " + (tmp / "b.stl").string() + " -q", &out);
  ASSERT_EQ(rc, 0) << out;
  const json r = read_json(tmp / "b.scan.json");
  expect_box_encloses_object_and_excludes_table(box_of(r["box"]), c);
  expect_finished_exactly_when_gate_opened(r);
  EXPECT_TRUE(check_mesh(read_mesh(tmp / "b.stl")).printable);
}

/// Real captures are not object-on-table orbits: the fit either succeeds with a box standing on
/// its plane, or fails with one of the documented messages; forced, a printable mesh results.
TEST(ScanCli, RealCaptures) {
  SF_REQUIRE_SHARED(root, "captures");
  for (const char* name : {"stray-room-942", "record3d-door-handle", "7scenes-200", "3dmatch-5"}) {
    SCOPED_TRACE(name);
    const fs::path cap = root / name;
    if (!fs::exists(cap)) continue;
    sftest::TempDir tmp("sf-scan-real");
    const fs::path stl = tmp / "r.stl", report = tmp / "r.json";
    std::string out;
    int rc = run_command(cli() + " scan " + cap.string() + " -o " + stl.string() + " --report " + report.string() +
                             " --force -q",
                         &out);
    const json r = read_json(report);
    if (rc != 0) {
      EXPECT_EQ(rc, 2) << out;
      EXPECT_TRUE(out.find("no support plane found in the") != std::string::npos ||
                  out.find("no object found standing on the plane near the image centre") != std::string::npos ||
                  out.find("before a box could be fitted") != std::string::npos)
          << out;
      EXPECT_FALSE(fs::exists(stl));
      EXPECT_EQ(r["phase"], "failed");
      continue;
    }
    EXPECT_TRUE(check_mesh(read_mesh(stl)).printable);
    // The box stands on the fitted plane, +Z along its normal.
    const ScanBox box = box_of(r["box"]);
    const json& pl = r["box_fit"]["plane"];
    const Vec3d n{pl["normal_world"][0].get<double>(), pl["normal_world"][1].get<double>(),
                  pl["normal_world"][2].get<double>()};
    EXPECT_NEAR(dot(n, box.T_world_box.t), pl["offset_m"].get<double>(), 1e-6);
    EXPECT_GT(dot(n, box.T_world_box.R * Vec3d{0, 0, 1}), 1 - 1e-9);
    EXPECT_LE(std::max({box.size_m.x, box.size_m.y, box.size_m.z}), 1.1);
  }
}

}  // namespace
