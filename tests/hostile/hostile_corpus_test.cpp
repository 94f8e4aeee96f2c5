// The bad-input corpus: malformed files of every format ScanForge reads, made at test time in a
// TempDir, each run through the library and through the CLI as a user would run it. Every one
// must give a clean error: scanforge::Error of the expected kind whose message names the file
// (or the capture folder for folder-level problems), and through every CLI command that reads
// that kind of input (meshes: check, simulate, compare on either side; captures: reconstruct,
// scan; saved volumes: mesh) the exit code of its error kind (never "not printable" (1) nor a
// crash (>= 128)), exactly one "scanforge: error:" line naming the file, and no output file. Families: truncated, wrong magic, wrong dimensions, NaN and infinite values,
// negative sizes, absurd sizes, wrong JSON types, missing columns, mixed line endings,
// non-UTF-8 names, and the fuzzers' regressions (fuzz/regressions/).
#include <gtest/gtest.h>

#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "common/test_util.hpp"
#include "image/test_writers.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/volume.hpp"

namespace fs = std::filesystem;
using scanforge::Error;
using scanforge::ErrorKind;

namespace {

enum class Via { mesh, capture, volume };

struct Case {
  std::string label;
  Via via;
  fs::path input;       // mesh file, capture folder or .npy
  fs::path named;       // what the message must name
  ErrorKind kind = ErrorKind::invalid_input;
  std::string needle;   // extra text the message must contain ("" = none)
};

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

void write(const fs::path& p, const std::string& bytes) { sftest::write_bytes(p, bytes); }

std::string le32(std::uint32_t v) { return std::string{char(v), char(v >> 8), char(v >> 16), char(v >> 24)}; }
std::string lef(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  return le32(u);
}

/// Binary STL from triangles given as 9 floats each.
std::string stl_binary(const std::vector<std::array<float, 9>>& tris, std::uint32_t declared) {
  std::string s(80, ' ');
  s += le32(declared);
  for (const auto& t : tris) {
    s += lef(0) + lef(0) + lef(0);
    for (float f : t) s += lef(f);
    s += std::string(2, '\0');
  }
  return s;
}

std::vector<std::uint16_t> depth_pattern(int w, int h) {
  std::vector<std::uint16_t> v(std::size_t(w) * h);
  for (std::size_t i = 0; i < v.size(); ++i) v[i] = std::uint16_t(400 + i % 300);
  return v;
}

/// A small valid Stray capture; `tweak` edits files before use.
struct Stray {
  int w = 16, h = 12, frames = 3;
  void write_to(const fs::path& root) const {
    std::string odo = "timestamp, frame, x, y, z, qx, qy, qz, qw\n";
    for (int i = 0; i < frames; ++i) {
      char id[16];
      std::snprintf(id, sizeof id, "%06d", i);
      sftest::write_bytes(root / "depth" / (std::string(id) + ".png"), sftest::png_u16(w, h, depth_pattern(w, h)));
      std::vector<std::uint8_t> c(std::size_t(w) * h, 2);
      sftest::write_bytes(root / "confidence" / (std::string(id) + ".png"), sftest::png_u8(w, h, c));
      odo += std::to_string(10 + i) + ", " + id + ", 0.0" + std::to_string(i) + ", 0, 0, 0, 0, 0, 1\n";
    }
    sftest::write_bytes(root / "odometry.csv", odo);
    sftest::write_bytes(root / "camera_matrix.csv", "212.5, 0, 127.5\n0, 212.5, 95.5\n0, 0, 1\n");
  }
};

/// A small valid Record3D export (EXR depth, metadata.json).
void write_record3d(const fs::path& root, int frames = 2) {
  std::vector<float> d(6 * 8, 0.5f);
  for (int i = 0; i < frames; ++i) {
    sftest::ExrSpec s;
    s.width = 6, s.height = 8;
    sftest::write_exr_reference(root / "depth" / (std::to_string(i) + ".exr"), s, d);
  }
  std::string poses;
  for (int i = 0; i < frames; ++i) poses += std::string(i ? "," : "") + "[0,0,0,1,0.0" + std::to_string(i) + ",0,0]";
  sftest::write_bytes(root / "metadata.json", R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"poses":[)" + poses + "]}");
}

