// Independent judges: every mesh ScanForge writes for the real captures and for simulated scans
// is fed to PrusaSlicer, admesh and MeshLab (docs: ../shared/docs/PRINTCHECK.md), which must
// report it closed, manifold and needing no repair — and `scanforge check` must agree.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>

#include "common/test_util.hpp"
#include "scanforge/mesh.hpp"

namespace fs = std::filesystem;
using sftest::run_command;

namespace {

bool have(const char* tool) { return run_command(std::string("command -v ") + tool + " >/dev/null") == 0; }

#define SF_REQUIRE_TOOL(t) \
  if (!have(t)) GTEST_SKIP() << t << " not installed (scripts/setup.sh checkers installs it)"

struct Verdicts {
  std::string prusa, admesh, meshlab;
};

long parse_count(const std::string& text, const std::string& label) {
  std::regex re(label + R"(\s*:?\s*=?\s*(-?\d+))");
  std::smatch m;
  if (std::regex_search(text, m, re)) return std::stol(m[1]);
  return -1;
}

// Runs the three checkers on an STL and asserts each one's notion of "printable, no repair".
void expect_printable_by_all(const fs::path& stl, std::size_t expected_parts, long expected_genus = -1) {
  SCOPED_TRACE(stl.string());
  std::string out;
  // Our own checker first.
  ASSERT_EQ(run_command(sftest::cli_path().string() + " check " + stl.string(), &out), 0) << out;

  // PrusaSlicer.
  ASSERT_EQ(run_command("prusa-slicer --loglevel 1 --info " + stl.string(), &out), 0) << out;
  EXPECT_NE(out.find("manifold = yes"), std::string::npos) << out;
  for (const char* repair : {"open_edges", "degenerate_facets", "edges_fixed", "facets_removed", "facets_reversed",
                             "backwards_edges"})
    EXPECT_EQ(out.find(repair), std::string::npos) << "PrusaSlicer reports a repair: " << repair << "\n" << out;
  EXPECT_EQ(parse_count(out, "number_of_parts"), long(expected_parts)) << out;

  // admesh.
  ASSERT_EQ(run_command("admesh " + stl.string(), &out), 0) << out;
  EXPECT_EQ(parse_count(out, "Total disconnected facets"), 0) << out;
  for (const char* stat : {"Degenerate facets", "Edges fixed", "Facets removed", "Facets added", "Facets reversed",
                           "Backwards edges", "Normals fixed"})
    EXPECT_EQ(parse_count(out, stat), 0) << "admesh: " << stat << "\n" << out;
  EXPECT_EQ(parse_count(out, "Number of parts"), long(expected_parts)) << out;

  // MeshLab.
  sftest::TempDir tmp("sf-mlx");
  fs::path mlx = tmp / "topo.mlx";
  std::ofstream(mlx) << "<!DOCTYPE FilterScript><FilterScript><filter name=\"Compute Topological Measures\"/>"
                        "</FilterScript>\n";
  ASSERT_EQ(run_command("xvfb-run -a meshlabserver -i " + stl.string() + " -s " + mlx.string(), &out), 0) << out;
  EXPECT_NE(out.find("Boundary Edges 0"), std::string::npos) << out;
  EXPECT_NE(out.find("Mesh is two-manifold"), std::string::npos) << out;
  EXPECT_NE(out.find("Mesh has 0 holes"), std::string::npos) << out;
  if (expected_genus >= 0) EXPECT_EQ(parse_count(out, "Genus is"), expected_genus) << out;
}

std::size_t components_of(const fs::path& stl) { return scanforge::check_mesh(scanforge::read_mesh(stl)).components; }

void reconstruct_and_judge(const fs::path& capture, const std::string& extra) {
  SF_REQUIRE_TOOL("prusa-slicer");
  SF_REQUIRE_TOOL("admesh");
  SF_REQUIRE_TOOL("meshlabserver");
  SF_REQUIRE_TOOL("xvfb-run");
  sftest::TempDir tmp("sf-judge");
  fs::path stl = tmp / "out.stl";
  std::string out;
  ASSERT_EQ(run_command(sftest::cli_path().string() + " reconstruct " + capture.string() + " -o " + stl.string() +
                            " -q " + extra,
                        &out),
            0)
      << out;
  expect_printable_by_all(stl, components_of(stl));
}

}  // namespace

TEST(PrintCheck, SimulatedSpotOnATableSlicesAndPassesEveryChecker) {
  SF_REQUIRE_TOOL("prusa-slicer");
  SF_REQUIRE_TOOL("admesh");
  SF_REQUIRE_TOOL("meshlabserver");
  SF_REQUIRE_TOOL("xvfb-run");
  sftest::TempDir tmp("sf-judge-sim");
  std::string out, cli = sftest::cli_path().string();
  fs::path cap = tmp / "cap", stl = tmp / "spot.stl";
  ASSERT_EQ(run_command(cli + " simulate " + (sftest::source_dir() / "data/spot.obj").string() + " -o " +
                            cap.string() + " --size 0.2 --frames 120 --seed 7 -q",
                        &out),
            0)
      << out;
  ASSERT_EQ(run_command(cli + " reconstruct " + cap.string() + " -o " + stl.string() + " -q", &out), 0) << out;
  expect_printable_by_all(stl, 1, 0);  // Spot is genus 0 and one part
  // The slicer slices it on its default printer.
  ASSERT_EQ(run_command("prusa-slicer --loglevel 2 --export-gcode -o " + (tmp / "spot.gcode").string() + " " +
                            stl.string(),
                        &out),
            0)
      << out;
  EXPECT_NE(out.find("Slicing result exported"), std::string::npos) << out;
}

TEST(PrintCheck, RealStrayRoomCapture) {
  SF_REQUIRE_SHARED(cap, "captures/stray-room-942");
  reconstruct_and_judge(cap, "--voxel 0.02");
}
TEST(PrintCheck, RealRecord3dCapture) {
  SF_REQUIRE_SHARED(cap, "captures/record3d-door-handle");
  reconstruct_and_judge(cap, "--voxel 0.005");
}
TEST(PrintCheck, Real7ScenesCapture) {
  SF_REQUIRE_SHARED(cap, "captures/7scenes-200");
  reconstruct_and_judge(cap, "--voxel 0.02");
}
TEST(PrintCheck, Real3DMatchCapture) {
  SF_REQUIRE_SHARED(cap, "captures/3dmatch-5");
  reconstruct_and_judge(cap, "--voxel 0.01");
}
