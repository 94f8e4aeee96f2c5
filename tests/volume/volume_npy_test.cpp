// Saved volumes (.npy + JSON sidecar): round trip, an independent reading of the bytes, the
// header versions NumPy writes, and every malformed file or sidecar the loader must reject.
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <oneapi/tbb/global_control.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>

#include "common/test_util.hpp"
#include "scanforge/error.hpp"
#include "scanforge/volume.hpp"

using namespace scanforge;
namespace fs = std::filesystem;

namespace {

void write_bytes(const fs::path& p, const std::string& bytes) {
  std::ofstream out(p, std::ios::binary);
  out.write(bytes.data(), std::streamsize(bytes.size()));
}
std::string read_bytes(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

TsdfVolume make_volume(int nx = 13, int ny = 7, int nz = 5) {
  VolumeGeometry g;
  g.nx = nx;
  g.ny = ny;
  g.nz = nz;
  g.origin_m = {0.1, -0.2, 0.30000000000000004};
  g.voxel_size_m = 0.004;
  TsdfVolume v(g);
  for (int z = 0; z < nz; ++z)
    for (int y = 0; y < ny; ++y)
      for (int x = 0; x < nx; ++x) {
        v.at(x, y, z).tsdf = float(std::sin(0.3 * x + 0.7 * y - 0.2 * z));
        v.at(x, y, z).weight = float((x + 2 * y + 3 * z) % 7);
      }
  return v;
}

/// A .npy file with a given header dict and payload (version 1, 2 or 3).
std::string npy(const std::string& dict_in, const std::string& payload, int major = 1) {
  std::string dict = dict_in;
  std::size_t prefix = major == 1 ? 10 : 12;
  std::size_t total = prefix + dict.size() + 1;
  dict.append((64 - total % 64) % 64, ' ');
  dict += '\n';
  std::string s("\x93NUMPY", 6);
  s += char(major);
  s += char(0);
  std::size_t n = dict.size();
  s += char(n & 0xff);
  s += char((n >> 8) & 0xff);
  if (major != 1) {
    s += char((n >> 16) & 0xff);
    s += char((n >> 24) & 0xff);
  }
  return s + dict + payload;
}

std::string payload(std::size_t voxels, float tsdf = 0.5f, float weight = 1.0f) {
  std::string s;
  for (std::size_t i = 0; i < voxels; ++i) {
    s.append(reinterpret_cast<const char*>(&tsdf), 4);
    s.append(reinterpret_cast<const char*>(&weight), 4);
  }
  return s;
}

const std::string kGoodSidecar = R"({"origin_m": [0, 0, 0], "voxel_size_m": 0.01, "format": "scanforge-tsdf-1"})";
const std::string kDict = "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4, 2), }";

template <class F>
Error expect_error(F&& f, ErrorKind kind, const std::string& must_contain) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(int(e.kind()), int(kind)) << e.what();
    EXPECT_NE(std::string(e.what()).find(must_contain), std::string::npos)
        << "message '" << e.what() << "' lacks '" << must_contain << "'";
    return e;
  }
  ADD_FAILURE() << "no Error thrown (expected one mentioning '" << must_contain << "')";
  return Error(ErrorKind::internal, "");
}

/// Writes name.npy (+ name.json unless sidecar is null) and expects load_volume to fail.
void expect_bad(const sftest::TempDir& dir, const std::string& name, const std::string& npy_bytes,
                const char* sidecar, const std::string& also, ErrorKind kind = ErrorKind::invalid_input,
                bool sidecar_named = false) {
  SCOPED_TRACE(name);
  fs::path p = dir / (name + ".npy");
  write_bytes(p, npy_bytes);
  if (sidecar) write_bytes(dir / (name + ".json"), sidecar);
  fs::path named = sidecar_named ? dir / (name + ".json") : p;
  Error e = expect_error([&] { load_volume(p); }, kind, named.string());
  if (!also.empty()) {
    EXPECT_NE(std::string(e.what()).find(also), std::string::npos) << e.what() << " lacks " << also;
  }
}

}  // namespace

