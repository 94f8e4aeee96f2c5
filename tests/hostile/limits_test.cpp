// Resource limits: each bound is checked before the allocation it guards, and exceeding it is
// Error(limit_exceeded) (exit code 3) whose message names the file, the limit and the option
// that raises it; raising that option makes the same input pass. Small inputs against lowered
// limits stand in for the absurd files of the hostile corpus (which claim sizes that would need
// terabytes), so that each test also proves the raised limit lets a good file through.
#include <gtest/gtest.h>

#include <fstream>

#include "common/test_util.hpp"
#include "image/test_writers.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/error.hpp"
#include "scanforge/limits.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace fs = std::filesystem;
using scanforge::Error;
using scanforge::ErrorKind;
using scanforge::Limits;

namespace {

const std::string kTetra = "v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

std::string cli() { return sftest::cli_path().string(); }

/// Runs a command; expects the limit exit code and a message naming `file` and `flag`.
void expect_limit(const std::string& cmd, const fs::path& file, const std::string& flag) {
  SCOPED_TRACE(cmd);
  std::string out;
  const int rc = sftest::run_command(cmd, &out);
  EXPECT_EQ(rc, scanforge::exit_code_for(ErrorKind::limit_exceeded)) << out;
  EXPECT_NE(out.find("scanforge: error: " + file.string()), std::string::npos) << out;
  EXPECT_NE(out.find(flag), std::string::npos) << out;
}

/// Runs a command that must get past the limit (it may still fail later for other reasons,
/// but not with the limit's exit code).
void expect_not_limit(const std::string& cmd) {
  SCOPED_TRACE(cmd);
  std::string out;
  const int rc = sftest::run_command(cmd, &out);
  EXPECT_NE(rc, scanforge::exit_code_for(ErrorKind::limit_exceeded)) << out;
  EXPECT_EQ(out.find("--max-"), std::string::npos) << out;
}

template <class F>
std::string limit_error(F&& f) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(int(e.kind()), int(ErrorKind::limit_exceeded)) << e.what();
    return e.what();
  }
  ADD_FAILURE() << "no limit error";
  return "";
}

void write_stray(const fs::path& root, int frames, int w, int h) {
  std::string odo = "timestamp, frame, x, y, z, qx, qy, qz, qw\n";
  for (int i = 0; i < frames; ++i) {
    char id[16];
    std::snprintf(id, sizeof id, "%06d", i);
    sftest::write_bytes(root / "depth" / (std::string(id) + ".png"),
                        sftest::png_u16(w, h, std::vector<std::uint16_t>(std::size_t(w) * h, 500)));
    odo += std::to_string(i) + ", " + id + ", 0, 0, 0, 0, 0, 0, 1\n";
  }
  sftest::write_bytes(root / "odometry.csv", odo);
  sftest::write_bytes(root / "camera_matrix.csv", "20, 0, 8\n0, 20, 6\n0, 0, 1\n");
}

void drain(const fs::path& folder, const Limits& l) {
  scanforge::CaptureOptions o;
  o.limits = l;
  auto src = scanforge::open_capture(folder, o);
  scanforge::Frame f;
  while (src->next(f)) {
  }
}

}  // namespace

TEST(Limits, DefaultVolumeBudgetComesFromTheMachinesMemory) {
  const std::size_t phys = scanforge::physical_memory_bytes();
  ASSERT_GT(phys, 0u) << "sysconf cannot tell this machine's memory";
  const std::size_t budget = scanforge::default_limits().max_volume_bytes;
  EXPECT_GE(budget, std::size_t(256) << 20);
  EXPECT_LE(budget, std::max(phys / 2, std::size_t(256) << 20));
  EXPECT_GT(budget, 0u);
}

