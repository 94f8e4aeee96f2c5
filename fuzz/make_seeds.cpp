// fuzz_make_seeds OUT_DIR [--shared DATA_DIR]: writes small, valid seed inputs for every fuzz
// target into OUT_DIR/<target>/ (the committed fuzz/corpus/ was made with it). With --shared it
// writes seeds taken from the real captures and meshes of ../shared/data instead (scripts/fuzz.sh
// does this at run time: they are not ours to commit): real files copied as they are where they
// are small (depth/confidence PNGs, EXRs, text files), crops of the larger depth maps, and the
// first few hundred triangles of each reference mesh in every mesh format. Images are written with
// libpng and OpenEXR directly (tests/image/test_writers.hpp), meshes and volumes with the
// project's writers.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "../tests/image/test_writers.hpp"
#include <nlohmann/json.hpp>

#include "image/image_io.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace fs = std::filesystem;
using namespace scanforge;

namespace {
fs::path g_out;
void put(const std::string& target, const std::string& name, const std::string& bytes) {
  sftest::write_bytes(g_out / target / name, bytes);
}

Mesh tetra() {
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.triangles = {{0, 2, 1}, {0, 1, 3}, {0, 3, 2}, {1, 2, 3}};
  return m;
}
Mesh cube_with_normals() {
  Mesh m;
  for (int i = 0; i < 8; ++i) {
    Vec3f p{float(i & 1), float((i >> 1) & 1), float((i >> 2) & 1)};
    m.positions.push_back(p);
    m.normals.push_back({p.x - 0.5f, p.y - 0.5f, p.z - 0.5f});
  }
  m.triangles = {{0, 2, 1}, {1, 2, 3}, {4, 5, 6}, {5, 7, 6}, {0, 1, 4}, {1, 5, 4},
                 {2, 6, 3}, {3, 6, 7}, {0, 4, 2}, {2, 4, 6}, {1, 3, 5}, {3, 7, 5}};
  return m;
}
/// A small JPEG written by libjpeg's own compressor: a colour pattern, `components` 3 (RGB) or
/// 1 (grey), baseline or progressive.
std::string jpeg_seed(int w, int h, int components, bool progressive) {
  return sftest::encode_jpeg_reference(w, h, components, 80, progressive, [&](int x, int y, int k) {
    return std::uint8_t(((x * components + k) * 7 + y * 13) & 0xFF);
  });
}

std::string first_lines(const std::string& text, int n) {
  std::size_t p = 0;
  for (int i = 0; i < n && p != std::string::npos; ++i) p = text.find('\n', p + 1);
  return p == std::string::npos ? text : text.substr(0, p + 1);
}

/// Smallest regular file of `dir` whose name ends with `suffix`.
fs::path smallest(const fs::path& dir, const std::string& suffix) {
  fs::path best;
  std::uintmax_t best_size = ~std::uintmax_t(0);
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (n.size() < suffix.size() || n.compare(n.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    const auto sz = fs::file_size(it->path(), ec);
    if (!ec && sz < best_size) best = it->path(), best_size = sz;
  }
  return best;
}

void copy_if(const fs::path& src, const std::string& target, const std::string& name) {
  std::error_code ec;
  if (!src.empty() && fs::is_regular_file(src, ec)) put(target, name, sftest::read_bytes(src));
}

int shared_seeds(const fs::path& data) {
  const fs::path cap = data / "captures";
  // Depth/confidence maps and EXRs exactly as the apps and datasets wrote them.
  copy_if(smallest(cap / "stray-room-942" / "depth", ".png"), "png_depth", "shared-stray-depth.png");
  copy_if(smallest(cap / "stray-room-942" / "confidence", ".png"), "png_confidence", "shared-stray-confidence.png");
  copy_if(cap / "stray-room-942" / "confidence" / "000000.png", "png_confidence", "shared-stray-confidence-0.png");
  copy_if(smallest(cap / "record3d-door-handle" / "depth", ".exr"), "exr_depth", "shared-record3d.exr");
  copy_if(cap / "record3d-door-handle" / "depth" / "0.exr", "exr_depth", "shared-record3d-0.exr");
  // Kinect-size depth maps (70-95 KB) are cropped to 64x48 to keep inputs small.
  for (const auto& [src, name] : std::vector<std::pair<fs::path, std::string>>{
           {cap / "7scenes-200" / "frame-000000.depth.png", "shared-7scenes-crop.png"},
           {cap / "3dmatch-5" / "seq-01" / "frame-000000.depth.png", "shared-3dmatch-crop.png"},
           {cap / "redwood-5" / "depth" / "00000.png", "shared-redwood-crop.png"}}) {
    std::error_code ec;
    if (!fs::is_regular_file(src, ec)) continue;
    const std::string bytes = sftest::read_bytes(src);
    auto img = image::decode_png_u16({reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()}, src.string(),
                                     default_limits());
    const int w = std::min(64, img.width), h = std::min(48, img.height);
    std::vector<std::uint16_t> crop;
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) crop.push_back(img.pixels[std::size_t(y + img.height / 3) % img.height * img.width + x + img.width / 3]);
    put("png_depth", name, sftest::png_u16(w, h, crop));
  }
  // Text files.
  std::error_code ec;
  if (fs::exists(cap / "stray-room-942" / "odometry.csv", ec))
    put("stray_odometry", "shared-odometry-head.csv", first_lines(sftest::read_bytes(cap / "stray-room-942" / "odometry.csv"), 40));
  copy_if(cap / "stray-room-942" / "camera_matrix.csv", "stray_camera_matrix", "shared-camera_matrix.csv");
  if (fs::is_regular_file(cap / "record3d-door-handle" / "metadata.json", ec)) {
    // Every key of the real file, each array cut to its first 10 entries (57 KB -> ~2 KB).
    auto j = nlohmann::json::parse(sftest::read_bytes(cap / "record3d-door-handle" / "metadata.json"));
    for (auto& [key, value] : j.items())
      if (value.is_array() && value.size() > 10 && key != "K") value.erase(value.begin() + 10, value.end());
    put("record3d_metadata", "shared-metadata-head.json", j.dump());
  }
  copy_if(cap / "7scenes-200" / "frame-000000.pose.txt", "seven_scenes_pose", "shared-7scenes-pose.txt");
  copy_if(cap / "3dmatch-5" / "seq-01" / "frame-000000.pose.txt", "seven_scenes_pose", "shared-3dmatch-pose.txt");
  copy_if(cap / "7scenes-200" / "camera-intrinsics.txt", "seven_scenes_intrinsics", "shared-7scenes-intrinsics.txt");
  copy_if(cap / "3dmatch-5" / "camera-intrinsics.txt", "seven_scenes_intrinsics", "shared-3dmatch-intrinsics.txt");
  if (fs::exists(cap / "redwood-5" / "trajectory.log", ec))
    put("redwood_log", "shared-trajectory-head.log", first_lines(sftest::read_bytes(cap / "redwood-5" / "trajectory.log"), 15));
  copy_if(cap / "redwood-5" / "camera_primesense.json", "redwood_intrinsics", "shared-camera_primesense.json");
  // Meshes: the first 300 triangles of each, with the vertices they use, in every format.
  for (const char* m : {"bunny.off", "fertility.off", "spot.obj", "stanford-bunny-raw-open.obj"}) {
    const fs::path src = data / "meshes" / m;
    if (!fs::is_regular_file(src, ec)) continue;
    Mesh full = read_mesh(src);
    Mesh part;
    std::vector<std::int64_t> remap(full.positions.size(), -1);
    for (std::size_t t = 0; t < full.triangles.size() && t < 300; ++t) {
      std::array<std::uint32_t, 3> tri;
      for (int c = 0; c < 3; ++c) {
        auto& r = remap[full.triangles[t][c]];
        if (r < 0) {
          r = std::int64_t(part.positions.size());
          part.positions.push_back(full.positions[full.triangles[t][c]]);
        }
        tri[c] = std::uint32_t(r);
      }
      part.triangles.push_back(tri);
    }
    const std::string stem = fs::path(m).stem().string();
    put("mesh_stl", "shared-" + stem + ".stl", encode_mesh(part, MeshFormat::stl));
    put("mesh_obj", "shared-" + stem + ".obj", encode_mesh(part, MeshFormat::obj));
    put("mesh_ply", "shared-" + stem + ".ply", encode_mesh(part, MeshFormat::ply));
    put("mesh_off", "shared-" + stem + ".off", encode_mesh(part, MeshFormat::off));
  }
  std::printf("shared-data seeds written to %s\n", g_out.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 4 && std::string(argv[2]) == "--shared") {
    g_out = argv[1];
    return shared_seeds(argv[3]);
  }
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_make_seeds OUT_DIR [--shared DATA_DIR]\n");
    return 2;
  }
  g_out = argv[1];
  const fs::path tmp = g_out / ".tmp";
  fs::create_directories(tmp);

