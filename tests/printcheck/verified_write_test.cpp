// The last step of every command that writes an extracted mesh: the mesh is checked while its
// bytes are written, and a mesh that fails the check never reaches the output path.
#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include "common/test_util.hpp"
#include "mesh/mesh_fixtures.hpp"
#include "pipeline/verified_write.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

using namespace scanforge;
namespace fs = std::filesystem;

namespace {
std::string bytes_of(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}
}  // namespace

TEST(VerifiedWrite, PrintableMeshIsWritten) {
  sftest::TempDir dir("sf-verified");
  for (const char* name : {"cube.stl", "cube.ply", "cube.obj"}) {
    const fs::path p = dir / name;
    pipeline_detail::write_verified_mesh(p, sftest::make_cube(), mesh_format_from_path(p));
    const Mesh back = read_mesh(p);
    EXPECT_EQ(back.triangles.size(), 12u);
    EXPECT_TRUE(check_mesh(back).printable);
  }
  EXPECT_EQ(sftest::entry_count(dir.path()), 3u);
}

TEST(VerifiedWrite, UnprintableMeshIsNotWrittenAndTheOldFileStays) {
  sftest::TempDir dir("sf-verified");
  const fs::path p = dir / "out.stl";
  write_mesh(p, sftest::make_tetrahedron());
  const std::string before = bytes_of(p);
  Mesh open = sftest::make_cube();
  open.triangles.pop_back();  // a hole: three boundary edges
  Mesh inward = sftest::flipped(sftest::make_cube());
  for (const Mesh* m : {&open, &inward}) {
    try {
      pipeline_detail::write_verified_mesh(p, *m, MeshFormat::stl);
      ADD_FAILURE() << "expected Error(internal)";
    } catch (const Error& e) {
      EXPECT_EQ(e.kind(), ErrorKind::internal);
      const std::string what = e.what();
      EXPECT_NE(what.find("out.stl: not written"), std::string::npos) << what;
      EXPECT_NE(what.find(m == &open ? "boundary edge" : "non-positive volume"), std::string::npos) << what;
    }
    EXPECT_EQ(bytes_of(p), before);
    EXPECT_EQ(sftest::entry_count(dir.path()), 1u);  // no temporary left behind
  }
}

TEST(VerifiedWrite, WriteErrorsStillSurfaceWhileTheCheckRuns) {
  sftest::TempDir dir("sf-verified");
  const fs::path p = dir / "missing-folder" / "out.stl";
  try {
    pipeline_detail::write_verified_mesh(p, sftest::make_cube(), MeshFormat::stl);
    ADD_FAILURE() << "expected Error(io)";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::io) << e.what();
    EXPECT_NE(std::string(e.what()).find("out.stl"), std::string::npos) << e.what();
  }
  EXPECT_EQ(sftest::entry_count(dir.path()), 0u);
}