/// A small valid 7-Scenes sequence.
void write_7scenes(const fs::path& root, int frames = 2) {
  for (int i = 0; i < frames; ++i) {
    char id[32];
    std::snprintf(id, sizeof id, "frame-%06d", i);
    sftest::write_bytes(root / (std::string(id) + ".depth.png"), sftest::png_u16(16, 12, depth_pattern(16, 12)));
    sftest::write_bytes(root / (std::string(id) + ".pose.txt"), "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
  }
  sftest::write_bytes(root / "camera-intrinsics.txt", "20 0 8\n0 20 6\n0 0 1\n");
}

/// A small valid Redwood / Open3D sequence (depth/NNNNN.png, trajectory.log, camera JSON).
void write_redwood(const fs::path& root, int frames = 2) {
  std::string log;
  for (int i = 0; i < frames; ++i) {
    char id[32];
    std::snprintf(id, sizeof id, "%05d.png", i);
    sftest::write_bytes(root / "depth" / id, sftest::png_u16(16, 12, depth_pattern(16, 12)));
    log += std::to_string(i) + " " + std::to_string(i) + " " + std::to_string(i + 1) + "\n1 0 0 0.0" + std::to_string(i) +
           "\n0 1 0 0\n0 0 1 0\n0 0 0 1\n";
  }
  sftest::write_bytes(root / "trajectory.log", log);
  sftest::write_bytes(root / "camera.json",
                      R"({"width": 16, "height": 12, "intrinsic_matrix": [20, 0, 0, 0, 20, 0, 8, 6, 1]})");
}

/// A small valid saved volume (.npy + .json).
void write_volume(const fs::path& npy) {
  scanforge::VolumeGeometry g;
  g.nx = 4, g.ny = 3, g.nz = 2, g.voxel_size_m = 0.01;
  scanforge::TsdfVolume v(g);
  scanforge::save_volume(npy, v);
}

std::string npy_with(const std::string& dict, const std::string& data, char major = 1) {
  std::string d = dict;
  const std::size_t pre = major == 1 ? 10 : 12;
  d.append((64 - (pre + d.size() + 1) % 64) % 64, ' ');
  d += '\n';
  std::string h = std::string("\x93NUMPY", 6) + major + '\0';
  h += char(d.size() & 0xff);
  h += char((d.size() >> 8) & 0xff);
  if (major != 1) h += std::string(2, '\0');
  return h + d + data;
}

class Corpus {
 public:
  explicit Corpus(const fs::path& root) : root_(root) {}
  std::vector<Case> cases;

  // A mesh file with these bytes.
  void mesh(const std::string& label, const std::string& file, const std::string& bytes,
            ErrorKind kind = ErrorKind::invalid_input, const std::string& needle = "") {
    fs::path p = root_ / "meshes" / file;
    write(p, bytes);
    cases.push_back({label, Via::mesh, p, p, kind, needle});
  }
  // A capture folder made by `make`, then `edit`ed; the message must name `named(folder)`.
  void capture(const std::string& label, const std::function<void(const fs::path&)>& make,
               const std::function<fs::path(const fs::path&)>& edit, ErrorKind kind = ErrorKind::invalid_input,
               const std::string& needle = "", const std::string& sub = "") {
    fs::path dir = root_ / "captures" / std::to_string(cases.size());
    make(dir);
    fs::path named = edit(dir);
    cases.push_back({label, Via::capture, sub.empty() ? dir : dir / sub, named, kind, needle});
  }
  void volume(const std::string& label, const std::function<fs::path(const fs::path&)>& edit,
              ErrorKind kind = ErrorKind::invalid_input, const std::string& needle = "") {
    fs::path dir = root_ / "volumes" / std::to_string(cases.size());
    fs::create_directories(dir);
    fs::path npy = dir / "v.npy";
    write_volume(npy);
    fs::path named = edit(npy);
    cases.push_back({label, Via::volume, npy, named, kind, needle});
  }

 private:
  fs::path root_;
};

std::string read(const fs::path& p) { return sftest::read_bytes(p); }

void build_corpus(Corpus& c) {
  using EK = ErrorKind;
  const auto tri = std::array<float, 9>{0, 0, 0, 1, 0, 0, 0, 1, 0};
  const std::string ply_head = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                               "element face 1\nproperty list uchar int vertex_indices\nend_header\n";

  // ---------------------------------------------------------------- meshes (check / simulate)
  c.mesh("empty STL", "empty.stl", "");
  c.mesh("binary STL truncated", "truncated.stl", stl_binary({tri, tri}, 5).substr(0, 150));
  c.mesh("binary STL NaN coordinate", "nan.stl", stl_binary({{0, 0, 0, NAN, 0, 0, 0, 1, 0}}, 1));
  c.mesh("binary STL infinite coordinate", "inf.stl", stl_binary({{0, 0, 0, INFINITY, 0, 0, 0, 1, 0}}, 1));
  c.mesh("binary STL absurd count", "absurd.stl", stl_binary({}, 0xffffffffu));
  c.mesh("ASCII STL truncated in a facet", "cut.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1");
  c.mesh("ASCII STL vertex missing a coordinate", "short.stl",
         "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n");
  c.mesh("ASCII STL nan", "nan-ascii.stl",
         "solid x\nfacet normal 0 0 1\nouter loop\nvertex nan 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\nendsolid\n");
  c.mesh("STL wrong magic (a PNG)", "png.stl", sftest::png_u16(2, 2, {1, 2, 3, 4}));
  c.mesh("OBJ index out of range", "range.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", EK::invalid_input, ":4:");
  c.mesh("OBJ index 0", "zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n");
  c.mesh("OBJ negative index before the first vertex", "neg.obj", "v 0 0 0\nf -1 -2 -3\n");
  c.mesh("OBJ most negative index", "llmin.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 -9223372036854775808\n");
  c.mesh("OBJ index beyond 64 bits", "huge.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99999999999999999999999\n");
  c.mesh("OBJ vertex with two coordinates", "v2.obj", "v 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n");
  c.mesh("OBJ infinite coordinate", "inf.obj", "v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n");
  c.mesh("OBJ mixed line endings, bad face on line 5", "mixed.obj", "v 0 0 0\r\nv 1 0 0\nv 0 1 0\r\n\nf 1 2 x\r\n",
         EK::invalid_input, ":5:");
  c.mesh("PLY without end_header", "noend.ply", "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n");
  c.mesh("PLY absurd vertex count", "absurd.ply",
         "ply\nformat binary_little_endian 1.0\nelement vertex 1000000000000000000\nproperty float x\nproperty float y\n"
         "property float z\nend_header\n");
  c.mesh("PLY negative count", "negative.ply",
         "ply\nformat ascii 1.0\nelement vertex -3\nproperty float x\nproperty float y\nproperty float z\nend_header\n");
  c.mesh("PLY binary truncated", "truncated.ply",
         "ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
         "end_header\n" + lef(0) + lef(0) + lef(0) + lef(1));
  c.mesh("PLY face index out of range", "range.ply", ply_head + "0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n");
  c.mesh("PLY unknown format", "format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n");
  c.mesh("PLY float face indices", "floatidx.ply",
         "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\nelement face 0\n"
         "property list uchar float vertex_indices\nend_header\n");
  c.mesh("PLY non-number value", "abc.ply", ply_head + "0 0 0\n1 abc 0\n0 1 0\n3 0 1 2\n");
  c.mesh("PLY NaN vertex", "nan.ply", ply_head + "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n");
  c.mesh("PLY element with no properties and a huge count", "noprops.ply",
         "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n"
         "element junk 18446744073709551615\nend_header\n");
  c.mesh("OFF wrong magic", "magic.off", "OFX\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  c.mesh("OFF absurd counts", "absurd.off", "OFF\n4000000000 4000000000 0\n0 0 0\n");
  c.mesh("OFF negative counts", "negative.off", "OFF\n-3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  c.mesh("OFF face index out of range", "range.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  c.mesh("OFF NaN coordinate", "nan.off", "OFF\n3 1 0\n0 0 0\n1 NaN 0\n0 1 0\n3 0 1 2\n");
  c.mesh("OFF truncated", "truncated.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n");
  c.mesh("OFF two-vertex face, CRLF and LF mixed", "twovert.off", "OFF\r\n3 1 0\n0 0 0\r\n1 0 0\n0 1 0\r\n2 0 1\n",
         EK::invalid_input, ":6:");
  c.mesh("unknown mesh extension", "mesh.xyz", "v 0 0 0\n");
  c.mesh("mesh under a non-UTF-8 name", "caf\xe9-\xff.obj", "v 0 0 0\nf 1 2 3\n");
  {
    // Fuzzer regressions that are mesh files.
    for (const char* t : {"mesh_stl", "mesh_obj", "mesh_ply", "mesh_off"}) {
      fs::path d = sftest::source_dir() / "fuzz" / "regressions" / t;
      std::error_code ec;
      for (fs::directory_iterator it(d, ec), end; !ec && it != end; it.increment(ec))
        c.mesh(std::string("fuzz regression ") + t + "/" + it->path().filename().string(),
               "regression-" + it->path().filename().string(), read(it->path()));
    }
  }

  // ---------------------------------------------------------------- Stray captures
  const auto stray = [](const fs::path& d) { Stray{}.write_to(d); };
  const auto depth0 = [](const fs::path& d) { return d / "depth" / "000000.png"; };
  c.capture("Stray depth PNG truncated", stray, [&](const fs::path& d) {
    write(depth0(d), read(depth0(d)).substr(0, 60));
    return depth0(d);
  });
  c.capture("Stray depth PNG wrong magic (JPEG bytes)", stray, [&](const fs::path& d) {
    write(depth0(d), "\xff\xd8\xff\xe0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00");
    return depth0(d);
  });
  c.capture("Stray depth PNG is 8-bit", stray, [&](const fs::path& d) {
    write(depth0(d), sftest::png_u8(16, 12, std::vector<std::uint8_t>(16 * 12, 9)));
    return depth0(d);
  });
  c.capture("Stray depth PNG is RGB", stray, [&](const fs::path& d) {
    write(depth0(d), sftest::encode_png_reference({2, 2, 16, PNG_COLOR_TYPE_RGB, false}, std::vector<std::uint32_t>(12, 7)));
    return depth0(d);
  });
  c.capture("Stray depth PNG claims 100000 x 100000", stray, [&](const fs::path& d) {
    write(depth0(d), sftest::patch_png_size(read(depth0(d)), 100000, 100000));
    return depth0(d);
  }, EK::limit_exceeded, "--max-image-side");
  c.capture("Stray depth PNG claims 16000 x 16000 (side ok, pixels over)", stray, [&](const fs::path& d) {
    write(depth0(d), sftest::patch_png_size(read(depth0(d)), 16000, 16000));
    return depth0(d);
  }, EK::limit_exceeded, "--max-image-pixels");
  c.capture("Stray depth PNG claims 4000 x 4000 in 300 bytes (decompression bomb)", stray, [&](const fs::path& d) {
    write(depth0(d), sftest::patch_png_size(read(depth0(d)), 4000, 4000));
    return depth0(d);
  });
  c.capture("Stray second depth map of another size", stray, [&](const fs::path& d) {
    fs::path p = d / "depth" / "000001.png";
    write(p, sftest::png_u16(8, 6, depth_pattern(8, 6)));
    return p;
  }, EK::invalid_input, "wrong image size");
  c.capture("Stray confidence map of the wrong size", stray, [&](const fs::path& d) {
    fs::path p = d / "confidence" / "000000.png";
    write(p, sftest::png_u8(4, 4, std::vector<std::uint8_t>(16, 1)));
    return p;
  }, EK::invalid_input, "wrong image size");
  c.capture("Stray confidence map is 16-bit", stray, [&](const fs::path& d) {
    fs::path p = d / "confidence" / "000000.png";
    write(p, sftest::png_u16(16, 12, depth_pattern(16, 12)));
    return p;
  });
  c.capture("Stray depth PNG with a corrupt IDAT CRC", stray, [&](const fs::path& d) {
    std::string b = read(depth0(d));
    const std::size_t at = b.find("IDAT");
    b[at + 10] = char(b[at + 10] ^ 0x55);
    write(depth0(d), b);
    return depth0(d);
  });
  c.capture("Stray confidence PNG whose eXIf chunk claims 1.6 GB (fuzz regression)", stray, [&](const fs::path& d) {
    fs::path p = d / "confidence" / "000000.png";
    write(p, read(sftest::source_dir() / "fuzz" / "regressions" / "png_confidence" / "exif-chunk-claims-1.6GB.png"));
    return p;
  });
  const auto odo = [](const fs::path& d) { return d / "odometry.csv"; };
  c.capture("odometry.csv header lacks qw", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz\n1, 0, 0, 0, 0, 0, 0, 0\n");
    return odo(d);
  }, EK::invalid_input, "qw");
  c.capture("odometry.csv non-number", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\n1, 0, 0, abc, 0, 0, 0, 0, 1\n");
    return odo(d);
  }, EK::invalid_input, ":2:");
  c.capture("odometry.csv row with missing columns", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\n1, 0, 0, 0, 0, 0, 0, 0, 1\n2, 1, 0, 0\n");
    return odo(d);
  }, EK::invalid_input, ":3:");
  c.capture("odometry.csv empty", stray, [&](const fs::path& d) {
    write(odo(d), "");
    return odo(d);
  });
  c.capture("odometry.csv frame twice", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\n1, 0, 0, 0, 0, 0, 0, 0, 1\n2, 0, 0, 0, 0, 0, 0, 0, 1\n");
    return odo(d);
  });
  c.capture("odometry.csv negative frame number", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\n1, -4, 0, 0, 0, 0, 0, 0, 1\n");
    return odo(d);
  });
  c.capture("odometry.csv all poses NaN / infinite (no usable frame)", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\n1, 0, nan, 0, 0, 0, 0, 0, 1\n2, 1, 0, inf, 0, 0, 0, 0, 1\n"
                  "3, 2, 0, 0, 0, 0, 0, 0, -inf\n");
    return d;
  }, EK::invalid_input, "no usable frame");
  c.capture("odometry.csv mixed CR LF with a bad value on line 3", stray, [&](const fs::path& d) {
    write(odo(d), "timestamp, frame, x, y, z, qx, qy, qz, qw\r\n1, 0, 0, 0, 0, 0, 0, 0, 1\n2, 1, 0, 0, 0, 0, 0, 0, 1x\r\n");
    return odo(d);
  }, EK::invalid_input, ":3:");
  c.capture("odometry.csv over --max-text-bytes is refused before reading", stray, [&](const fs::path& d) {
    std::ofstream f(odo(d), std::ios::binary | std::ios::trunc);
    f.seekp((std::streamoff(600) << 20) - 1);  // sparse 600 MB file
    f.put('\n');
    return odo(d);
  }, EK::limit_exceeded, "--max-text-bytes");
  const auto camk = [](const fs::path& d) { return d / "camera_matrix.csv"; };
  c.capture("camera_matrix.csv two rows", stray, [&](const fs::path& d) {
    write(camk(d), "212.5, 0, 127.5\n0, 212.5, 95.5\n");
    return camk(d);
  });
  c.capture("camera_matrix.csv infinite fx", stray, [&](const fs::path& d) {
    write(camk(d), "inf, 0, 127.5\n0, 212.5, 95.5\n0, 0, 1\n");
    return camk(d);
  });
  c.capture("camera_matrix.csv negative fx", stray, [&](const fs::path& d) {
    write(camk(d), "-212.5, 0, 127.5\n0, 212.5, 95.5\n0, 0, 1\n");
    return camk(d);
  });
  c.capture("camera_matrix.csv mixed line endings, bad row 3", stray, [&](const fs::path& d) {
    write(camk(d), "212.5, 0, 127.5\r\n0, 212.5, 95.5\n0, 0\r\n");
    return camk(d);
  }, EK::invalid_input, ":3:");
  c.capture("Stray capture under a non-UTF-8 folder name", [](const fs::path& d) { Stray{}.write_to(d / "scan-\xe9\xff"); },
            [&](const fs::path& d) {
              fs::path p = d / "scan-\xe9\xff" / "depth" / "000000.png";
              write(p, "not a png");
              return p;
            },
            EK::invalid_input, "", "scan-\xe9\xff");

  // ---------------------------------------------------------------- Record3D exports
  const auto r3d = [](const fs::path& d) { write_record3d(d); };
  const auto meta = [](const fs::path& d) { return d / "metadata.json"; };
  c.capture("metadata.json not JSON", r3d, [&](const fs::path& d) {
    write(meta(d), "{\"K\": [1, 2,");
    return meta(d);
  });
  c.capture("metadata.json nested 100000 deep", r3d, [&](const fs::path& d) {
    write(meta(d), std::string(100000, '[') + std::string(100000, ']'));
    return meta(d);
  }, EK::limit_exceeded, "--max-json-depth");
  c.capture("metadata.json K is a string", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":"fx=10","w":6,"h":8,"poses":[[0,0,0,1,0,0,0]]})");
    return meta(d);
  }, EK::invalid_input, "\"K\"");
  c.capture("metadata.json poses is an object", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"poses":{"0":[0,0,0,1,0,0,0]}})");
    return meta(d);
  }, EK::invalid_input, "poses");
  c.capture("metadata.json negative width", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":-6,"h":8,"poses":[[0,0,0,1,0,0,0]]})");
    return meta(d);
  });
  c.capture("metadata.json absurd width 1e300", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":1e300,"h":8,"poses":[[0,0,0,1,0,0,0]]})");
    return meta(d);
  });
  c.capture("metadata.json missing K", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"w":6,"h":8,"poses":[[0,0,0,1,0,0,0]]})");
    return meta(d);
  });
  c.capture("metadata.json pose with six numbers", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"poses":[[0,0,1,0,0,0],[0,0,0,1,0,0,0]]})");
    return meta(d);
  });
  c.capture("metadata.json pose holds a string", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"poses":[[0,0,0,"1",0,0,0],[0,0,0,1,0,0,0]]})");
    return meta(d);
  });
  c.capture("metadata.json dw/dh disagree with the EXR", r3d, [&](const fs::path& d) {
    write(meta(d), R"({"K":[10,0,0,0,10,0,3,4,1],"w":6,"h":8,"dw":192,"dh":256,"poses":[[0,0,0,1,0,0,0],[0,0,0,1,0,0,0]]})");
    return d / "depth" / "0.exr";
  }, EK::invalid_input, "wrong image size");
  const auto exr0 = [](const fs::path& d) { return d / "depth" / "0.exr"; };
  c.capture("EXR truncated", r3d, [&](const fs::path& d) {
    write(exr0(d), read(exr0(d)).substr(0, 200));
    return exr0(d);
  });
  c.capture("EXR wrong magic", r3d, [&](const fs::path& d) {
    std::string b = read(exr0(d));
    b[0] = 'X';
    write(exr0(d), b);
    return exr0(d);
  });
  c.capture("EXR data window 100000 x 100000", r3d, [&](const fs::path& d) {
    std::string b = read(exr0(d));
    const std::size_t at = b.find("dataWindow");
    if (at == std::string::npos) throw std::runtime_error("no dataWindow in the test EXR");
    const std::size_t v = at + std::strlen("dataWindow") + 1 + std::strlen("box2i") + 1 + 4;  // xmin ymin xmax ymax
    b.replace(v + 8, 8, le32(99999) + le32(99999));
    write(exr0(d), b);
    return exr0(d);
  }, EK::limit_exceeded, "--max-image-side");
  c.capture("EXR channel is UINT", r3d, [&](const fs::path& d) {
    sftest::ExrSpec s;
    s.width = 6, s.height = 8, s.type = Imf::UINT;
    sftest::write_exr_reference(exr0(d), s, std::vector<float>(48, 1.0f));
    return exr0(d);
  });
  c.capture("EXR with two channels and no R or Y", r3d, [&](const fs::path& d) {
    sftest::ExrSpec s;
    s.width = 6, s.height = 8, s.channels = {"A", "B"};
    sftest::write_exr_reference(exr0(d), s, std::vector<float>(48, 1.0f));
    return exr0(d);
  });
  for (const char* reg : {"chlist-desync-allocates-722MB.exr", "attribute-name-with-newline.exr"})
    c.capture(std::string("EXR fuzz regression ") + reg, r3d, [&, reg](const fs::path& d) {
      write(exr0(d), read(sftest::source_dir() / "fuzz" / "regressions" / "exr_depth" / reg));
      return exr0(d);
    });

  // ---------------------------------------------------------------- 7-Scenes / 3DMatch
  const auto s7 = [](const fs::path& d) { write_7scenes(d); };
  const auto pose0 = [](const fs::path& d) { return d / "frame-000000.pose.txt"; };
  const auto intr = [](const fs::path& d) { return d / "camera-intrinsics.txt"; };
  c.capture("pose.txt with 15 numbers", s7, [&](const fs::path& d) {
    write(pose0(d), "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0\n");
    return pose0(d);
  });
  c.capture("pose.txt with a word", s7, [&](const fs::path& d) {
    write(pose0(d), "1 0 0 0\n0 1 0 0\n0 0 one 0\n0 0 0 1\n");
    return pose0(d);
  }, EK::invalid_input, ":3:");
  c.capture("pose.txt with 17 numbers", s7, [&](const fs::path& d) {
    write(pose0(d), "1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1 5\n");
    return pose0(d);
  });
  c.capture("camera-intrinsics.txt missing", s7, [&](const fs::path& d) {
    fs::remove(intr(d));
    return intr(d);
  });
  c.capture("camera-intrinsics.txt NaN", s7, [&](const fs::path& d) {
    write(intr(d), "nan 0 8\n0 20 6\n0 0 1\n");
    return intr(d);
  });
  c.capture("camera-intrinsics.txt not pinhole", s7, [&](const fs::path& d) {
    write(intr(d), "20 0 8\n0 20 6\n0 3 1\n");
    return intr(d);
  });
  c.capture("7-Scenes depth PNG of another size", s7, [&](const fs::path& d) {
    fs::path p = d / "frame-000001.depth.png";
    write(p, sftest::png_u16(4, 4, depth_pattern(4, 4)));
    return p;
  }, EK::invalid_input, "wrong image size");

  // ---------------------------------------------------------------- Redwood / Open3D
  const auto rw = [](const fs::path& d) { write_redwood(d); };
  const auto tlog = [](const fs::path& d) { return d / "trajectory.log"; };
  const auto rcam = [](const fs::path& d) { return d / "camera.json"; };
  c.capture("trajectory.log entry cut after two matrix rows", rw, [&](const fs::path& d) {
    write(tlog(d), "0 0 1\n1 0 0 0\n0 1 0 0\n");
    return tlog(d);
  });
  c.capture("trajectory.log header line with a word", rw, [&](const fs::path& d) {
    write(tlog(d), "0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\nframe 1 2\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    return tlog(d);
  }, EK::invalid_input, ":6:");
  c.capture("trajectory.log frame id twice, CRLF", rw, [&](const fs::path& d) {
    write(tlog(d), "0 0 1\r\n1 0 0 0\r\n0 1 0 0\r\n0 0 1 0\r\n0 0 0 1\r\n0 0 1\r\n1 0 0 0\r\n0 1 0 0\r\n0 0 1 0\r\n0 0 0 1\r\n");
    return tlog(d);
  }, EK::invalid_input, "twice");
  c.capture("trajectory.log with negative absurd frame ids", rw, [&](const fs::path& d) {
    write(tlog(d), "-99999999999999999999 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n");
    return tlog(d);
  });
  c.capture("Redwood camera JSON with a 3x3 row-major list of lists", rw, [&](const fs::path& d) {
    write(rcam(d), R"({"intrinsic_matrix": [[20, 0, 8], [0, 20, 6], [0, 0, 1]]})");
    return rcam(d);
  }, EK::invalid_input, "intrinsic_matrix");
  c.capture("Redwood camera JSON width is a string", rw, [&](const fs::path& d) {
    write(rcam(d), R"({"width": "16", "height": 12, "intrinsic_matrix": [20, 0, 0, 0, 20, 0, 8, 6, 1]})");
    return rcam(d);
  }, EK::invalid_input, "width");
  c.capture("Redwood camera JSON with an infinite focal length", rw, [&](const fs::path& d) {
    write(rcam(d), R"({"intrinsic_matrix": [1e400, 0, 0, 0, 20, 0, 8, 6, 1]})");
    return rcam(d);
  });
  c.capture("Redwood depth PNG truncated", rw, [&](const fs::path& d) {
    fs::path p = d / "depth" / "00001.png";
    write(p, read(p).substr(0, 45));
    return p;
  });

  // ---------------------------------------------------------------- saved volumes (mesh)
  const auto data_of = [](const fs::path& npy) {
    std::string b = read(npy);
    return b.substr(10 + std::size_t((unsigned char)b[8] | ((unsigned char)b[9] << 8)));
  };
  const std::string good_dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4, 2), }";
  c.volume("npy truncated", [&](const fs::path& p) {
    write(p, read(p).substr(0, read(p).size() - 9));
    return p;
  });
  c.volume("npy wrong magic", [&](const fs::path& p) {
    std::string b = read(p);
    b[1] = 'M';
    write(p, b);
    return p;
  });
  c.volume("npy dtype <f8", [&](const fs::path& p) {
    write(p, npy_with("{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3, 4, 2), }", data_of(p)));
    return p;
  });
  c.volume("npy absurd shape", [&](const fs::path& p) {
    write(p, npy_with("{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000, 100000, 2), }", data_of(p)));
    return p;
  }, EK::limit_exceeded, "--max-memory");
  c.volume("npy negative shape", [&](const fs::path& p) {
    write(p, npy_with("{'descr': '<f4', 'fortran_order': False, 'shape': (-2, 3, 4, 2), }", data_of(p)));
    return p;
  });
  c.volume("npy fortran order", [&](const fs::path& p) {
    write(p, npy_with("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3, 4, 2), }", data_of(p)));
    return p;
  });
  c.volume("npy NaN tsdf", [&](const fs::path& p) {
    std::string d = data_of(p);
    float nan = NAN;
    std::memcpy(d.data() + 8 * 5, &nan, 4);
    write(p, npy_with(good_dict, d));
    return p;
  }, EK::invalid_input, "voxel (x 1, y 1, z 0)");
  c.volume("npy negative weight", [&](const fs::path& p) {
    std::string d = data_of(p);
    float w = -1;
    std::memcpy(d.data() + 4, &w, 4);
    write(p, npy_with(good_dict, d));
    return p;
  });
  c.volume("npy unknown version", [&](const fs::path& p) {
    std::string b = read(p);
    b[6] = 9;
    write(p, b);
    return p;
  });
  c.volume("npy header length absurd (v2)", [&](const fs::path& p) {
    write(p, std::string("\x93NUMPY\x02\x00\xff\xff\xff\x7f", 12) + "{}");
    return p;
  });
  c.volume("npy dict key with a newline (fuzz regression)", [&](const fs::path& p) {
    write(p, read(sftest::source_dir() / "fuzz" / "regressions" / "volume_npy" / "dict-key-with-newline.npy"));
    return p;
  });
  const auto side = [](const fs::path& p) { return fs::path(p).replace_extension(".json"); };
  c.volume("sidecar missing", [&](const fs::path& p) {
    fs::remove(side(p));
    return side(p);
  });
  c.volume("sidecar not JSON", [&](const fs::path& p) {
    write(side(p), "origin_m = 0");
    return side(p);
  });
  c.volume("sidecar voxel size 0", [&](const fs::path& p) {
    write(side(p), R"({"origin_m": [0, 0, 0], "voxel_size_m": 0})");
    return side(p);
  });
  c.volume("sidecar origin of wrong type", [&](const fs::path& p) {
    write(side(p), R"({"origin_m": "here", "voxel_size_m": 0.01})");
    return side(p);
  });
  c.volume("sidecar nested 50000 deep", [&](const fs::path& p) {
    write(side(p), std::string(50000, '[') + std::string(50000, ']'));
    return side(p);
  }, EK::limit_exceeded, "--max-json-depth");
}