  // ---- PNG depth (16-bit) and confidence (8-bit)
  {
    std::vector<std::uint16_t> d(8 * 6);
    for (std::size_t i = 0; i < d.size(); ++i) d[i] = std::uint16_t(i % 7 == 0 ? 0 : 400 + 37 * i);
    put("png_depth", "gradient-8x6.png", sftest::png_u16(8, 6, d));
    put("png_depth", "one-pixel.png", sftest::png_u16(1, 1, {65535}));
    std::vector<std::uint32_t> s(5 * 4);
    for (std::size_t i = 0; i < s.size(); ++i) s[i] = std::uint32_t(1000 + i);
    put("png_depth", "interlaced-5x4.png", sftest::encode_png_reference({5, 4, 16, PNG_COLOR_TYPE_GRAY, true}, s));
    put("png_depth", "wrong-8bit.png", sftest::png_u8(3, 2, {1, 2, 3, 4, 5, 6}));
    std::vector<std::uint8_t> c(8 * 6);
    for (std::size_t i = 0; i < c.size(); ++i) c[i] = std::uint8_t(i % 3);
    put("png_confidence", "conf-8x6.png", sftest::png_u8(8, 6, c));
    for (auto& s2 : s) s2 &= 0xff;
    put("png_confidence", "interlaced-5x4.png", sftest::encode_png_reference({5, 4, 8, PNG_COLOR_TYPE_GRAY, true}, s));
    put("png_confidence", "wrong-16bit.png", sftest::png_u16(2, 2, {1, 2, 3, 4}));
  }

