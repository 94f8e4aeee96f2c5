// Deterministic parallelism (issue 6, item 3): the CLI writes the same bytes whatever the
// thread count. `scanforge reconstruct` on a simulated capture (and on a real one when the
// shared data is present) with --threads 1, 2 and 16 must give byte-identical STL files and
// byte-identical saved volumes; `scanforge mesh` on one saved volume with 1, 2 and 16
// threads must give byte-identical STL, OBJ and PLY files.
//
// Note: --threads N caps TBB's parallelism (tbb::global_control); on a machine with fewer
// than N cores TBB still runs at most one worker per core, so "16" exercises the largest
// parallelism the machine offers, not 16 workers. The test prints the core count so a log
// says what was exercised. No timings are asserted here (bench/cpu and scripts/perf_guard.sh
// measure speed).
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <iterator>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "common/test_util.hpp"

namespace fs = std::filesystem;
using sftest::run_command;

namespace {

const int kThreadCounts[] = {1, 2, 16};

std::string cli() { return sftest::cli_path().string(); }
std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// Index of the first differing byte, or -1 when equal (sizes included).
long long first_difference(const std::string& a, const std::string& b) {
  const std::size_t n = std::min(a.size(), b.size());
  for (std::size_t i = 0; i < n; ++i)
    if (a[i] != b[i]) return (long long)i;
  return a.size() == b.size() ? -1 : (long long)n;
}

void expect_same_files(const std::vector<fs::path>& files, const char* what) {
  ASSERT_FALSE(files.empty());
  const std::string ref = read_bytes(files.front());
  ASSERT_GT(ref.size(), 84u) << files.front() << " is (nearly) empty";
  for (std::size_t i = 1; i < files.size(); ++i) {
    const std::string other = read_bytes(files[i]);
    const long long d = first_difference(ref, other);
    EXPECT_EQ(d, -1) << what << ": " << files.front().filename() << " (" << ref.size() << " bytes) and "
                     << files[i].filename() << " (" << other.size() << " bytes) differ from byte " << d;
  }
}

// A simulated object capture shared by the tests of this file (simulating is the slow part):
// the shipped Spot mesh at 20 cm, 60 frames, default noise, table included.
const fs::path& sim_capture() {
  static sftest::TempDir dir("sf-determinism");
  static fs::path cap = dir / "spot";
  static bool made = false;
  if (!made) {
    made = true;
    const fs::path mesh = sftest::source_dir() / "data" / "spot.obj";
    std::string out;
    const int rc = run_command(cli() + " simulate " + q(mesh) + " -o " + q(cap) +
                                   " --size 0.2 --frames 60 --seed 11 -q",
                               &out);
    EXPECT_EQ(rc, 0) << out;
  }
  return cap;
}

std::string suggested_box(const fs::path& capture) {
  std::ifstream in(capture / "scanforge_sim.json");
  return nlohmann::json::parse(in)["suggested_box"].get<std::string>();
}

#define SF_REQUIRE_SIM(var)                                          \
  const fs::path& var = sim_capture();                               \
  ASSERT_TRUE(fs::exists(var / "scanforge_sim.json"))                \
      << "scanforge simulate did not produce " << (var / "scanforge_sim.json")

/// Runs reconstruct once per thread count; returns the written STLs and saved volumes.
void reconstruct_each(const fs::path& capture, const std::string& extra, const sftest::TempDir& tmp,
                      std::vector<fs::path>* stls, std::vector<fs::path>* volumes) {
  for (int t : kThreadCounts) {
    const fs::path stl = tmp / ("t" + std::to_string(t) + ".stl");
    const fs::path vol = tmp / ("t" + std::to_string(t) + ".npy");
    std::string out;
    const int rc = run_command(cli() + " reconstruct " + q(capture) + " -o " + q(stl) + " " + extra +
                                   " --save-volume " + q(vol) + " --threads " + std::to_string(t) +
                                   " --device cpu -q",
                               &out);
    ASSERT_EQ(rc, 0) << "--threads " << t << ":\n" << out;
    stls->push_back(stl);
    volumes->push_back(vol);
  }
}

}  // namespace