TEST(VolumeNpy, RoundTripIsExact) {
  sftest::TempDir dir("sf-npy");
  TsdfVolume v = make_volume();
  fs::path p = dir / "vol.npy";
  save_volume(p, v);
  ASSERT_TRUE(fs::exists(dir / "vol.json"));
  TsdfVolume back = load_volume(p);
  const VolumeGeometry &a = v.geometry(), &b = back.geometry();
  EXPECT_EQ(a.nx, b.nx);
  EXPECT_EQ(a.ny, b.ny);
  EXPECT_EQ(a.nz, b.nz);
  EXPECT_EQ(a.voxel_size_m, b.voxel_size_m);
  EXPECT_EQ(a.origin_m.x, b.origin_m.x);
  EXPECT_EQ(a.origin_m.y, b.origin_m.y);
  EXPECT_EQ(a.origin_m.z, b.origin_m.z);
  ASSERT_EQ(back.size(), v.size());
  EXPECT_EQ(std::memcmp(back.data(), v.data(), v.size() * sizeof(Voxel)), 0);
  // The block maps travel in the sidecar.
  EXPECT_EQ(back.touched_blocks(), v.touched_blocks());
  EXPECT_EQ(back.free_blocks(), v.free_blocks());
}

TEST(VolumeNpy, BlockMapsRoundTripAndDefaultToAllTouched) {
  sftest::TempDir dir("sf-npy");
  TsdfVolume v = make_volume(20, 17, 9);
  for (std::size_t b = 0; b < v.touched_blocks().size(); ++b) {
    v.touched_blocks()[b] = (b % 3) == 0;
    v.free_blocks()[b] = (b % 5) == 1;
  }
  fs::path p = dir / "maps.npy";
  save_volume(p, v);
  TsdfVolume back = load_volume(p);
  EXPECT_EQ(back.touched_blocks(), v.touched_blocks());
  EXPECT_EQ(back.free_blocks(), v.free_blocks());
  // A sidecar without the maps (written by another tool): every block touched, none free.
  std::ofstream(dir / "maps.json") << "{\"origin_m\": [0, 0, 0], \"voxel_size_m\": 0.01}";
  TsdfVolume plain = load_volume(p);
  for (auto t : plain.touched_blocks()) EXPECT_NE(t, 0);
  for (auto f : plain.free_blocks()) EXPECT_EQ(f, 0);
  // A malformed map is a clear error naming the sidecar.
  std::ofstream(dir / "maps.json") << "{\"origin_m\": [0, 0, 0], \"voxel_size_m\": 0.01, \"free_blocks_hex\": \"zz\"}";
  try {
    load_volume(p);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("maps.json"), std::string::npos) << e.what();
  }
}

