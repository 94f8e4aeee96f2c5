#pragma once
// The independent judges shared by the printcheck tests: PrusaSlicer, admesh and MeshLab
// (../shared/docs/PRINTCHECK.md) must each call an STL closed, manifold and in no need of
// repair, and `scanforge check` must agree with them.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

#include "common/test_util.hpp"

namespace sfjudge {

namespace fs = std::filesystem;
using sftest::run_command;

inline bool have(const char* tool) { return run_command(std::string("command -v ") + tool + " >/dev/null") == 0; }

#define SF_REQUIRE_TOOL(t) \
  if (!sfjudge::have(t)) GTEST_SKIP() << t << " not installed (scripts/setup.sh checkers installs it)"

inline long parse_count(const std::string& text, const std::string& label) {
  std::regex re(label + R"(\s*:?\s*=?\s*(-?\d+))");
  std::smatch m;
  if (std::regex_search(text, m, re)) return std::stol(m[1]);
  return -1;
}

// Runs the three checkers on an STL and asserts each one's notion of "printable, no repair".
inline void expect_printable_by_all(const fs::path& stl, std::size_t expected_parts, long expected_genus = -1) {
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
  if (expected_genus >= 0) {
    EXPECT_EQ(parse_count(out, "Genus is"), expected_genus) << out;
  }
}


}  // namespace sfjudge
