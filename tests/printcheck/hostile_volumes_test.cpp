// The watertight guarantee against hostile volumes, judged by tools nobody here wrote: each
// volume below is saved as .npy, meshed by `scanforge mesh` exactly as a user would, and the
// STL it writes must pass PrusaSlicer, admesh and MeshLab with no repair, with `scanforge
// check` agreeing. Volumes with no surface must fail with exit code 5 and write nothing.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "common/test_util.hpp"
#include "extract/extract_fixtures.hpp"
#include "printcheck/judges.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace fs = std::filesystem;
using namespace scanforge;
using namespace sfjudge;
using namespace sfx;

namespace {

constexpr double kVoxel = 0.002;

#define SF_REQUIRE_JUDGES()            \
  SF_REQUIRE_TOOL("prusa-slicer");     \
  SF_REQUIRE_TOOL("admesh");           \
  SF_REQUIRE_TOOL("meshlabserver");    \
  SF_REQUIRE_TOOL("xvfb-run")

// Saves `vol`, meshes it with the CLI and returns the CLI's exit code; `stl` is the output.
int mesh_with_cli(const TsdfVolume& vol, const fs::path& dir, const std::string& extra, fs::path* stl,
                  std::string* out) {
  const fs::path npy = dir / "v.npy";
  save_volume(npy, vol);
  *stl = dir / "out.stl";
  return run_command(sftest::cli_path().string() + " mesh " + npy.string() + " -o " + stl->string() + " " + extra,
                     out);
}

void judge(const TsdfVolume& vol, const std::string& extra = "") {
  sftest::TempDir tmp("sf-hostile-vol");
  fs::path stl;
  std::string out;
  ASSERT_EQ(mesh_with_cli(vol, tmp.path(), extra, &stl, &out), 0) << out;
  const MeshCheckReport r = check_mesh(read_mesh(stl));
  ASSERT_TRUE(r.printable) << out;
  expect_printable_by_all(stl, r.components);
}

TsdfVolume noise_volume(int n, std::uint64_t seed, bool quantised) {
  TsdfVolume v(make_geometry(n, n, n, kVoxel, {0.1, -0.2, 0.3}));
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<float> t(-1.f, 1.f), w(0.f, 3.f);
  for (std::size_t i = 0; i < v.size(); ++i) {
    float value = t(rng);
    if (quantised) value = std::round(value * 1.5f) / 1.5f;  // many exact zeros and +-1
    v.data()[i] = Voxel{value, w(rng)};
  }
  v.mark_all_touched();
  return v;
}

}  // namespace

TEST(PrintCheckHostileVolume, PureNoiseWithUnobservedVoxels) {
  SF_REQUIRE_JUDGES();
  judge(noise_volume(24, 1, false));
  judge(noise_volume(20, 2, false), "--keep-all");
}

TEST(PrintCheckHostileVolume, QuantisedNoiseWithExactZeros) {
  SF_REQUIRE_JUDGES();
  judge(noise_volume(24, 3, true), "--keep-all");
}

TEST(PrintCheckHostileVolume, SingleVoxelFeatures) {
  SF_REQUIRE_JUDGES();
  TsdfVolume v(make_geometry(30, 30, 30, kVoxel));
  for (int k = 0; k < 30; ++k)
    for (int j = 0; j < 30; ++j)
      for (int i = 0; i < 30; ++i)
        v.at(i, j, k) = Voxel{(i % 4 == 1 && j % 4 == 1 && k % 4 == 1) ? -0.5f : 0.5f, 1.f};
  v.mark_all_touched();
  judge(v, "--keep-all");
}

TEST(PrintCheckHostileVolume, SurfaceCrossingEveryFaceOfTheBox) {
  SF_REQUIRE_JUDGES();
  const VolumeGeometry g = make_geometry(40, 36, 32, kVoxel);
  // A sphere bigger than the box, centred off-centre: it leaves through all six faces.
  judge(sample_sdf(g, 4 * kVoxel, [&](Vec3d p) { return sphere_sdf(p, {0.035, 0.03, 0.033}, 0.045); }));
}

TEST(PrintCheckHostileVolume, ObjectSeenFromOneSideOnly) {
  SF_REQUIRE_JUDGES();
  const VolumeGeometry g = make_geometry(40, 40, 40, kVoxel);
  TsdfVolume v = sample_sdf(g, 4 * kVoxel, [&](Vec3d p) { return sphere_sdf(p, {0.04, 0.04, 0.04}, 0.025); });
  for (int k = 0; k < 40; ++k)
    for (int j = 0; j < 40; ++j)
      for (int i = 20; i < 40; ++i) v.at(i, j, k).weight = 0;  // the far half never seen
  judge(v);
}

TEST(PrintCheckHostileVolume, PlateThinnerThanAVoxel) {
  SF_REQUIRE_JUDGES();
  const VolumeGeometry g = make_geometry(30, 30, 30, kVoxel);
  judge(sample_sdf(g, 4 * kVoxel, [&](Vec3d p) {
    return box_sdf(p, {0.01, 0.01, 0.0296}, {0.05, 0.05, 0.0304});  // 0.8 mm thick at 2 mm voxels
  }));
}

TEST(PrintCheckHostileVolume, NoSurfaceIsAnErrorAndWritesNothing) {
  for (const float value : {-1.f, 1.f, 0.f}) {
    SCOPED_TRACE(value);
    TsdfVolume v(make_geometry(16, 16, 16, kVoxel));
    for (std::size_t i = 0; i < v.size(); ++i) v.data()[i] = Voxel{value, 1.f};
    v.mark_all_touched();
    sftest::TempDir tmp("sf-hostile-nosurf");
    fs::path stl;
    std::string out;
    EXPECT_EQ(mesh_with_cli(v, tmp.path(), "", &stl, &out), exit_code_for(ErrorKind::no_surface)) << out;
    EXPECT_NE(out.find("no surface"), std::string::npos) << out;
    EXPECT_FALSE(fs::exists(stl));
  }
}