TEST(VolumeNpy, FileLayoutMatchesNumPy) {
  // Reads the saved bytes independently: header per the .npy spec, then C-order (nz, ny, nx, 2).
  sftest::TempDir dir("sf-npy");
  TsdfVolume v = make_volume(5, 4, 3);
  save_volume(dir / "v.npy", v);
  std::string s = read_bytes(dir / "v.npy");
  ASSERT_GE(s.size(), 10u);
  EXPECT_EQ(s.substr(0, 6), std::string("\x93NUMPY", 6));
  EXPECT_EQ(s[6], 1);
  EXPECT_EQ(s[7], 0);
  std::size_t hlen = (unsigned char)s[8] | ((unsigned char)s[9] << 8);
  EXPECT_EQ((10 + hlen) % 64, 0u);
  std::string dict = s.substr(10, hlen);
  EXPECT_EQ(dict.back(), '\n');
  EXPECT_NE(dict.find("'descr': '<f4'"), std::string::npos) << dict;
  EXPECT_NE(dict.find("'fortran_order': False"), std::string::npos) << dict;
  EXPECT_NE(dict.find("'shape': (3, 4, 5, 2)"), std::string::npos) << dict;
  ASSERT_EQ(s.size(), 10 + hlen + 5 * 4 * 3 * 8);
  for (int z = 0; z < 3; ++z)
    for (int y = 0; y < 4; ++y)
      for (int x = 0; x < 5; ++x) {
        float f[2];
        std::memcpy(f, s.data() + 10 + hlen + (((z * 4 + y) * 5 + x) * 2) * 4, 8);
        EXPECT_EQ(f[0], v.at(x, y, z).tsdf);
        EXPECT_EQ(f[1], v.at(x, y, z).weight);
      }
  nlohmann::json j = nlohmann::json::parse(read_bytes(dir / "v.json"));
  EXPECT_EQ(j["format"], "scanforge-tsdf-1");
  EXPECT_EQ(j["voxel_size_m"].get<double>(), 0.004);
  EXPECT_EQ(j["origin_m"][2].get<double>(), 0.30000000000000004);
}

TEST(VolumeNpy, ReadsVersion2And3AndOtherDictSpellings) {
  sftest::TempDir dir("sf-npy");
  write_bytes(dir / "a.json", kGoodSidecar);
  for (int major : {2, 3}) {
    write_bytes(dir / "a.npy", npy(kDict, payload(24), major));
    TsdfVolume v = load_volume(dir / "a.npy");
    EXPECT_EQ(v.geometry().nx, 4);
    EXPECT_EQ(v.geometry().ny, 3);
    EXPECT_EQ(v.geometry().nz, 2);
    EXPECT_EQ(v.at(3, 2, 1).tsdf, 0.5f);
  }
  write_bytes(dir / "a.npy", npy(R"({"shape":(2,3,4,2),"fortran_order":False,"descr":"<f4"})", payload(24)));
  EXPECT_EQ(load_volume(dir / "a.npy").geometry().nx, 4);
  write_bytes(dir / "a.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2L, 3L, 4L, 2L), }", payload(24)));
  EXPECT_EQ(load_volume(dir / "a.npy").geometry().ny, 3);
  // A sidecar without "format" (older writers) is accepted; extra keys are ignored.
  write_bytes(dir / "a.json", R"({"origin_m": [1, 2, 3], "voxel_size_m": 0.5, "note": "x"})");
  EXPECT_EQ(load_volume(dir / "a.npy").geometry().origin_m.y, 2.0);
}

