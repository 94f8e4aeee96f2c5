// End-to-end: the CLI as a user runs it, from `simulate` to a printable STL, plus bad input.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>

#include "common/test_util.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/mesh.hpp"

namespace fs = std::filesystem;
using sftest::run_command;

namespace {
std::string cli() { return sftest::cli_path().string(); }
std::string spot() { return (sftest::source_dir() / "data" / "spot.obj").string(); }

// The volume box simulate suggests: the object with a margin, bottom just above the table.
std::string suggested_box(const fs::path& capture) {
  std::ifstream in(capture / "scanforge_sim.json");
  return nlohmann::json::parse(in)["suggested_box"].get<std::string>();
}

// One simulated capture shared by the tests of this file (simulating is the slow part).
const fs::path& spot_capture() {
  static sftest::TempDir dir("sf-cli");
  static fs::path cap = dir / "spot";
  static bool made = false;
  if (!made) {
    std::string out;
    int rc = run_command(cli() + " simulate " + spot() + " -o " + cap.string() + " --size 0.2 --frames 90 --seed 3 -q", &out);
    EXPECT_EQ(rc, 0) << out;
    made = true;
  }
  return cap;
}
}  // namespace

TEST(Cli, SimulateThenReconstructGivesAPrintableStlAndReport) {
  sftest::TempDir tmp("sf-cli-out");
  fs::path stl = tmp / "spot.stl", report = tmp / "report.json";
  std::string out;
  int rc = run_command(cli() + " reconstruct " + spot_capture().string() + " -o " + stl.string() + " --report " +
                           report.string() + " --box " + suggested_box(spot_capture()) + " -q",
                       &out);
  ASSERT_EQ(rc, 0) << out;
  scanforge::Mesh m = scanforge::read_mesh(stl);
  scanforge::MeshCheckReport chk = scanforge::check_mesh(m);
  EXPECT_TRUE(chk.printable) << scanforge::to_json(chk);
  EXPECT_EQ(chk.components, 1u);
  // Printer frame: millimetres, resting on z = 0, about 20 cm in its largest dimension.
  float zmin = 1e30f, lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
  for (auto& p : m.positions) {
    zmin = std::min(zmin, p.z);
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  }
  EXPECT_NEAR(zmin, 0.0f, 1e-3);
  float largest = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]});
  EXPECT_GT(largest, 150.0f);
  EXPECT_LT(largest, 260.0f);
  // The report agrees with the file.
  std::ifstream in(report);
  auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["mesh"]["triangles"].get<std::size_t>(), m.triangles.size());
  EXPECT_EQ(j["frames"]["read"].get<int>(), 90);
  EXPECT_GT(j["frames"]["integrated"].get<int>(), 80);
  EXPECT_TRUE(j["stage_seconds"].contains("integrate"));
}

TEST(Cli, EveryFormatAndTheSavedVolumeRoundTrip) {
  sftest::TempDir tmp("sf-cli-fmt");
  std::string out;
  fs::path vol = tmp / "v.npy";
  ASSERT_EQ(run_command(cli() + " reconstruct " + spot_capture().string() + " -o " + (tmp / "a.ply").string() +
                            " --box " + suggested_box(spot_capture()) + " --save-volume " + vol.string() + " -q",
                        &out),
            0)
      << out;
  EXPECT_TRUE(fs::exists(tmp / "v.json"));
  for (const char* ext : {"obj", "stl", "ply"}) {
    fs::path o = tmp / (std::string("b.") + ext);
    ASSERT_EQ(run_command(cli() + " mesh " + vol.string() + " -o " + o.string(), &out), 0) << out;
    ASSERT_EQ(run_command(cli() + " check " + o.string(), &out), 0) << out;
  }
  // The re-extracted mesh has the same triangles as the one written by reconstruct.
  auto a = scanforge::read_mesh(tmp / "a.ply"), b = scanforge::read_mesh(tmp / "b.ply");
  EXPECT_EQ(a.triangles.size(), b.triangles.size());
}