  // ---- colour images: JPEG (baseline, progressive, grey) and PNG (RGB, palette, grey+alpha)
  {
    put("color_image", "rgb-24x16.jpg", jpeg_seed(24, 16, 3, false));
    put("color_image", "progressive-17x9.jpg", jpeg_seed(17, 9, 3, true));
    put("color_image", "grey-8x8.jpg", jpeg_seed(8, 8, 1, false));
    std::vector<std::uint32_t> rgb(6 * 4 * 3), pal(6 * 4), ga(6 * 4 * 2);
    for (std::size_t i = 0; i < rgb.size(); ++i) rgb[i] = std::uint32_t((i * 29) & 0xFF);
    for (std::size_t i = 0; i < pal.size(); ++i) pal[i] = std::uint32_t(i % 16);
    for (std::size_t i = 0; i < ga.size(); ++i) ga[i] = std::uint32_t((i * 11) & 0xFF);
    put("color_image", "rgb-6x4.png", sftest::encode_png_reference({6, 4, 8, PNG_COLOR_TYPE_RGB, false}, rgb));
    put("color_image", "palette4-6x4.png", sftest::encode_png_reference({6, 4, 4, PNG_COLOR_TYPE_PALETTE, false}, pal));
    put("color_image", "grey-alpha-6x4.png",
        sftest::encode_png_reference({6, 4, 8, PNG_COLOR_TYPE_GRAY_ALPHA, true}, ga));
  }