TEST(VolumeNpy, MalformedNpy) {
  sftest::TempDir dir("sf-npy");
  const char* sc = kGoodSidecar.c_str();
  std::string good = npy(kDict, payload(24));
  expect_bad(dir, "magic", "\x93NUMPX" + good.substr(6), sc, "magic");
  expect_bad(dir, "short", good.substr(0, 7), sc, "too short");
  expect_bad(dir, "hdrtrunc", good.substr(0, 40), sc, "header");
  std::string v9 = good;
  v9[6] = 9;
  expect_bad(dir, "version", v9, sc, "version 9");
  expect_bad(dir, "dict1", npy("not a dict", payload(24)), sc, "bad .npy header dict");
  expect_bad(dir, "dict2", npy("{'descr': '<f4', 'shape': (2, 3, 4, 2)}", payload(24)), sc, "fortran_order");
  expect_bad(dir, "dict3", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3, 4, 2), 'x': 1}", payload(24)),
             sc, "unexpected key");
  expect_bad(dir, "dict4", npy("{'descr': '<f4, 'fortran_order': False}", payload(24)), sc, "bad .npy header dict");
  expect_bad(dir, "dict5", npy("{'descr': '<f4', 'fortran_order': Maybe, 'shape': (2, 3, 4, 2)}", payload(24)), sc,
             "True or False");
  for (const char* dt : {"<f8", ">f4", "<i4", "|u1"}) {
    std::string d = "{'descr': '" + std::string(dt) + "', 'fortran_order': False, 'shape': (2, 3, 4, 2), }";
    expect_bad(dir, std::string("dtype") + dt[1] + dt[2], npy(d, payload(24)), sc, dt);
  }
  expect_bad(dir, "fortran", npy("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3, 4, 2), }", payload(24)), sc,
             "fortran_order");
  expect_bad(dir, "rank", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 4, 2), }", payload(24)), sc,
             "(nz, ny, nx, 2)");
  expect_bad(dir, "last", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 2, 4, 3), }", payload(24)), sc,
             "(nz, ny, nx, 2)");
  expect_bad(dir, "zero", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (0, 3, 4, 2), }", ""), sc,
             "non-positive");
  expect_bad(dir, "neg", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (-2, 3, 4, 2), }", payload(24)), sc,
             "non-positive");
  expect_bad(dir, "overflow",
             npy("{'descr': '<f4', 'fortran_order': False, 'shape': (2147483647, 2147483647, 2147483647, 2), }", ""),
             sc, "overflows");
  expect_bad(dir, "toolarge",
             npy("{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999, 1, 1, 2), }", ""), sc, "too large");
  expect_bad(dir, "trunc", good.substr(0, good.size() - 4), sc, "truncated");
  expect_bad(dir, "trail", good + std::string(8, '\0'), sc, "trailing");
  std::string nan = npy(kDict, payload(23) + payload(1, std::nanf(""), 1.0f));
  expect_bad(dir, "nan", nan, sc, "(x 3, y 2, z 1)");
  expect_bad(dir, "inf", npy(kDict, payload(1, INFINITY, 1.0f) + payload(23)), sc, "tsdf is not finite");
  expect_bad(dir, "negw", npy(kDict, payload(5) + payload(1, 0.0f, -1.0f) + payload(18)), sc, "(x 1, y 1, z 0)");
  expect_bad(dir, "nanw", npy(kDict, payload(5) + payload(1, 0.0f, std::nanf("")) + payload(18)), sc, "weight");
  expect_error([&] { load_volume(dir / "absent.npy"); }, ErrorKind::invalid_input, "absent.npy");
}

TEST(VolumeNpy, FirstBadVoxelIsNamedWhateverTheThreadCount) {
  // The voxels are checked in parallel chunks; the message must name the first bad voxel in
  // storage order, not whichever chunk finished first.
  sftest::TempDir dir("sf-npy");
  VolumeGeometry g;
  g.nx = 64;
  g.ny = 64;
  g.nz = 40;
  g.voxel_size_m = 0.002;
  TsdfVolume vol(g);
  const std::size_t first = 70001, later = 150000;  // in different chunks of 65,536 voxels
  vol.data()[later].tsdf = std::nanf("");
  vol.data()[first].weight = -1.0f;
  save_volume(dir / "v.npy", vol);
  const std::size_t x = first % 64, y = (first / 64) % 64, z = first / (64 * 64);
  const std::string where = "(x " + std::to_string(x) + ", y " + std::to_string(y) + ", z " + std::to_string(z) + ")";
  for (int threads : {1, 2, 8}) {
    SCOPED_TRACE(threads);
    tbb::global_control gc(tbb::global_control::max_allowed_parallelism, threads);
    try {
      load_volume(dir / "v.npy");
      ADD_FAILURE() << "expected an error";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("weight is negative"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(where), std::string::npos) << e.what();
    }
  }
  // Repaired, it loads with every voxel as saved (the loader reads into uninitialised memory).
  vol.data()[later].tsdf = 0.25f;
  vol.data()[first].weight = 3.0f;
  save_volume(dir / "v.npy", vol);
  const TsdfVolume back = load_volume(dir / "v.npy");
  ASSERT_EQ(back.size(), vol.size());
  EXPECT_EQ(std::memcmp(back.data(), vol.data(), vol.size() * sizeof(Voxel)), 0);
}

