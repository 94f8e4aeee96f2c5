// Independent judges: every mesh ScanForge writes for the real captures and for simulated scans
// is fed to PrusaSlicer, admesh and MeshLab (docs: ../shared/docs/PRINTCHECK.md), which must
// report it closed, manifold and needing no repair — and `scanforge check` must agree.
#include <gtest/gtest.h>

#include <fstream>
#include <regex>

#include <nlohmann/json.hpp>

#include "common/test_util.hpp"
#include "io/file_io.hpp"
#include "printcheck/judges.hpp"
#include "scanforge/mesh.hpp"

namespace fs = std::filesystem;
using sftest::run_command;
using namespace sfjudge;

namespace {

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
  // As scripts/quickstart.sh does: the volume box simulate suggests (the object with a margin,
  // its bottom face just above the table top), then the DEFAULT reconstruction.
  const std::string meta = scanforge::io::read_file(cap / "scanforge_sim.json", std::size_t(1) << 20);
  const auto box = nlohmann::json::parse(meta).at("suggested_box").get<std::string>();
  ASSERT_EQ(run_command(cli + " reconstruct " + cap.string() + " -o " + stl.string() + " --box " + box + " -q", &out),
            0)
      << out;
  // One part, and MeshLab's genus the one ScanForge's own check computes. Not Spot's true
  // genus 0: at the defaults some simulated scans come out with a small handle or two (half of
  // seeds 1-8 at 120 frames, docs/ACCURACY.md), which makes no mesh less printable; the
  // accuracy benchmark records the genus per object.
  ASSERT_EQ(run_command(cli + " check " + stl.string(), &out), 0) << out;
  const long genus = sfjudge::parse_count(out, "genus");
  ASSERT_GE(genus, 0) << out;
  expect_printable_by_all(stl, 1, genus);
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
TEST(PrintCheck, RealRedwoodCapture) {
  SF_REQUIRE_SHARED(cap, "captures/redwood-5");
  reconstruct_and_judge(cap, "--voxel 0.02");
}