  // ---- EXR depth: every compression OpenEXR offers for a small HALF/FLOAT channel, and tiles
  {
    std::vector<float> v(6 * 4);
    for (std::size_t i = 0; i < v.size(); ++i) v[i] = i % 5 == 0 ? -1.0f : (i % 7 == 0 ? 0.0f : 0.25f + 0.01f * float(i));
    struct C {
      Imf::Compression c;
      const char* n;
    } comps[] = {{Imf::NO_COMPRESSION, "none"}, {Imf::RLE_COMPRESSION, "rle"},   {Imf::ZIPS_COMPRESSION, "zips"},
                 {Imf::ZIP_COMPRESSION, "zip"},  {Imf::PIZ_COMPRESSION, "piz"},   {Imf::PXR24_COMPRESSION, "pxr24"},
                 {Imf::B44_COMPRESSION, "b44"},  {Imf::B44A_COMPRESSION, "b44a"}, {Imf::DWAA_COMPRESSION, "dwaa"}};
    for (const auto& c : comps) {
      sftest::ExrSpec s;
      s.width = 6, s.height = 4, s.compression = c.c;
      sftest::write_exr_reference(tmp / "a.exr", s, v);
      put("exr_depth", std::string("half-R-") + c.n + ".exr", sftest::read_bytes(tmp / "a.exr"));
    }
    sftest::ExrSpec s;
    s.width = 6, s.height = 4, s.type = Imf::FLOAT, s.channels = {"Y"}, s.origin_x = -3, s.origin_y = 2;
    sftest::write_exr_reference(tmp / "a.exr", s, v);
    put("exr_depth", "float-Y-offset-window.exr", sftest::read_bytes(tmp / "a.exr"));
    s = {};
    s.width = 6, s.height = 4, s.tiled = true;
    sftest::write_exr_reference(tmp / "a.exr", s, v);
    put("exr_depth", "half-R-tiled.exr", sftest::read_bytes(tmp / "a.exr"));
    s = {};
    s.width = 2, s.height = 2, s.channels = {"depth"}, s.type = Imf::UINT;
    sftest::write_exr_reference(tmp / "a.exr", s, {1, 2, 3, 4});
    put("exr_depth", "uint-single-channel.exr", sftest::read_bytes(tmp / "a.exr"));
  }

  // ---- Stray text files
  put("stray_odometry", "header.csv",
      "timestamp, frame, x, y, z, qx, qy, qz, qw\n"
      "258528.330141458, 000000, -0.029284708, 0.33176774, 0.21466155, 0.9932214, 0.0001717443, -0.11562442, -0.011923932\n"
      "258528.346809458, 000001, -0.029221935, 0.33186936, 0.21446301, 0.99313486, 0.00021494846, -0.11627213, -0.012804205\n"
      "258528.36, 000002, 0, 0, 0, 0, 0, 0, 1\n");
  put("stray_odometry", "seven-columns.csv", "0.1, 0.2, 0.3, 0, 0, 0, 1\r\n0.1, 0.2, 0.31, 0, 0.7071068, 0, 0.7071068\r\n");
  put("stray_odometry", "nine-columns-no-header.csv", "1.5, 3, 0.1, 0.2, 0.3, 0, 0, 0, 1\n1.6, 4, nan, 0, 0, 0, 0, 0, 1\n");
  put("stray_odometry", "extra-columns.csv",
      "\xEF\xBB\xBFqw,qx,qy,qz,x,y,z,frame,timestamp,extra\n1,0,0,0,1e-3,2E+1,-0.5,7,12.5,zzz\n");
  put("stray_camera_matrix", "camera_matrix.csv", "1352.0168, 0.0, 962.04865\n0.0, 1352.0168, 722.88153\n0.0, 0.0, 1.0\n");
  put("stray_camera_matrix", "crlf.csv", "212.5, 0, 127.5\r\n0, 212.5, 95.5\r\n0, 0, 1\r\n\r\n");

  // ---- Record3D metadata.json
  put("record3d_metadata", "metadata.json",
      R"({"K":[1404.3,0,0,0,1404.3,0,724.6,963.8,1],"w":1440,"h":1920,"dw":192,"dh":256,"fps":60,)"
      R"("poses":[[0,0,0,1,0,0,0],[0.01,0,0,0.9999,0.01,0,0],[0,0.02,0,0.9998,0.02,0,0],[null,0,0,1,0,0,0],)"
      R"([0,0,0,1,0,0,0.5],[0,0,0,2,0,0,0],[0,0,0,1,1e300,0,0],[0,0,0,1,0,0,0]],)"
      R"("frameTimestamps":[0,0.0166,0.0333,null,0.0666,0.083,0.1,0.116],)"
      R"("perFrameIntrinsicCoeffs":[[1404.3,1404.3,724.6,963.8],[1400,1400,720,960]]})");
  put("record3d_metadata", "minimal.json", R"({"K":[10,0,0,0,10,0,5,5,1],"w":10,"h":10,"poses":[]})");