TEST(Determinism, ReconstructWritesTheSameBytesForOneTwoAndSixteenThreads) {
  std::printf("[ info     ] hardware threads: %u\n", std::thread::hardware_concurrency());
  SF_REQUIRE_SIM(cap);
  sftest::TempDir tmp("sf-determinism-rec");
  std::vector<fs::path> stls, volumes;
  reconstruct_each(cap, "--box " + suggested_box(cap), tmp, &stls, &volumes);
  if (HasFatalFailure()) return;
  expect_same_files(stls, "reconstructed STL");
  expect_same_files(volumes, "saved TSDF volume (.npy)");
}

TEST(Determinism, ReconstructWithTheObservedBoundsIsAlsoThreadCountIndependent) {
  // Without --box the volume comes from the robust bounds of the observed points: that pass
  // must not depend on the thread count either.
  SF_REQUIRE_SIM(cap);
  sftest::TempDir tmp("sf-determinism-auto");
  std::vector<fs::path> stls, volumes;
  reconstruct_each(cap, "--voxel 0.004", tmp, &stls, &volumes);
  if (HasFatalFailure()) return;
  expect_same_files(stls, "reconstructed STL (auto box)");
  expect_same_files(volumes, "saved TSDF volume (auto box)");
}

TEST(Determinism, MeshFromASavedVolumeWritesTheSameBytesForOneTwoAndSixteenThreads) {
  SF_REQUIRE_SIM(cap);
  sftest::TempDir tmp("sf-determinism-mesh");
  const fs::path vol = tmp / "v.npy";
  std::string out;
  ASSERT_EQ(run_command(cli() + " reconstruct " + q(cap) + " -o " + q(tmp / "r.stl") + " --box " +
                            suggested_box(cap) + " --save-volume " + q(vol) + " --device cpu -q",
                        &out),
            0)
      << out;
  ASSERT_TRUE(fs::exists(vol));
  for (const char* ext : {"stl", "obj", "ply"}) {
    std::vector<fs::path> outs;
    for (int t : kThreadCounts) {
      const fs::path o = tmp / ("m" + std::to_string(t) + "." + ext);
      ASSERT_EQ(run_command(cli() + " mesh " + q(vol) + " -o " + q(o) + " --threads " + std::to_string(t) +
                                " --device cpu",
                            &out),
                0)
          << "--threads " << t << ":\n" << out;
      outs.push_back(o);
    }
    expect_same_files(outs, (std::string("mesh from saved volume, .") + ext).c_str());
  }
  // --keep-all takes another path through the component filter: check it too.
  std::vector<fs::path> outs;
  for (int t : kThreadCounts) {
    const fs::path o = tmp / ("k" + std::to_string(t) + ".stl");
    ASSERT_EQ(run_command(cli() + " mesh " + q(vol) + " -o " + q(o) + " --keep-all --threads " + std::to_string(t) +
                              " --device cpu",
                          &out),
              0)
        << out;
    outs.push_back(o);
  }
  expect_same_files(outs, "mesh from saved volume, --keep-all");
}

TEST(Determinism, RealCaptureWritesTheSameBytesForOneTwoAndSixteenThreads) {
  // 7-Scenes (640x480 Kinect, 200 frames) at 4 cm: real depth with holes and flying pixels,
  // a room-sized auto box, many blocks per frame.
  SF_REQUIRE_SHARED(cap, "captures/7scenes-200");
  sftest::TempDir tmp("sf-determinism-real");
  std::vector<fs::path> stls, volumes;
  reconstruct_each(cap, "--voxel 0.04", tmp, &stls, &volumes);
  if (HasFatalFailure()) return;
  expect_same_files(stls, "reconstructed STL (7-Scenes)");
  expect_same_files(volumes, "saved TSDF volume (7-Scenes)");
}