TEST(VolumeNpy, VolumeOverTheMemoryLimit) {
  sftest::TempDir dir("sf-npy");
  write_bytes(dir / "big.npy", npy(kDict, payload(24)));
  write_bytes(dir / "big.json", kGoodSidecar);
  Limits small = default_limits();
  small.max_volume_bytes = 100;
  expect_error([&] { load_volume(dir / "big.npy", small); }, ErrorKind::limit_exceeded, "--max-memory");
  // A header declaring terabytes in a tiny file: refused before anything is allocated.
  write_bytes(dir / "huge.npy", npy("{'descr': '<f4', 'fortran_order': False, 'shape': (100000, 100000, 100000, 2), }", ""));
  write_bytes(dir / "huge.json", kGoodSidecar);
  expect_error([&] { load_volume(dir / "huge.npy"); }, ErrorKind::limit_exceeded, "huge.npy");
}

TEST(VolumeNpy, BadSidecar) {
  sftest::TempDir dir("sf-npy");
  std::string good = npy(kDict, payload(24));
  expect_bad(dir, "none", good, nullptr, "sidecar", ErrorKind::invalid_input, true);
  struct Case {
    const char* name;
    const char* json;
    const char* says;
  } cases[] = {
      {"notjson", "{origin_m: 1", "not valid JSON"},
      {"array", "[1, 2, 3]", "object"},
      {"noorigin", R"({"voxel_size_m": 0.01})", "origin_m"},
      {"nosize", R"({"origin_m": [0, 0, 0]})", "voxel_size_m"},
      {"origin2", R"({"origin_m": [0, 0], "voxel_size_m": 0.01})", "three numbers"},
      {"originstr", R"({"origin_m": "0 0 0", "voxel_size_m": 0.01})", "three numbers"},
      {"originelem", R"({"origin_m": [0, "a", 0], "voxel_size_m": 0.01})", "three numbers"},
      {"sizestr", R"({"origin_m": [0, 0, 0], "voxel_size_m": "0.01"})", "must be a number"},
      {"sizezero", R"({"origin_m": [0, 0, 0], "voxel_size_m": 0})", "positive"},
      {"sizeneg", R"({"origin_m": [0, 0, 0], "voxel_size_m": -0.01})", "positive"},
      {"sizeinf", R"({"origin_m": [0, 0, 0], "voxel_size_m": 1e999})", "1e999"},
      {"origininf", R"({"origin_m": [0, 1e999, 0], "voxel_size_m": 0.01})", "1e999"},
      {"format", R"({"origin_m": [0, 0, 0], "voxel_size_m": 0.01, "format": "other"})", "scanforge-tsdf-1"},
  };
  for (const Case& c : cases) expect_bad(dir, c.name, good, c.json, c.says, ErrorKind::invalid_input, true);
}

TEST(VolumeNpy, SaveIsAtomic) {
  sftest::TempDir dir("sf-npy");
  expect_error([&] { save_volume(dir / "missing" / "v.npy", make_volume()); }, ErrorKind::io, "v.npy");
  EXPECT_TRUE(fs::is_empty(dir.path()));
  expect_error([&] { save_volume(dir / "e.npy", TsdfVolume{}); }, ErrorKind::invalid_input, "e.npy");
  EXPECT_TRUE(fs::is_empty(dir.path()));
  // Overwriting replaces both files and leaves no temporaries.
  save_volume(dir / "v.npy", make_volume(3, 3, 3));
  save_volume(dir / "v.npy", make_volume(4, 3, 2));
  EXPECT_EQ(load_volume(dir / "v.npy").geometry().nx, 4);
  std::size_t n = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) {
    (void)e;
    ++n;
  }
  EXPECT_EQ(n, 2u);
}