  // ---- 7-Scenes / 3DMatch text files
  put("seven_scenes_pose", "frame-000000.pose.txt",
      "9.093128999999999795e-01 2.726222899999999894e-01 -3.142243299999999961e-01 -3.404563400000000239e-01\n"
      "-2.724861800000000223e-01 9.610497999999999541e-01 4.527962600000000337e-02 1.646981800000000065e-02\n"
      "3.143392500000000145e-01 4.444964600000000238e-02 9.482093499999999509e-01 2.965691699999999931e-01\n"
      "0.000000000000000000e+00 0.000000000000000000e+00 0.000000000000000000e+00 1.000000000000000000e+00\n");
  put("seven_scenes_pose", "identity-tabs.txt", "1\t0\t0\t0\n0\t1\t0\t0\n0\t0\t1\t0\n0\t0\t0\t1");
  put("seven_scenes_pose", "infinite.txt", "-inf 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1\n");
  put("seven_scenes_intrinsics", "camera-intrinsics.txt",
      "5.850000000000000000e+02 0.000000000000000000e+00 3.200000000000000000e+02\n"
      "0.000000000000000000e+00 5.850000000000000000e+02 2.400000000000000000e+02\n"
      "0.000000000000000000e+00 0.000000000000000000e+00 1.000000000000000000e+00\n");
  put("seven_scenes_intrinsics", "3dmatch.txt", "570.342 0 320\n0 570.342 240\n0 0 1\n");

  // ---- Redwood / Open3D trajectory and intrinsics
  put("redwood_log", "trajectory.log",
      "0 0 1\n-0.27396 0.02182 -0.96149 -0.31058\n0 -0.99974 -0.02269 0.57301\n-0.96174 -0.00622 0.27389 2.12648\n"
      "0.0 0.0 0.0 1.0\n1 1 2\n1 0 0 0.1\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  put("redwood_log", "crlf-nan.log", "3 3 4\r\n1 0 0 nan\r\n0 1 0 0\r\n0 0 1 0\r\n0 0 0 1\r\n7 7 8\r\n2 0 0 0\r\n0 1 0 0\r\n"
                                     "0 0 1 0\r\n0 0 0 1\r\n");
  put("redwood_intrinsics", "camera_primesense.json",
      "{\n\t\"width\" : 640,\n\t\"height\" : 480,\n\t\"intrinsic_matrix\" :\n\t[\n\t\t525.0, 0, 0, 0, 525.0, 0, 319.5, 239.5, 1\n\t]\n}\n");
  put("redwood_intrinsics", "no-size.json", R"({"intrinsic_matrix": [585, 0, 0, 0, 585, 0, 320, 240, 1]})");