// --evidence-colors: the same mesh, each vertex coloured by what placed it (measured grey,
// inferred yellow, unobserved orange, box blue), in agreement with the report's closure areas;
// the same colours from `mesh` on the saved volume; refused before any work for STL.
TEST(Cli, EvidenceColorsMarkWhatTheScanMeasuredAndWhatItGuessed) {
  sftest::TempDir tmp("sf-cli-evidence");
  std::string out;
  const fs::path vol = tmp / "v.npy", report = tmp / "r.json";
  ASSERT_EQ(run_command(cli() + " reconstruct " + spot_capture().string() + " -o " + (tmp / "a.ply").string() +
                            " --box " + suggested_box(spot_capture()) + " --evidence-colors --save-volume " +
                            vol.string() + " --report " + report.string() + " -q",
                        &out),
            0)
      << out;
  ASSERT_EQ(run_command(cli() + " check " + (tmp / "a.ply").string(), &out), 0) << out;
  ASSERT_EQ(run_command(cli() + " mesh " + vol.string() + " -o " + (tmp / "b.ply").string(), &out), 0) << out;
  ASSERT_EQ(run_command(cli() + " mesh " + vol.string() + " --evidence-colors -o " + (tmp / "c.obj").string(), &out), 0)
      << out;
  const scanforge::Mesh a = scanforge::read_mesh(tmp / "a.ply"), b = scanforge::read_mesh(tmp / "b.ply"),
                        c = scanforge::read_mesh(tmp / "c.obj");
  EXPECT_TRUE(b.colors.empty());
  ASSERT_EQ(a.colors.size(), a.positions.size());
  EXPECT_EQ(c.colors, a.colors);
  ASSERT_EQ(a.positions.size(), b.positions.size());
  EXPECT_EQ(a.triangles, b.triangles);
  EXPECT_EQ(0, std::memcmp(a.positions.data(), b.positions.data(), a.positions.size() * sizeof(a.positions[0])));
  using scanforge::VertexEvidence;
  std::map<std::array<std::uint8_t, 3>, std::size_t> count;
  for (const auto& col : a.colors) ++count[col];
  std::size_t known = 0;
  for (VertexEvidence e : {VertexEvidence::measured, VertexEvidence::unobserved, VertexEvidence::box,
                           VertexEvidence::inferred})
    known += count[scanforge::evidence_color(e)];
  EXPECT_EQ(known, a.colors.size()) << "a colour outside the evidence palette";
  std::ifstream in(report);
  const auto j = nlohmann::json::parse(in);
  const double unobserved = j["closure"]["closed_against_unobserved_m2"].get<double>();
  const double box = j["closure"]["closed_against_box_m2"].get<double>();
  EXPECT_EQ(count[scanforge::evidence_color(VertexEvidence::unobserved)] > 0, unobserved > 0);
  const double inferred = j["closure"]["inferred_m2"].get<double>();
  EXPECT_GE(inferred, 0.0);
  if (inferred > 0) {
    EXPECT_GT(count[scanforge::evidence_color(VertexEvidence::inferred)], 0u);
  }
  EXPECT_LE(unobserved + inferred + box, j["mesh"]["area_m2"].get<double>());
  EXPECT_GT(box, 0.0);  // the flat base where the box cuts the feet
  EXPECT_GT(count[scanforge::evidence_color(VertexEvidence::box)], 0u);
  EXPECT_GT(count[scanforge::evidence_color(VertexEvidence::measured)], a.colors.size() / 2);
  // The scan session colours its mesh the same way.
  ASSERT_EQ(run_command(cli() + " scan " + spot_capture().string() + " --evidence-colors -q -o " +
                            (tmp / "s.ply").string(),
                        &out),
            0)
      << out;
  const scanforge::Mesh s = scanforge::read_mesh(tmp / "s.ply");
  EXPECT_EQ(s.colors.size(), s.positions.size());
  EXPECT_TRUE(scanforge::check_mesh(s).printable);
  // STL stores no colours: refused with exit code 2 before anything is read or written.
  for (const std::string& cmd :
       {"reconstruct " + spot_capture().string(), "mesh " + vol.string(), "scan " + spot_capture().string()}) {
    const fs::path stl = tmp / "x.stl";
    EXPECT_EQ(run_command(cli() + " " + cmd + " --evidence-colors -o " + stl.string(), &out), 2) << cmd << "\n" << out;
    EXPECT_NE(out.find(".ply or .obj"), std::string::npos) << out;
    EXPECT_FALSE(fs::exists(stl)) << cmd;
  }
}

TEST(Cli, BadInputFailsCleanlyAndLeavesNothing) {
  sftest::TempDir tmp("sf-cli-bad");
  fs::path o = tmp / "out.stl";
  struct Case {
    std::string args, must_mention;
  };
  fs::path empty = tmp / "empty";
  fs::create_directory(empty);
  fs::path colour_only = tmp / "colour";
  fs::create_directories(colour_only / "rgb");
  std::ofstream(colour_only / "rgb" / "000000.jpg") << "not really";
  std::vector<Case> cases = {
      {"reconstruct " + (tmp / "missing").string() + " -o " + o.string(), "missing"},
      {"reconstruct " + empty.string() + " -o " + o.string(), empty.string()},
      {"reconstruct " + colour_only.string() + " -o " + o.string(), "no depth"},
      {"reconstruct " + spot_capture().string() + " -o " + (tmp / "out.xyz").string(), "out.xyz"},
      {"reconstruct " + spot_capture().string() + " -o " + (tmp / "nofolder" / "o.stl").string(), "nofolder"},
      {"reconstruct " + spot_capture().string() + " -o " + o.string() + " --voxel -1", "voxel"},
      {"reconstruct " + spot_capture().string() + " -o " + o.string() + " --box 1,2,3", "box"},
      {"reconstruct " + spot_capture().string() + " -o " + o.string() + " --voxel 0.0001 --max-memory 64M", "--voxel"},
      {"check " + (tmp / "nothing.stl").string(), "nothing.stl"},
      {"mesh " + (tmp / "nothing.npy").string() + " -o " + o.string(), "nothing.npy"},
  };
  for (const auto& c : cases) {
    std::string out;
    int rc = run_command(cli() + " " + c.args, &out);
    EXPECT_NE(rc, 0) << c.args;
    EXPECT_NE(out.find(c.must_mention), std::string::npos) << c.args << "\n" << out;
    EXPECT_NE(out.find("error"), std::string::npos) << out;
    EXPECT_FALSE(fs::exists(o)) << c.args;
  }
  // Nothing but the inputs in the folder: no temporaries left behind.
  for (auto& e : fs::directory_iterator(tmp.path()))
    EXPECT_TRUE(e.path() == empty || e.path() == colour_only) << "left behind: " << e.path();
}

