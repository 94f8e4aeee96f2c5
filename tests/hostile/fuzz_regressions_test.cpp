// Replays every input the fuzzers found (fuzz/regressions/<target>/) and every committed seed
// (fuzz/corpus/<target>/) through the parser its target drives, in the normal and in the
// sanitizer builds of the test suite. Each must either parse or give exactly scanforge::Error
// whose message names the file and is one clean line; under ASan/UBSan a crash, leak or UB in
// one of them fails the test run. The libFuzzer targets (fuzz/targets/) make the same calls
// with the same limits; scripts/fuzz.sh also replays these files through the targets themselves.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>

#include "capture/capture_internal.hpp"
#include "common/test_util.hpp"
#include "image/test_writers.hpp"
#include "image/image_io.hpp"
#include "io/file_io.hpp"
#include "mesh/mesh_io_internal.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "volume/volume_npy_internal.hpp"

namespace fs = std::filesystem;
using namespace scanforge;
using namespace scanforge::capture_detail;

namespace {

using Parser = std::function<void(const std::string& bytes, const std::string& name)>;

std::span<const std::uint8_t> bytes_of(const std::string& s) {
  return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

Limits with(const std::function<void(Limits&)>& f) {
  Limits l = default_limits();
  f(l);
  return l;
}

/// The parser each fuzz target drives, with the limits that target uses.
const std::map<std::string, Parser>& parsers() {
  static const std::map<std::string, Parser> p = [] {
    std::map<std::string, Parser> m;
    m["png_depth"] = [](const std::string& b, const std::string& n) {
      auto img = image::decode_png_u16(bytes_of(b), n, default_limits());
      EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * std::size_t(img.height));
    };
    m["png_confidence"] = [](const std::string& b, const std::string& n) {
      auto img = image::decode_png_u8(bytes_of(b), n, default_limits());
      EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * std::size_t(img.height));
    };
    m["color_image"] = [](const std::string& b, const std::string& n) {
      for (int min_width : {0, 64}) {  // full size and DCT-scaled, as the fuzz target decodes
        auto img = image::decode_color_image(bytes_of(b), n, default_limits(), min_width);
        EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * std::size_t(img.height));
      }
    };
    m["exr_depth"] = [](const std::string& b, const std::string& n) {
      auto img = image::decode_exr_depth(bytes_of(b), n, default_limits());
      EXPECT_EQ(img.pixels.size(), std::size_t(img.width) * std::size_t(img.height));
    };
    m["stray_odometry"] = [](const std::string& b, const std::string& n) {
      (void)parse_odometry_text(b, n, with([](Limits& l) { l.max_frames = 100000; }));
    };
    m["stray_camera_matrix"] = [](const std::string& b, const std::string& n) {
      Mat3d K = parse_camera_matrix_text(b, n);
      EXPECT_GT(K.m[0][0], 0);
    };
    m["record3d_metadata"] = [](const std::string& b, const std::string& n) {
      std::vector<NumberedFile> depth;
      for (long long id : {0LL, 1LL, 2LL, 3LL, 5LL, 7LL, 1000000LL})
        depth.push_back({id, std::to_string(id), fs::path("fuzz/depth") / (std::to_string(id) + ".exr")});
      CaptureData d;
      apply_record3d_metadata(b, n, depth, default_limits(), d);
      EXPECT_EQ(d.frames.size(), depth.size());
    };
    m["seven_scenes_pose"] = [](const std::string& b, const std::string& n) {
      auto v = parse_numbers_text(b, n, 16, "a 4x4 camera-to-world matrix");
      ASSERT_EQ(v.size(), 16u);
      (void)pose_from_matrix(v.data());
    };
    m["seven_scenes_intrinsics"] = [](const std::string& b, const std::string& n) {
      CameraIntrinsics K = parse_intrinsics_text(b, n);
      EXPECT_GT(K.fx, 0);
    };
    m["redwood_log"] = [](const std::string& b, const std::string& n) {
      (void)parse_redwood_log_text(b, n, with([](Limits& l) { l.max_frames = 20000; }));
    };
    m["redwood_intrinsics"] = [](const std::string& b, const std::string& n) {
      auto r = parse_redwood_intrinsics_text(b, n, default_limits());
      EXPECT_GT(r.K.fx, 0);
    };
    // The per-frame camera files (fuzz/targets/camera_files.cpp, its limits).
    const Limits camera_limits = with([](Limits& l) { l.max_frames = 20000; });
    m["polycam_camera"] = [camera_limits](const std::string& b, const std::string& n) {
      EXPECT_GT(parse_polycam_camera_text(b, n, camera_limits).K.fx, 0);
    };
    m["scanner3d_frame"] = [camera_limits](const std::string& b, const std::string& n) {
      EXPECT_GT(parse_scanner3d_frame_text(b, n, camera_limits).K.fx, 0);
    };
    m["jpeg_size"] = [camera_limits](const std::string& b, const std::string& n) {
      const auto wh = parse_jpeg_size(b, n, true, camera_limits);
      ASSERT_TRUE(wh.has_value());
      EXPECT_GE(wh->first, 1);
      EXPECT_GE(wh->second, 1);
    };
    m["arkitscenes_pincam"] = [camera_limits](const std::string& b, const std::string& n) {
      EXPECT_GT(parse_pincam_text(b, n, camera_limits).K.fx, 0);
    };
    m["arkitscenes_traj"] = [camera_limits](const std::string& b, const std::string& n) {
      const auto traj = parse_arkit_traj_text(b, n, camera_limits);
      for (std::size_t i = 1; i < traj.size(); ++i) EXPECT_LE(traj[i - 1].timestamp_s, traj[i].timestamp_s);
    };
    const Limits mesh_limits = with([](Limits& l) { l.max_mesh_vertices = l.max_mesh_triangles = 200000; });
    const std::pair<const char*, MeshFormat> meshes[] = {
        {"mesh_stl", MeshFormat::stl}, {"mesh_obj", MeshFormat::obj}, {"mesh_ply", MeshFormat::ply}, {"mesh_off", MeshFormat::off}};
    for (const auto& [t, f] : meshes)
      m[t] = [f = f, mesh_limits](const std::string& b, const std::string& n) {
        Mesh mesh = meshio::decode_mesh(b, f, n, mesh_limits);
        for (const auto& tri : mesh.triangles)
          for (std::uint32_t i : tri) ASSERT_LT(i, mesh.positions.size());
        (void)check_mesh(mesh);
      };
    m["volume_npy"] = [](const std::string& all, const std::string& n) {
      std::string_view npy = all,
                       side = R"({"format": "scanforge-tsdf-1", "origin_m": [0, 0, 0], "voxel_size_m": 0.002})";
      const std::size_t cut = all.rfind("#SIDECAR#");
      if (cut != std::string::npos) {
        npy = std::string_view(all).substr(0, cut);
        side = std::string_view(all).substr(cut + 9);
      }
      (void)volume_detail::decode_volume(npy, side, n, with([](Limits& l) { l.max_volume_bytes = std::size_t(64) << 20; }));
    };
    return m;
  }();
  return p;
}