  // ---- meshes
  {
    const Mesh t = tetra(), c = cube_with_normals();
    put("mesh_stl", "tetra-binary.stl", encode_mesh(t, MeshFormat::stl));
    put("mesh_stl", "cube-binary.stl", encode_mesh(c, MeshFormat::stl));
    put("mesh_stl", "tetra-ascii.stl",
        "solid tetra\n facet normal 0 0 -1\n  outer loop\n   vertex 0 0 0\n   vertex 0 1 0\n   vertex 1 0 0\n  endloop\n"
        " endfacet\n facet normal 0 -1 0\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n   vertex 0 0 1\n  endloop\n"
        " endfacet\n facet normal -1 0 0\n  outer loop\n   vertex 0 0 0\n   vertex 0 0 1\n   vertex 0 1 0\n  endloop\n"
        " endfacet\n facet normal 1 1 1\n  outer loop\n   vertex 1 0 0\n   vertex 0 1 0\n   vertex 0 0 1\n  endloop\n"
        " endfacet\nendsolid tetra\n");
    put("mesh_obj", "tetra.obj", encode_mesh(t, MeshFormat::obj));
    put("mesh_obj", "cube-normals.obj", encode_mesh(c, MeshFormat::obj));
    put("mesh_obj", "quads-negative-indices.obj",
        "# quads, negative indices, texture coordinates\r\nmtllib x.mtl\r\no box\r\nv 0 0 0\r\nv 1 0 0\r\nv 1 1 0\r\n"
        "v 0 1 0\r\nvt 0 0\r\nvn 0 0 1\r\ng side\r\nusemtl m\r\nf -4/1/1 -3/1/1 -2/1/1 -1/1/1\r\nf 1//1 3//1 2//1\r\nl 1 2\r\n");
    put("mesh_ply", "tetra-binary.ply", encode_mesh(t, MeshFormat::ply));
    put("mesh_ply", "cube-normals-binary.ply", encode_mesh(c, MeshFormat::ply));
    // Vertex colours, as --evidence-colors writes them (its four colours).
    Mesh coloured = c;
    const std::array<std::uint8_t, 3> palette[4] = {{190, 190, 190}, {235, 120, 30}, {60, 120, 220}, {240, 200, 40}};
    for (std::size_t v = 0; v < coloured.positions.size(); ++v) coloured.colors.push_back(palette[v % 4]);
    put("mesh_ply", "cube-evidence-colors.ply", encode_mesh(coloured, MeshFormat::ply));
    put("mesh_obj", "cube-evidence-colors.obj", encode_mesh(coloured, MeshFormat::obj));
    put("mesh_ply", "tetra-ascii.ply",
        "ply\nformat ascii 1.0\ncomment made by hand\nelement vertex 4\nproperty float x\nproperty float y\n"
        "property float z\nproperty uchar red\nelement face 4\nproperty list uchar int vertex_indices\n"
        "element edge 1\nproperty int vertex1\nproperty int vertex2\nend_header\n0 0 0 255\n1 0 0 0\n0 1 0 0\n"
        "0 0 1 0\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n0 1\n");
    std::string be = "ply\r\nformat binary_big_endian 1.0\r\nelement vertex 3\r\nproperty double x\r\nproperty double y\r\n"
                     "property double z\r\nelement face 1\r\nproperty list ushort uint vertex_index\r\nend_header\n";
    auto put_be = [&](auto v) {
      unsigned char b[sizeof(v)];
      std::memcpy(b, &v, sizeof(v));
      for (int i = int(sizeof(v)) - 1; i >= 0; --i) be += char(b[i]);
    };
    for (double d : {0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0}) put_be(d);
    put_be(std::uint16_t(3));
    for (std::uint32_t i : {0u, 1u, 2u}) put_be(i);
    put("mesh_ply", "triangle-big-endian.ply", be);
    put("mesh_off", "tetra.off", encode_mesh(t, MeshFormat::off));
    put("mesh_off", "cube-comments.off",
        "OFF # cube\n# counts on the next line\n8 6 12\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n0 0 1\n1 0 1\n0 1 1\n1 1 1\n"
        "4 0 2 3 1\n4 4 5 7 6\n4 0 1 5 4\n4 2 6 7 3\n4 0 4 6 2\n4 1 3 7 5\n");
    put("mesh_off", "coff.off", "COFF\r\n3 1 0\r\n0 0 0 255 0 0 255\r\n1 0 0 0 255 0 255\r\n0 1 0 0 0 255 255\r\n3 0 1 2\r\n");
  }