TEST(Limits, MeshVerticesAndTrianglesViaCheckAndSimulate) {
  sftest::TempDir t("sf-limits");
  const fs::path m = t / "tetra.obj";
  sftest::write_bytes(m, kTetra);
  expect_limit(cli() + " check " + m.string() + " --max-mesh-vertices 3", m, "--max-mesh-vertices");
  expect_limit(cli() + " check " + m.string() + " --max-mesh-triangles 3", m, "--max-mesh-triangles");
  expect_not_limit(cli() + " check " + m.string() + " --max-mesh-vertices 4 --max-mesh-triangles 4");
  expect_limit(cli() + " simulate " + m.string() + " -o " + (t / "sim").string() + " --max-mesh-triangles 2 -q", m,
               "--max-mesh-triangles");
  EXPECT_FALSE(fs::exists(t / "sim") && !fs::is_empty(t / "sim"));
  // Binary STL: the count in the header is checked against the limit before the triangles
  // are stored.
  Limits l = scanforge::default_limits();
  l.max_mesh_triangles = 3;
  scanforge::Mesh tetra;
  tetra.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  tetra.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  sftest::write_bytes(t / "claims.stl", scanforge::encode_mesh(tetra, scanforge::MeshFormat::stl));
  const std::string msg = limit_error([&] { (void)scanforge::read_mesh(t / "claims.stl", l); });
  EXPECT_NE(msg.find((t / "claims.stl").string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("--max-mesh-triangles"), std::string::npos) << msg;
}

TEST(Limits, ImageSidePixelsFramesTextAndJsonInCaptures) {
  sftest::TempDir t("sf-limits");
  const fs::path cap = t / "cap";
  write_stray(cap, 3, 16, 12);
  Limits ok = scanforge::default_limits();
  EXPECT_NO_THROW(drain(cap, ok));
  const fs::path png0 = cap / "depth" / "000000.png";
  Limits l = ok;
  l.max_image_side = 15;
  std::string msg = limit_error([&] { drain(cap, l); });
  EXPECT_NE(msg.find(png0.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("--max-image-side"), std::string::npos) << msg;
  l = ok;
  l.max_image_pixels = 16 * 12 - 1;
  msg = limit_error([&] { drain(cap, l); });
  EXPECT_NE(msg.find(png0.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("--max-image-pixels"), std::string::npos) << msg;
  l = ok;
  l.max_frames = 2;
  msg = limit_error([&] { drain(cap, l); });
  EXPECT_NE(msg.find("--max-frames"), std::string::npos) << msg;
  l = ok;
  l.max_text_bytes = 20;
  msg = limit_error([&] { drain(cap, l); });
  EXPECT_NE(msg.find("--max-text-bytes"), std::string::npos) << msg;

  // Record3D metadata.json nesting.
  const fs::path r3d = t / "r3d";
  sftest::ExrSpec s;
  s.width = 6, s.height = 8;
  sftest::write_exr_reference(r3d / "depth" / "0.exr", s, std::vector<float>(48, 0.5f));
  sftest::write_bytes(r3d / "metadata.json", R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"poses":[[0,0,0,1,0,0,0]]})");
  EXPECT_NO_THROW(drain(r3d, ok));
  l = ok;
  l.max_json_depth = 2;  // the file nests 3 deep (object, poses, pose)
  msg = limit_error([&] { drain(r3d, l); });
  EXPECT_NE(msg.find((r3d / "metadata.json").string()), std::string::npos) << msg;
  EXPECT_NE(msg.find("--max-json-depth"), std::string::npos) << msg;
}

TEST(Limits, VolumeMemoryAndSidecarDepthViaMesh) {
  sftest::TempDir t("sf-limits");
  scanforge::VolumeGeometry g;
  g.nx = 40, g.ny = 40, g.nz = 40, g.voxel_size_m = 0.002;
  scanforge::TsdfVolume v(g);
  const fs::path npy = t / "v.npy";
  scanforge::save_volume(npy, v);
  const fs::path out = t / "out.stl";
  // 64000 voxels of 8 bytes: 512 KB; a 100 KB budget is refused before the voxels are read.
  expect_limit(cli() + " mesh " + npy.string() + " -o " + out.string() + " --max-memory 100K", npy, "--max-memory");
  EXPECT_FALSE(fs::exists(out));
  expect_limit(cli() + " mesh " + npy.string() + " -o " + out.string() + " --max-json-depth 1",
               fs::path(npy).replace_extension(".json"), "--max-json-depth");
  EXPECT_FALSE(fs::exists(out));
  expect_not_limit(cli() + " mesh " + npy.string() + " -o " + out.string() + " --max-memory 10M");
}

TEST(Limits, ReconstructRefusesAVolumeOverItsMemoryBudgetBeforeAllocating) {
  sftest::TempDir t("sf-limits");
  const fs::path cap = t / "cap";
  write_stray(cap, 2, 16, 12);
  const fs::path out = t / "out.stl";
  // A 2 m box at 2 mm voxels is 10^9 voxels (8 GB): refused under a 1 GB budget, instantly.
  std::string o;
  const int rc = sftest::run_command(cli() + " reconstruct " + cap.string() + " -o " + out.string() +
                                         " --box -1,-1,-1,1,1,1 --max-memory 1G -q",
                                     &o);
  EXPECT_EQ(rc, scanforge::exit_code_for(ErrorKind::limit_exceeded)) << o;
  EXPECT_NE(o.find("--max-memory"), std::string::npos) << o;
  EXPECT_FALSE(fs::exists(out));
}