/// The name a target passes for its input (the messages must start with it).
std::string name_for(const std::string& target) {
  static const std::map<std::string, std::string> n = {
      {"png_depth", "fuzz/depth.png"},           {"png_confidence", "fuzz/confidence.png"},
      {"color_image", "fuzz/color.jpg"},
      {"exr_depth", "fuzz/0.exr"},               {"stray_odometry", "fuzz/odometry.csv"},
      {"stray_camera_matrix", "fuzz/camera_matrix.csv"}, {"record3d_metadata", "fuzz/metadata.json"},
      {"seven_scenes_pose", "fuzz/frame-000000.pose.txt"}, {"seven_scenes_intrinsics", "fuzz/camera-intrinsics.txt"},
      {"redwood_log", "fuzz/trajectory.log"},   {"redwood_intrinsics", "fuzz/camera_primesense.json"},
      {"mesh_stl", "fuzz/mesh.stl"},             {"mesh_obj", "fuzz/mesh.obj"},
      {"mesh_ply", "fuzz/mesh.ply"},             {"mesh_off", "fuzz/mesh.off"},
      {"volume_npy", "fuzz/volume.npy"},
      {"polycam_camera", "fuzz/1700000000100000.json"}, {"scanner3d_frame", "fuzz/frame_00000.json"},
      {"jpeg_size", "fuzz/frame_00000.jpg"},     {"arkitscenes_pincam", "fuzz/41069025_6845.759.pincam"},
      {"arkitscenes_traj", "fuzz/lowres_wide.traj"}};
  return n.at(target);
}

struct Tally {
  std::size_t parsed = 0, rejected = 0;
};

Tally replay(const fs::path& root) {
  Tally t;
  std::error_code ec;
  for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_directory()) continue;
    const std::string target = it->path().filename().string();
    auto p = parsers().find(target);
    if (p == parsers().end()) {
      ADD_FAILURE() << it->path() << ": no parser for fuzz target '" << target << "' in this test";
      continue;
    }
    const std::string name = name_for(target);
    for (const auto& f : fs::directory_iterator(it->path())) {
      SCOPED_TRACE(f.path().string());
      const std::string bytes = sftest::read_bytes(f.path());
      try {
        p->second(bytes, name);
        ++t.parsed;
      } catch (const Error& e) {
        const std::string msg = e.what();
        // volume_npy errors name volume.npy or its sidecar volume.json.
        const std::string prefix = target == "volume_npy" ? "fuzz/volume." : name;
        EXPECT_EQ(msg.rfind(prefix, 0), 0u) << "message does not start with the file name: " << msg;
        EXPECT_NE(e.kind(), ErrorKind::internal) << msg;
        for (char ch : msg)
          EXPECT_FALSE((static_cast<unsigned char>(ch) < 0x20 && ch != '\t') || ch == 0x7f)
              << "control character in: " << io::printable(msg, 400);
        ++t.rejected;
      } catch (const std::exception& e) {
        ADD_FAILURE() << "not a scanforge::Error: " << e.what();
      }
    }
  }
  return t;
}

}  // namespace

TEST(FuzzRegressions, EveryKeptFindingIsRejectedCleanly) {
  const fs::path root = sftest::source_dir() / "fuzz" / "regressions";
  ASSERT_TRUE(fs::is_directory(root)) << root;
  Tally t = replay(root);
  EXPECT_GT(t.parsed + t.rejected, 0u) << "no regression inputs under " << root;
  std::printf("fuzz regressions: %zu rejected cleanly, %zu parsed\n", t.rejected, t.parsed);
}

TEST(FuzzRegressions, EveryCommittedSeedRunsClean) {
  const fs::path root = sftest::source_dir() / "fuzz" / "corpus";
  ASSERT_TRUE(fs::is_directory(root)) << root;
  Tally t = replay(root);
  // Most seeds are valid files: the parsers must accept them.
  EXPECT_GT(t.parsed, t.rejected);
  std::printf("fuzz seeds: %zu parsed, %zu rejected cleanly\n", t.parsed, t.rejected);
}

TEST(FuzzRegressions, EveryTargetHasSeeds) {
  for (const auto& [target, parser] : parsers()) {
    const fs::path d = sftest::source_dir() / "fuzz" / "corpus" / target;
    EXPECT_TRUE(fs::is_directory(d) && !fs::is_empty(d)) << "no committed seeds for fuzz target " << target << " in " << d;
  }
}