  // ---- per-frame camera files: Polycam keyframes/cameras/<us>.json, 3D Scanner App
  // frame_NNNNN.json and the JPEG header that gives its image size, ARKitScenes .pincam and
  // lowres_wide.traj (docs/FORMATS.md; the same fields the readers' tests write)
  {
    std::string polycam = "{\"blur_score\": 31.5, \"cx\": 31.0, \"cy\": 24.8, \"fx\": 60.0, \"fy\": 58.0, "
                          "\"width\": 64, \"height\": 48";
    const double gl[12] = {1, 0, 0, 0.1, 0, 0.8660254, -0.5, 1.2, 0, 0.5, 0.8660254, 0.4};
    for (int k = 0; k < 12; ++k) polycam += ", \"t_" + std::to_string(k / 4) + std::to_string(k % 4) + "\": " + std::to_string(gl[k]);
    put("polycam_camera", "keyframe.json", polycam + ", \"timestamp\": 1700000000100000}");
    put("polycam_camera", "no-pose.json", "{\"cx\": 3, \"cy\": 2, \"fx\": 5, \"fy\": 5, \"width\": 6, \"height\": 4}");
    put("scanner3d_frame", "frame.json",
        "{\"averageAngularVelocity\": 0.1, \"cameraPoseARFrame\": [1, 0, 0, 0.1, 0, 0.8660254, -0.5, 1.2, 0, 0.5, "
        "0.8660254, 0.4, 0, 0, 0, 1], \"frame_index\": 0, \"intrinsics\": [45, 0, 23.2, 0, 44, 17.9, 0, 0, 1], "
        "\"motionQuality\": 1, \"time\": 100.5}");
    put("scanner3d_frame", "nan-pose.json",
        "{\"cameraPoseARFrame\": [NaN, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1], \"intrinsics\": [4, 0, 2, 0, 4, 2, 0, "
        "0, 1], \"time\": 1}");
    // JPEG: SOI, APP0 (JFIF), a comment, the frame header (baseline SOF0, or progressive SOF2
    // after a DQT segment), EOI.
    auto jpeg = [](int w, int h, char sof, const std::string& before) {
      std::string j = std::string("\xFF\xD8\xFF\xE0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00", 20);
      j += std::string("\xFF\xFE\x00\x07hello", 9) + before;
      const char f[] = {'\xFF', sof, 0, 17, 8, char(h >> 8), char(h & 0xFF), char(w >> 8), char(w & 0xFF), 3,
                        1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1};
      return j + std::string(f, sizeof f) + "\xFF\xD9";
    };
    put("jpeg_size", "baseline-48x36.jpg", jpeg(48, 36, '\xC0', ""));
    std::string dqt = std::string("\xFF\xDB\x00\x43\x00", 5) + std::string(64, '\x01');
    put("jpeg_size", "progressive-1920x1440.jpg", jpeg(1920, 1440, '\xC2', dqt));
    put("arkitscenes_pincam", "lowres.pincam", "256 192 211.5 211.5 127.6 95.2\n");
    put("arkitscenes_pincam", "wide.pincam", "1920 1440 1595.2 1595.2 955.9 719.4");
    put("arkitscenes_traj", "three.traj",
        "6845.759400 0.0123 -1.5532 0.0456 0.211 -0.034 1.502\n"
        "6845.859700 0.0125 -1.5528 0.0461 0.215 -0.034 1.498\n"
        "6845.959000 0.0131 -1.5519 0.0459 0.219 -0.035 1.495\n");
    put("arkitscenes_traj", "unsorted-crlf.traj", "2.5 0 0 0 0 0 0\r\n1.5 0 0.1 0 1 2 3\r\n");
  }

  // ---- saved volume: .npy + "#SIDECAR#" + sidecar JSON
  {
    VolumeGeometry g;
    g.nx = 3, g.ny = 2, g.nz = 2, g.voxel_size_m = 0.01, g.origin_m = {0.1, -0.2, 0.3};
    TsdfVolume vol(g);
    for (std::size_t i = 0; i < vol.size(); ++i) vol.data()[i] = {float(int(i % 5) - 2) * 0.5f, float(i % 3)};
    save_volume(tmp / "v.npy", vol);
    put("volume_npy", "small.npy-json", sftest::read_bytes(tmp / "v.npy") + "#SIDECAR#" + sftest::read_bytes(tmp / "v.json"));
    std::string v2 = sftest::read_bytes(tmp / "v.npy");
    // The same volume as .npy version 2.0 with a Python 2 style shape and double quotes.
    std::string dict = "{\"descr\": \"<f4\", \"fortran_order\": False, \"shape\": (2L, 2L, 3L, 2L)}";
    dict.append((64 - (12 + dict.size() + 1) % 64) % 64, ' ');
    dict += '\n';
    std::string h = std::string("\x93NUMPY\x02\x00", 8);
    for (int k = 0; k < 4; ++k) h += char((dict.size() >> (8 * k)) & 0xff);
    const std::size_t data_at = 10 + std::size_t((unsigned char)v2[8] | ((unsigned char)v2[9] << 8));
    put("volume_npy", "version2.npy-json", h + dict + v2.substr(data_at) + "#SIDECAR#" + sftest::read_bytes(tmp / "v.json"));
  }
  fs::remove_all(tmp);
  std::printf("seeds written to %s\n", g_out.c_str());
  return 0;
}
