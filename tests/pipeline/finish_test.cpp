// The finish step (volume -> mesh -> file) as a library call: the volume's owner may free it
// once the extraction is done (FinishOptions::release_volume), and the mesh written is then the
// same as when the volume stays alive; `mesh V.npy` (remesh) frees its loaded volume that way.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <iterator>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "common/test_util.hpp"
#include "extract/extract_fixtures.hpp"
#include "scanforge/error.hpp"
#include "scanforge/pipeline.hpp"

namespace {

using namespace scanforge;
using namespace sfx;

std::string file_bytes(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

TsdfVolume sphere_volume() {
  const VolumeGeometry g = make_geometry(40, 40, 40, 0.005);
  return sample_sdf(g, 0.02, [&](Vec3d p) { return sphere_sdf(p, {0.1, 0.1, 0.1}, 0.06); });
}

TEST(Finish, ReleasingTheVolumeAfterTheExtractionWritesTheSameMesh) {
  sftest::TempDir dir("finish");
  for (const char* ext : {".stl", ".ply"}) {
    FinishOptions kept;
    kept.output = dir / (std::string("kept") + ext);
    const TsdfVolume a = sphere_volume();
    const FinishReport ra = finish_volume(a, kept);

    // The owner frees the volume in the callback: ASan (the CI's sanitizer stage) would report
    // any read of it after that.
    std::optional<TsdfVolume> owned(sphere_volume());
    FinishOptions freed;
    freed.output = dir / (std::string("freed") + ext);
    int calls = 0;
    bool output_existed = true;
    freed.release_volume = [&] {
      ++calls;
      output_existed = std::filesystem::exists(freed.output);
      owned.reset();
    };
    const FinishReport rb = finish_volume(*owned, freed);
    EXPECT_EQ(calls, 1);
    EXPECT_FALSE(output_existed) << "released after the file was written, not before";
    EXPECT_FALSE(owned.has_value());
    EXPECT_EQ(ra.triangles, rb.triangles);
    EXPECT_GT(rb.triangles, 0u);
    EXPECT_EQ(file_bytes(kept.output), file_bytes(freed.output)) << ext;
  }
}

TEST(Finish, ProgressReportsTheExtractionAndTheWriteInOrder) {
  sftest::TempDir dir("finish");
  const TsdfVolume v = sphere_volume();
  FinishOptions fo;
  fo.output = dir / "p.stl";
  std::vector<std::pair<std::string, double>> calls;
  std::vector<bool> output_existed;
  fo.progress = [&](const std::string& stage, double x) {
    calls.emplace_back(stage, x);
    output_existed.push_back(std::filesystem::exists(fo.output));
  };
  finish_volume(v, fo);
  const std::vector<std::pair<std::string, double>> expected{
      {"extract", 0.0}, {"extract", 1.0}, {"write", 0.0}, {"write", 1.0}};
  EXPECT_EQ(calls, expected);
  // The write's 100 % comes once the file is in place, its 0 % before.
  EXPECT_EQ(output_existed, (std::vector<bool>{false, false, false, true}));
}

TEST(Finish, TheVolumeIsNotReleasedWhenTheExtractionFails) {
  sftest::TempDir dir("finish");
  const VolumeGeometry g = make_geometry(16, 16, 16, 0.01);
  TsdfVolume empty = sample_sdf(g, 0.04, [](Vec3d) { return 1.0; });  // all outside: no surface
  FinishOptions fo;
  fo.output = dir / "none.stl";
  int calls = 0;
  fo.release_volume = [&] { ++calls; };
  try {
    finish_volume(empty, fo);
    FAIL() << "expected no_surface";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::no_surface) << e.what();
  }
  EXPECT_EQ(calls, 0);
  EXPECT_FALSE(std::filesystem::exists(fo.output));
}

TEST(Finish, RemeshFreesItsVolumeBeforeWritingAndCallsTheCallerToo) {
  sftest::TempDir dir("finish");
  const TsdfVolume v = sphere_volume();
  save_volume(dir / "v.npy", v);
  FinishOptions direct;
  direct.output = dir / "direct.stl";
  finish_volume(v, direct);

  RemeshOptions ro;
  ro.volume = dir / "v.npy";
  ro.finish.output = dir / "remeshed.stl";
  int calls = 0;
  ro.finish.release_volume = [&] { ++calls; };
  const FinishReport r = remesh(ro);
  EXPECT_EQ(calls, 1);
  EXPECT_GT(r.triangles, 0u);
  EXPECT_EQ(file_bytes(direct.output), file_bytes(ro.finish.output));
}

}  // namespace