std::string kind_name(ErrorKind k) {
  switch (k) {
    case ErrorKind::invalid_input: return "invalid_input";
    case ErrorKind::limit_exceeded: return "limit_exceeded";
    case ErrorKind::io: return "io";
    default: return "other(" + std::to_string(int(k)) + ")";
  }
}

/// The library call for a case; throws what the reader throws.
void run_library(const Case& c) {
  switch (c.via) {
    case Via::mesh: (void)scanforge::read_mesh(c.input); break;
    case Via::volume: (void)scanforge::load_volume(c.input); break;
    case Via::capture: {
      auto src = scanforge::open_capture(c.input);
      scanforge::Frame f;
      while (src->next(f)) {
      }
      break;
    }
  }
}

}  // namespace

TEST(HostileCorpus, EveryMalformedFileGivesACleanErrorNamingIt) {
  sftest::TempDir tmp("sf-hostile");
  Corpus corpus(tmp.path());
  build_corpus(corpus);
  ASSERT_GE(corpus.cases.size(), 50u);
  std::size_t library_ok = 0, cli_ok = 0, cli_runs = 0;
  // A valid mesh for the other side of `compare`.
  const fs::path good_mesh = tmp / "good-tetra.obj";
  write(good_mesh, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n");
  for (const Case& c : corpus.cases) {
    SCOPED_TRACE(c.label + " [" + c.input.string() + "]");
    // Library: exactly scanforge::Error, of the expected kind, naming the file.
    bool threw = false;
    try {
      run_library(c);
    } catch (const Error& e) {
      threw = true;
      const std::string msg = e.what();
      EXPECT_EQ(kind_name(e.kind()), kind_name(c.kind)) << msg;
      EXPECT_NE(msg.find(c.named.string()), std::string::npos) << "message does not name " << c.named << ": " << msg;
      if (!c.needle.empty()) {
        EXPECT_NE(msg.find(c.needle), std::string::npos) << msg;
      }
      EXPECT_EQ(msg.find('\n'), std::string::npos) << msg;
      if (msg.find(c.named.string()) != std::string::npos) ++library_ok;
    } catch (const std::exception& e) {
      ADD_FAILURE() << "not a scanforge::Error: " << e.what();
      threw = true;
    }
    EXPECT_TRUE(threw) << "accepted a malformed file";

    // CLI: every command that reads this kind of input, as a user would run it.
    const std::string n = std::to_string(&c - corpus.cases.data());
    const fs::path out = tmp / ("out-" + n + ".stl"), sim = tmp / ("sim-" + n), scan_report = tmp / ("out-" + n + ".scan.json");
    const std::string cli = sftest::cli_path().string();
    std::vector<std::string> commands;
    if (c.via == Via::mesh) {
      commands = {cli + " check " + q(c.input), cli + " simulate " + q(c.input) + " -o " + q(sim) + " --frames 12 -q",
                  cli + " compare " + q(c.input) + " " + q(good_mesh), cli + " compare " + q(good_mesh) + " " + q(c.input)};
    }
    if (c.via == Via::capture) {
      commands = {cli + " reconstruct " + q(c.input) + " -o " + q(out) + " -q",
                  cli + " scan " + q(c.input) + " -o " + q(out) + " -q"};
    }
    if (c.via == Via::volume) commands = {cli + " mesh " + q(c.input) + " -o " + q(out)};
    bool all_ok = true;
    for (const std::string& cmd : commands) {
      SCOPED_TRACE(cmd);
      std::string output;
      const int rc = sftest::run_command(cmd, &output);
      const int expected_rc = scanforge::exit_code_for(c.kind);
      EXPECT_EQ(rc, expected_rc) << output;
      EXPECT_NE(output.find("scanforge: error: "), std::string::npos) << output;
      EXPECT_NE(output.find(c.named.string()), std::string::npos) << output;
      std::size_t lines = 0;
      for (std::size_t p = output.find("scanforge: error:"); p != std::string::npos; p = output.find("scanforge: error:", p + 1))
        ++lines;
      EXPECT_EQ(lines, 1u) << output;
      EXPECT_FALSE(fs::exists(out)) << "an output file was written";
      // `scan` records a failed scan in its report (by design); if there is one, it is complete.
      if (fs::exists(scan_report)) {
        EXPECT_TRUE(nlohmann::json::accept(read(scan_report))) << "partial scan report";
        fs::remove(scan_report);
      }
      EXPECT_TRUE(!fs::exists(sim) || fs::is_empty(sim)) << "simulate left a capture";
      // A limit error tells how to raise the limit: the flag it names must be one this command takes.
      if (c.kind == ErrorKind::limit_exceeded) {
        const std::size_t at = output.find("--max-");
        ASSERT_NE(at, std::string::npos) << "the limit error names no option: " << output;
        std::size_t e = at + 2;
        while (e < output.size() && (std::isalnum(static_cast<unsigned char>(output[e])) || output[e] == '-')) ++e;
        const std::string flag = output.substr(at, e - at);
        const std::string sub = cmd.substr(cli.size() + 1, cmd.find(' ', cli.size() + 1) - cli.size() - 1);
        std::string help;
        sftest::run_command(cli + " " + sub + " --help", &help);
        EXPECT_NE(help.find(flag + " "), std::string::npos)
            << "the error tells the user to raise " << flag << ", but `scanforge " << sub << "` has no such option";
      }
      all_ok = all_ok && rc == expected_rc && output.find(c.named.string()) != std::string::npos;
      ++cli_runs;
    }
    if (all_ok) ++cli_ok;
  }
  std::printf("hostile corpus: %zu malformed inputs; library named the file for %zu; %zu CLI runs (check, simulate, "
              "compare, reconstruct, scan, mesh), every command named it for %zu inputs\n",
              corpus.cases.size(), library_ok, cli_runs, cli_ok);
  // No temporary files may be left anywhere in the corpus folder.
  for (auto& e : fs::recursive_directory_iterator(tmp.path()))
    EXPECT_EQ(e.path().filename().string().find(".tmp-"), std::string::npos) << e.path();
}