TEST(Cli, AFailedRunNeverDamagesAnExistingOutput) {
  sftest::TempDir tmp("sf-cli-keep");
  fs::path o = tmp / "keep.stl";
  std::ofstream(o) << "precious";
  std::string out;
  int rc = run_command(cli() + " reconstruct " + (tmp / "missing").string() + " -o " + o.string(), &out);
  EXPECT_NE(rc, 0);
  std::ifstream in(o);
  std::string s;
  std::getline(in, s);
  EXPECT_EQ(s, "precious");
}

TEST(Cli, ACommandLineThatDoesNotParseIsBadInputWithExitCodeTwo) {
  sftest::TempDir tmp("sf-cli-parse");
  const std::string o = (tmp / "out.stl").string();
  struct Case {
    std::string args, must_mention;
  };
  const std::vector<Case> cases = {
      {"reconstruct " + spot_capture().string() + " -o " + o + " --voxel abc", "--voxel"},
      {"reconstruct " + spot_capture().string() + " -o " + o + " --frobnicate", "--frobnicate"},
      {"reconstruct -o " + o, "INPUT"},
      {"frobnicate", "frobnicate"},
      {"", "subcommand"},
      {"mesh " + (tmp / "v.npy").string() + " -o " + o + " --threads many", "--threads"},
  };
  for (const auto& c : cases) {
    std::string out;
    EXPECT_EQ(run_command(cli() + " " + c.args, &out), 2) << c.args << "\n" << out;
    EXPECT_EQ(out.rfind("scanforge: error: ", 0), 0u) << c.args << "\n" << out;
    EXPECT_EQ(std::count(out.begin(), out.end(), '\n'), 1) << "one line: " << out;
    EXPECT_NE(out.find(c.must_mention), std::string::npos) << c.args << "\n" << out;
    EXPECT_FALSE(fs::exists(o)) << c.args;
  }
  std::string out;
  EXPECT_EQ(run_command(cli() + " --version", &out), 0) << out;
  EXPECT_NE(out.find("scanforge"), std::string::npos) << out;
}

TEST(Cli, HelpOnEverySubcommand) {
  for (const char* sub : {"reconstruct", "simulate", "check", "mesh"}) {
    std::string out;
    EXPECT_EQ(run_command(cli() + " " + sub + " --help", &out), 0) << sub;
    EXPECT_NE(out.find("Usage"), std::string::npos) << out;
  }
}

TEST(Cli, ColorFromTheCapturesImages) {
  sftest::TempDir tmp("sf-cli-color");
  std::string out;
  const fs::path cap = tmp / "cap";
  ASSERT_EQ(run_command(cli() + " simulate " + spot() + " -o " + cap.string() +
                            " --size 0.2 --frames 30 --seed 4 --color-size 384x288 -q",
                        &out),
            0)
      << out;
  EXPECT_TRUE(fs::exists(cap / "rgb" / "000029.png"));
  const fs::path ply = tmp / "c.ply", report = tmp / "r.json";
  ASSERT_EQ(run_command(cli() + " reconstruct " + cap.string() + " -o " + ply.string() + " --box " +
                            suggested_box(cap) + " --color --report " + report.string(),
                        &out),
            0)
      << out;
  EXPECT_NE(out.find("colour      "), std::string::npos) << out;
  const scanforge::Mesh m = scanforge::read_mesh(ply);
  EXPECT_EQ(m.colors.size(), m.positions.size());
  std::ifstream in(report);
  const auto j = nlohmann::json::parse(in);
  EXPECT_EQ(j["color"]["frames_with_color"].get<int>(), 30);
  EXPECT_GT(j["color"]["seen_share"].get<double>(), 0.5);
  // STL has no colours: refused before any work, nothing written, exit status 2.
  const fs::path stl = tmp / "c.stl";
  EXPECT_NE(run_command(cli() + " reconstruct " + cap.string() + " -o " + stl.string() + " --color -q", &out), 0);
  EXPECT_NE(out.find("vertex colours need a .ply or .obj"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(stl));
  // A colour size of another aspect ratio than the depth maps is refused.
  EXPECT_NE(run_command(cli() + " simulate " + spot() + " -o " + (tmp / "bad").string() +
                            " --frames 2 --color-size 300x100 -q",
                        &out),
            0);
  EXPECT_NE(out.find("another aspect ratio"), std::string::npos) << out;
  EXPECT_FALSE(fs::exists(tmp / "bad"));
}
