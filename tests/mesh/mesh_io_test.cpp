// Mesh readers and writers: round trips, hand-written files in each format and dialect,
// malformed inputs, limits, and the atomicity of write_mesh.
#include <gtest/gtest.h>

#include <cstring>
#include <fstream>
#include <random>
#include <sstream>

#include "common/test_util.hpp"
#include "mesh/mesh_io_internal.hpp"
#include "mesh/mesh_fixtures.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

using namespace scanforge;
using namespace sftest;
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

bool same_bits(Vec3f a, Vec3f b) { return std::memcmp(&a, &b, sizeof(Vec3f)) == 0; }

void expect_identical(const Mesh& a, const Mesh& b) {
  ASSERT_EQ(a.positions.size(), b.positions.size());
  ASSERT_EQ(a.triangles.size(), b.triangles.size());
  ASSERT_EQ(a.normals.size(), b.normals.size());
  ASSERT_EQ(a.colors, b.colors);
  for (std::size_t i = 0; i < a.positions.size(); ++i)
    ASSERT_TRUE(same_bits(a.positions[i], b.positions[i])) << "vertex " << i;
  for (std::size_t i = 0; i < a.normals.size(); ++i)
    ASSERT_TRUE(same_bits(a.normals[i], b.normals[i])) << "normal " << i;
  for (std::size_t i = 0; i < a.triangles.size(); ++i) ASSERT_EQ(a.triangles[i], b.triangles[i]) << "triangle " << i;
}

/// Same triangles corner by corner (positions compared bitwise), any vertex numbering.
void expect_same_geometry(const Mesh& a, const Mesh& b) {
  ASSERT_EQ(a.positions.size(), b.positions.size());
  ASSERT_EQ(a.triangles.size(), b.triangles.size());
  for (std::size_t t = 0; t < a.triangles.size(); ++t)
    for (int c = 0; c < 3; ++c)
      ASSERT_TRUE(same_bits(a.positions[a.triangles[t][c]], b.positions[b.triangles[t][c]])) << t;
}

/// A torus whose coordinates carry full float precision (and a negative zero).
Mesh nasty_mesh() {
  Mesh m = make_torus(12, 8, 1.2345678, 0.3141592);
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> jitter(-1e-3f, 1e-3f);
  for (auto& p : m.positions) {
    p.x = p.x * 123.456f + jitter(rng);
    p.y = p.y * 1e-3f + jitter(rng) * 1e-4f;
    p.z = p.z * 7.0f + jitter(rng);
  }
  m.positions[0].z = -0.0f;
  m.positions[1].x = 3.0e-39f;  // subnormal
  m.positions[2].y = 3.4e38f;
  return m;
}

template <class F>
Error expect_error(F&& f, ErrorKind kind, const std::string& must_contain) {
  try {
    f();
  } catch (const Error& e) {
    EXPECT_EQ(int(e.kind()), int(kind)) << e.what();
    EXPECT_NE(std::string(e.what()).find(must_contain), std::string::npos)
        << "message '" << e.what() << "' lacks '" << must_contain << "'";
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "one line: " << e.what();
    return e;
  }
  ADD_FAILURE() << "no Error thrown (expected one mentioning '" << must_contain << "')";
  return Error(ErrorKind::internal, "");
}

/// Reads `content` written to a file called `name`; the error must name the file.
void expect_bad(const TempDir& dir, const std::string& name, const std::string& content,
                const std::string& also = "", ErrorKind kind = ErrorKind::invalid_input,
                const Limits& limits = default_limits()) {
  SCOPED_TRACE(name);
  fs::path p = dir / name;
  write_bytes(p, content);
  Error e = expect_error([&] { read_mesh(p, limits); }, kind, p.string());
  if (!also.empty()) {
    EXPECT_NE(std::string(e.what()).find(also), std::string::npos) << e.what() << " lacks " << also;
  }
}

std::string u32le(std::uint32_t v) {
  std::string s(4, '\0');
  for (int i = 0; i < 4; ++i) s[i] = char((v >> (8 * i)) & 0xff);
  return s;
}
std::string f32le(float f) {
  std::uint32_t u;
  std::memcpy(&u, &f, 4);
  return u32le(u);
}
template <class T>
std::string be(T v) {
  std::string s(sizeof(T), '\0');
  std::memcpy(s.data(), &v, sizeof(T));
  std::reverse(s.begin(), s.end());
  return s;
}

}  // namespace

// ---------------------------------------------------------------------------------------

TEST(MeshFormat, FromPathIsCaseInsensitive) {
  EXPECT_EQ(mesh_format_from_path("a/b.stl"), MeshFormat::stl);
  EXPECT_EQ(mesh_format_from_path("B.STL"), MeshFormat::stl);
  EXPECT_EQ(mesh_format_from_path("x.Obj"), MeshFormat::obj);
  EXPECT_EQ(mesh_format_from_path("x.PLY"), MeshFormat::ply);
  EXPECT_EQ(mesh_format_from_path("x.off"), MeshFormat::off);
  expect_error([] { mesh_format_from_path("scan.xyz"); }, ErrorKind::invalid_input, "scan.xyz");
  expect_error([] { mesh_format_from_path("noext"); }, ErrorKind::invalid_input, "noext");
}

TEST(MeshIo, RoundTripExactInEveryFormat) {
  TempDir dir("sf-mesh");
  for (const Mesh& m : {make_cube(), make_icosahedron(), nasty_mesh()}) {
    for (const char* ext : {".obj", ".ply", ".off"}) {
      SCOPED_TRACE(ext);
      fs::path p = dir / (std::string("m") + ext);
      write_mesh(p, m);
      Mesh back = read_mesh(p);
      expect_identical(m, back);
    }
    fs::path p = dir / "m.stl";
    write_mesh(p, m);
    Mesh back = read_mesh(p);
    expect_same_geometry(m, back);  // welded: the writer writes distinct positions
    MeshCheckReport a = check_mesh(m), b = check_mesh(back);
    EXPECT_EQ(a.euler, b.euler);
    EXPECT_EQ(a.printable, b.printable);
    EXPECT_EQ(a.volume, b.volume);
  }
}

TEST(MeshIo, StlReadNumbersVerticesByFirstUse) {
  // Vertices listed in order of first use: STL round trip is then the identity.
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  m.triangles = {{0, 1, 2}, {0, 3, 1}, {0, 2, 3}, {1, 3, 2}};
  TempDir dir("sf-mesh");
  write_mesh(dir / "t.stl", m);
  expect_identical(m, read_mesh(dir / "t.stl"));
}

TEST(MeshIo, NormalsRoundTripInObjAndPly) {
  Mesh m = make_icosahedron();
  for (const auto& p : m.positions) m.normals.push_back(to_f(normalized(to_d(p))));
  TempDir dir("sf-mesh");
  for (const char* name : {"n.obj", "n.ply"}) {
    write_mesh(dir / name, m);
    expect_identical(m, read_mesh(dir / name));
  }
  std::string obj = encode_mesh(m, MeshFormat::obj);
  EXPECT_NE(obj.find("\nvn "), std::string::npos);
  EXPECT_NE(obj.find("\nf 1//1 "), std::string::npos);
  std::string ply = encode_mesh(m, MeshFormat::ply);
  EXPECT_NE(ply.find("property float nx\n"), std::string::npos);
  EXPECT_EQ(ply.rfind("ply\nformat binary_little_endian 1.0\n", 0), 0u);
}

// Vertex colours (the evidence map of --evidence-colors): every byte value survives PLY and
// OBJ, with and without normals; a colour per vertex or none; STL and OFF, which cannot store
// them, refuse rather than drop them; a rigid transform keeps them.
TEST(MeshIo, VertexColorsRoundTripInPlyAndObjAndAreRefusedElsewhere) {
  Mesh m = make_icosahedron();
  for (std::size_t v = 0; v < m.positions.size(); ++v)
    m.colors.push_back({std::uint8_t(v * 23), std::uint8_t(255 - v * 11), std::uint8_t(v % 2 ? 255 : 0)});
  m.colors[1] = {0, 128, 255};
  TempDir dir("sf-mesh");
  for (bool normals : {false, true}) {
    if (normals)
      for (const auto& p : m.positions) m.normals.push_back(to_f(normalized(to_d(p))));
    for (const char* name : {"c.obj", "c.ply"}) {
      SCOPED_TRACE(std::string(name) + (normals ? " with normals" : ""));
      write_mesh(dir / name, m);
      expect_identical(m, read_mesh(dir / name));
    }
  }
  const std::string ply = encode_mesh(m, MeshFormat::ply);
  EXPECT_NE(ply.find("property uchar red\nproperty uchar green\nproperty uchar blue\n"), std::string::npos);
  const std::string obj = encode_mesh(m, MeshFormat::obj);
  EXPECT_NE(obj.find(" 0 0.501960814 1\n"), std::string::npos) << obj.substr(0, 300);
  for (MeshFormat f : {MeshFormat::stl, MeshFormat::off})
    expect_error([&] { encode_mesh(m, f); }, ErrorKind::invalid_input, "vertex colours");
  EXPECT_FALSE(fs::exists(dir / "c.stl"));
  expect_error([&] { write_mesh(dir / "c.stl", m); }, ErrorKind::invalid_input, "use a .ply or .obj");
  EXPECT_FALSE(fs::exists(dir / "c.stl"));
  Mesh bad = m;
  bad.colors.pop_back();
  expect_error([&] { encode_mesh(bad, MeshFormat::ply); }, ErrorKind::invalid_input, "vertex colours for");
  Rigid3d T;
  T.t = {1, 2, 3};
  EXPECT_EQ(transformed(m, T, 1000.0).colors, m.colors);
  // An OBJ whose vertices do not all carry a colour has none; "v x y z w" is not a colour.
  write_bytes(dir / "mixed.obj", "v 0 0 0 1 0 0\nv 1 0 0\nv 0 1 0 0 0 1\nf 1 2 3\n");
  EXPECT_TRUE(read_mesh(dir / "mixed.obj").colors.empty());
  write_bytes(dir / "w.obj", "v 0 0 0 0.5\nv 1 0 0 0.5\nv 0 1 0 0.5\nf 1 2 3\n");
  EXPECT_TRUE(read_mesh(dir / "w.obj").colors.empty());
  write_bytes(dir / "big.obj", "v 0 0 0 2 0 0\nv 1 0 0 2 0 0\nv 0 1 0 2 0 0\nf 1 2 3\n");
  EXPECT_TRUE(read_mesh(dir / "big.obj").colors.empty());
}

TEST(MeshIo, ObjWithoutNormalsWritesPlainFaces) {
  std::string obj = encode_mesh(make_tetrahedron(), MeshFormat::obj);
  EXPECT_NE(obj.find("\nf 1 3 2\n"), std::string::npos) << obj;
  EXPECT_EQ(obj.find("vn"), std::string::npos);
  EXPECT_NE(obj.find("\nv 1 0 0\n"), std::string::npos) << obj;
}

TEST(MeshIo, StlWriterComputesUnitFacetNormals) {
  Mesh m = make_icosahedron();
  // A tiny but non-degenerate triangle: float arithmetic would underflow its normal to zero.
  m.positions.push_back({0, 0, 0});
  m.positions.push_back({1e-20f, 0, 0});
  m.positions.push_back({0, 1e-20f, 0});
  m.triangles.push_back({12, 13, 14});
  std::string stl = encode_mesh(m, MeshFormat::stl);
  ASSERT_EQ(stl.size(), 84 + 50 * m.triangles.size());
  EXPECT_NE(stl.substr(0, 80).find("ScanForge"), std::string::npos);
  EXPECT_NE(stl.substr(0, 5), "solid");
  std::uint32_t n;
  std::memcpy(&n, stl.data() + 80, 4);
  EXPECT_EQ(n, m.triangles.size());
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    float f[12];
    std::memcpy(f, stl.data() + 84 + 50 * t, 48);
    Vec3d normal{f[0], f[1], f[2]};
    EXPECT_NEAR(norm(normal), 1.0, 1e-6) << t;
    Vec3d a{f[3], f[4], f[5]}, b{f[6], f[7], f[8]}, c{f[9], f[10], f[11]};
    Vec3d expect = normalized(cross(b - a, c - a));
    EXPECT_NEAR(dot(normal, expect), 1.0, 1e-6) << t;
  }
}

TEST(MeshIo, AsciiStl) {
  TempDir dir("sf-mesh");
  std::string text =
      "solid my tetra\r\n"
      "  facet normal 0 0 -1\r\n    outer loop\r\n      vertex 0 0 0\r\n      vertex 0 1 0\r\n"
      "      vertex 1 0 0\r\n    endloop\r\n  endfacet\r\n"
      "facet normal 0 -1 0 outer loop vertex 0 0 0 vertex 1 0 0 vertex 0 0 1 endloop endfacet\n"
      "  facet normal -1 0 0\n outer loop\n vertex 0 0 0\n vertex 0 0 1\n vertex 0 1 0\n endloop\n endfacet\n"
      "  facet normal 1 1 1\n outer loop\n vertex +1.0 0 0\n vertex 0 1e0 0\n vertex 0 0 10e-1\n endloop\n endfacet\n"
      "endsolid my tetra\n";
  write_bytes(dir / "t.stl", text);
  Mesh m = read_mesh(dir / "t.stl");
  EXPECT_EQ(m.positions.size(), 4u);
  EXPECT_EQ(m.triangles.size(), 4u);
  MeshCheckReport r = check_mesh(m);
  EXPECT_TRUE(r.printable);
  EXPECT_NEAR(r.volume, 1.0 / 6.0, 1e-12);
}

TEST(MeshIo, BinaryStlWhoseHeaderStartsWithSolid) {
  TempDir dir("sf-mesh");
  Mesh m = make_cube();
  std::string stl = encode_mesh(m, MeshFormat::stl);
  std::memcpy(stl.data(), "solid cube exported by a CAD tool   ", 36);
  write_bytes(dir / "c.stl", stl);
  Mesh back = read_mesh(dir / "c.stl");
  expect_same_geometry(m, back);
  EXPECT_TRUE(check_mesh(back).printable);
}

TEST(MeshIo, StlWeldsNegativeZero) {
  Mesh m = make_tetrahedron();
  std::string stl = encode_mesh(m, MeshFormat::stl);
  // Corner 0 of facet 1 is (0,0,0): store it as (-0,0,0). It must still weld.
  std::string neg = f32le(-0.0f);
  std::memcpy(stl.data() + 84 + 50 + 12, neg.data(), 4);
  TempDir dir("sf-mesh");
  write_bytes(dir / "z.stl", stl);
  Mesh back = read_mesh(dir / "z.stl");
  EXPECT_EQ(back.positions.size(), 4u);
  EXPECT_TRUE(check_mesh(back).printable);
}

TEST(MeshIo, ObjDialects) {
  TempDir dir("sf-mesh");
  std::string text =
      "# a cube face and a triangle, in every corner syntax\r\n"
      "mtllib x.mtl\no thing\ng group\ns 1\nusemtl m\n"
      "v 0 0 0\nv 1 0 0\nv 1 1 0 1.0\nv 0 1 0 0.5 0.5 0.5\n"
      "vt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\n"
      "f 1/1/1 2/2/1 3/3/1 4/1/1\n"   // quad -> two triangles
      "l 1 2\np 1\n"
      "v 0 0 1\n"
      "f -5 -4 -1   # negative: vertices 1 2 5\n"
      "f 2//1 3//1 5//1\n"
      "f 3/2 4/3 5/1\n";
  write_bytes(dir / "d.obj", text);
  Mesh m = read_mesh(dir / "d.obj");
  ASSERT_EQ(m.positions.size(), 5u);
  ASSERT_EQ(m.triangles.size(), 5u);
  using T = std::array<std::uint32_t, 3>;
  EXPECT_EQ(m.triangles[0], (T{0, 1, 2}));
  EXPECT_EQ(m.triangles[1], (T{0, 2, 3}));
  EXPECT_EQ(m.triangles[2], (T{0, 1, 4}));
  EXPECT_EQ(m.triangles[3], (T{1, 2, 4}));
  EXPECT_EQ(m.triangles[4], (T{2, 3, 4}));
  EXPECT_TRUE(m.normals.empty());  // not every corner names a normal
}

TEST(MeshIo, PlyBigEndianDoublesWithExtraProperties) {
  TempDir dir("sf-mesh");
  Mesh expect = make_cube(0.1f, {0.25f, -0.5f, 1.0f});
  std::string s =
      "ply\r\nformat binary_big_endian 1.0\r\ncomment written by the test\r\nobj_info nothing\r\n"
      "element vertex 8\r\nproperty uchar red\r\nproperty double x\r\nproperty double y\r\n"
      "property list uchar float texcoords\r\nproperty double z\r\nproperty short quality\r\n"
      "element face 6\r\nproperty int flags\r\nproperty list uchar int vertex_indices\r\n"
      "element edge 1\r\nproperty int vertex1\r\nproperty int vertex2\r\n"
      "end_header\r\n";
  for (const auto& p : expect.positions) {
    s += char(200);
    s += be<double>(p.x) + be<double>(p.y);
    s += char(2) + be<float>(0.5f) + be<float>(0.25f);
    s += be<double>(p.z) + be<std::int16_t>(-7);
  }
  const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4}, {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
  for (const auto& q : quads) {
    s += be<std::int32_t>(0) + char(4);
    for (int v : q) s += be<std::int32_t>(v);
  }
  s += be<std::int32_t>(0) + be<std::int32_t>(1);
  write_bytes(dir / "be.ply", s);
  Mesh m = read_mesh(dir / "be.ply");
  expect_identical(expect, m);  // the fixture's quads are split the same way
  EXPECT_TRUE(check_mesh(m).printable);
}

TEST(MeshIo, PlyLittleEndianSmallTypesAndAscii) {
  TempDir dir("sf-mesh");
  Mesh tet = make_tetrahedron();
  std::string s =
      "ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty short x\nproperty short y\n"
      "property short z\nelement face 4\nproperty list uint ushort vertex_index\nend_header\n";
  for (const auto& p : tet.positions)
    for (int k = 0; k < 3; ++k) {
      std::int16_t v = std::int16_t(p[k]);
      s.append(reinterpret_cast<const char*>(&v), 2);
    }
  for (const auto& t : tet.triangles) {
    s += u32le(3);
    for (std::uint32_t i : t) {
      std::uint16_t v = std::uint16_t(i);
      s.append(reinterpret_cast<const char*>(&v), 2);
    }
  }
  write_bytes(dir / "le.ply", s);
  expect_identical(tet, read_mesh(dir / "le.ply"));

  std::string a =
      "ply\nformat ascii 1.0\ncomment ascii\nelement vertex 4\nproperty float x\nproperty float y\n"
      "property float z\nproperty uchar alpha\nelement face 4\nproperty list uchar int vertex_indices\n"
      "end_header\n0 0 0 255\n1 0 0 255\n0 1 0 255\n0 0 1 255\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";
  write_bytes(dir / "a.ply", a);
  expect_identical(tet, read_mesh(dir / "a.ply"));
}

TEST(MeshIo, OffDialects) {
  TempDir dir("sf-mesh");
  std::string text =
      "# comment before the header\nOFF 5 2 0 # counts on the header line\n\n"
      "0 0 0\n1 0 0 # trailing comment\n1 1 0\n0 1 0\n  0.5 0.5 1\n"
      "4 0 1 2 3 255 0 0\n3 0 1 4\n";
  write_bytes(dir / "a.off", text);
  Mesh m = read_mesh(dir / "a.off");
  ASSERT_EQ(m.positions.size(), 5u);
  ASSERT_EQ(m.triangles.size(), 3u);
  EXPECT_EQ(m.triangles[1], (std::array<std::uint32_t, 3>{0, 2, 3}));
  std::string coff = "COFF\n3 1 3\n0 0 0 1 0 0 1\n1 0 0 0 1 0 1\n0 1 0 0 0 1 1\n3 0 1 2\n";
  write_bytes(dir / "c.off", coff);
  EXPECT_EQ(read_mesh(dir / "c.off").triangles.size(), 1u);
}

TEST(MeshIo, MalformedStl) {
  TempDir dir("sf-mesh");
  std::string good = encode_mesh(make_cube(), MeshFormat::stl);
  expect_bad(dir, "trunc.stl", good.substr(0, good.size() - 10), "truncated");
  expect_bad(dir, "empty.stl", "", "too short");
  expect_bad(dir, "magic.stl", "hello this is not a mesh", "not an ASCII STL");
  std::string absurd = good.substr(0, 84) + std::string(100, '\0');
  std::memcpy(absurd.data() + 80, u32le(0xffffffffu).data(), 4);
  expect_bad(dir, "absurd.stl", absurd, "4294967295");
  std::string nan = good;
  float q = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(nan.data() + 84 + 50 * 3 + 16, &q, 4);
  expect_bad(dir, "nan.stl", nan, "non-finite");
  std::string facet = "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\nendloop\nendfacet\n";
  expect_bad(dir, "noend.stl", facet, "endsolid");
  expect_bad(dir, "midfacet.stl", facet.substr(0, facet.find("vertex 0 1 0")), "truncated");
  expect_bad(dir, "nanascii.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 nan 0\n", ":4:");
  expect_bad(dir, "word.stl", "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 abc 0\n", "not a number");
  expect_bad(dir, "four.stl",
             "solid x\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\nvertex 0 1 0\n"
             "vertex 1 1 0\nendloop\nendfacet\nendsolid\n",
             ":7:");
  Limits small = default_limits();
  small.max_mesh_triangles = 5;
  expect_bad(dir, "big.stl", good, "max_mesh_triangles", ErrorKind::limit_exceeded, small);
  small = default_limits();
  small.max_mesh_vertices = 7;
  expect_bad(dir, "bigv.stl", good, "max_mesh_vertices", ErrorKind::limit_exceeded, small);
  expect_error([&] { read_mesh(dir / "missing.stl"); }, ErrorKind::invalid_input, "missing.stl");
}

TEST(MeshIo, MalformedObj) {
  TempDir dir("sf-mesh");
  const std::string v = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  expect_bad(dir, "range.obj", v + "f 1 2 9\n", ":4:");
  expect_bad(dir, "range2.obj", v + "f 1 2 3\nf 1 2 4\n", "out of range");
  expect_bad(dir, "zero.obj", v + "f 0 1 2\n", "index 0");
  expect_bad(dir, "neg.obj", v + "f -1 -2 -4\n", "before the first");
  expect_bad(dir, "nan.obj", "v 0 0 0\nv nan 0 0\n", ":2:");
  expect_bad(dir, "inf.obj", "v 0 0 1e39\n", "not finite");
  expect_bad(dir, "short.obj", "v 0 0\n", "three coordinates");
  expect_bad(dir, "word.obj", "v 0 0 x\n", "not a number");
  expect_bad(dir, "two.obj", v + "f 1 2\n", "at least 3");
  expect_bad(dir, "slashes.obj", v + "f 1/1/1/1 2 3\n", "too many");
  expect_bad(dir, "badint.obj", v + "f 1 2 3.5\n", "not an integer");
  expect_bad(dir, "vn.obj", v + "vn 0 0 1\nf 1//1 2//1 3//2\n", "normal index 2");
  Limits small = default_limits();
  small.max_mesh_vertices = 2;
  expect_bad(dir, "limitv.obj", v + "f 1 2 3\n", "max_mesh_vertices", ErrorKind::limit_exceeded, small);
  small = default_limits();
  small.max_mesh_triangles = 1;
  expect_bad(dir, "limitf.obj", v + "f 1 2 3\nf 3 2 1\n", "max_mesh_triangles", ErrorKind::limit_exceeded, small);
}

TEST(MeshIo, MalformedPly) {
  TempDir dir("sf-mesh");
  std::string good = encode_mesh(make_cube(), MeshFormat::ply);
  expect_bad(dir, "magic.ply", "plx\n" + good.substr(4), "not a PLY");
  expect_bad(dir, "empty.ply", "", "not a PLY");
  expect_bad(dir, "noend.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n", "end_header");
  expect_bad(dir, "trunc.ply", good.substr(0, good.size() - 7), "truncated");
  expect_bad(dir, "trailing.ply", good + "junk", "follow the last element");
  std::size_t body = good.find("end_header\n") + 11;
  std::string range = good;
  std::string big = u32le(8);
  std::memcpy(range.data() + body + 8 * 12 + 5 * 13 + 1, big.data(), 4);  // face 5, first index
  expect_bad(dir, "range.ply", range, "face 5");
  std::string nan = good;
  float q = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(nan.data() + body + 3 * 12 + 4, &q, 4);
  expect_bad(dir, "nan.ply", nan, "vertex 3");
  std::string absurd = good;
  absurd.replace(absurd.find("element vertex 8"), 16, "element vertex 4000000000");
  expect_bad(dir, "absurd.ply", absurd, "4000000000");
  expect_bad(dir, "type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\nend_header\n", ":4:");
  expect_bad(dir, "fmt.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n", "binary_middle_endian");
  expect_bad(dir, "noxyz.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n", "x, y or z");
  const std::string ah =
      "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
      "element face 1\nproperty list uchar int vertex_indices\nend_header\n";
  expect_bad(dir, "anum.ply", ah + "0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n", ":11:");
  expect_bad(dir, "arange.ply", ah + "0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n", "out of range");
  expect_bad(dir, "aneg.ply", ah + "0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "out of range");
  expect_bad(dir, "atwo.ply", ah + "0 0 0\n1 0 0\n0 1 0\n2 0 1        \n", "at least 3");
  expect_bad(dir, "atrunc.ply", ah + "0 0 0\n1 0 0\n0 1 0\n3 0 1", "truncated");
  expect_bad(dir, "aextra.ply", ah + "0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n", "after the last element");
  expect_bad(dir, "afit.ply", ah + "0 0 0\n1 0 0\n0 1 0\n300 0 1 2\n", "does not fit");
  Limits small = default_limits();
  small.max_mesh_vertices = 7;
  expect_bad(dir, "limit.ply", good, "max_mesh_vertices", ErrorKind::limit_exceeded, small);
  small = default_limits();
  small.max_mesh_triangles = 11;
  expect_bad(dir, "limitf.ply", good, "max_mesh_triangles", ErrorKind::limit_exceeded, small);
}

TEST(MeshIo, MalformedOff) {
  TempDir dir("sf-mesh");
  const std::string head = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n";
  expect_bad(dir, "magic.off", "OFX\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "OFF");
  expect_bad(dir, "empty.off", "", "empty");
  expect_bad(dir, "range.off", head + "3 0 1 3\n", ":6:");
  expect_bad(dir, "nan.off", "OFF\n3 1 0\n0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n", ":4:");
  expect_bad(dir, "truncv.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "");
  expect_bad(dir, "truncf.off", "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "truncated");
  expect_bad(dir, "absurd.off", "OFF\n1000000000000000 1 0\n0 0 0\n", "bad counts");
  expect_bad(dir, "counts.off", "OFF\nthree 1 0\n", "not a non-negative integer");
  expect_bad(dir, "extra.off", head + "3 0 1 2\n3 0 2 1\n", "unexpected data");
  expect_bad(dir, "two.off", head + "2 0 1\n", "at least 3");
  expect_bad(dir, "many.off", head + "4 0 1 2 2\n", "more than the mesh has");
  expect_bad(dir, "few.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n4 0 1 2\n", "fewer");
  Limits small = default_limits();
  small.max_mesh_vertices = 2;
  expect_bad(dir, "limit.off", head + "3 0 1 2\n", "max_mesh_vertices", ErrorKind::limit_exceeded, small);
}

TEST(MeshIo, TruncatedOffVertexListIsAnError) {
  TempDir dir("sf-mesh");
  // 4 declared vertices but one face line where the 4th vertex should be: the face line
  // parses as a vertex, then the face is missing.
  expect_bad(dir, "v.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "truncated");
  expect_bad(dir, "v2.off", "OFF\n5 1 0\n0 0 0\n1 0 0\n0 1 0\n", "truncated");
}

TEST(MeshIo, CompleteOffWithoutFinalNewlineIsFine) {
  TempDir dir("sf-mesh");
  write_bytes(dir / "ok.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2");
  EXPECT_EQ(read_mesh(dir / "ok.off").triangles.size(), 1u);
}

TEST(MeshIo, WriteIntoMissingFolderLeavesNothing) {
  TempDir dir("sf-mesh");
  fs::path p = dir / "no-such-folder" / "out.stl";
  expect_error([&] { write_mesh(p, make_cube()); }, ErrorKind::io, "out.stl");
  EXPECT_FALSE(fs::exists(dir / "no-such-folder"));
  EXPECT_TRUE(fs::is_empty(dir.path()));
}

TEST(MeshIo, FailedWriteLeavesExistingFileUntouched) {
  TempDir dir("sf-mesh");
  for (const char* name : {"keep.stl", "keep.obj", "keep.ply", "keep.off"}) {
    SCOPED_TRACE(name);
    fs::path p = dir / name;
    write_mesh(p, make_cube());
    const std::string before = read_bytes(p);
    Mesh bad = make_cube();
    bad.triangles.push_back({0, 1, 99});
    expect_error([&] { write_mesh(p, bad); }, ErrorKind::invalid_input, p.string());
    Mesh nan = make_cube();
    nan.positions[3].y = std::numeric_limits<float>::infinity();
    expect_error([&] { write_mesh(p, nan); }, ErrorKind::invalid_input, "non-finite");
    Mesh badn = make_cube();
    badn.normals.resize(3);
    expect_error([&] { write_mesh(p, badn); }, ErrorKind::invalid_input, "normals");
    EXPECT_EQ(read_bytes(p), before);
  }
  // Nothing but the four files: no temporaries left behind.
  EXPECT_EQ(sftest::entry_count(dir.path()), 4u);
  // And a successful write replaces the file.
  write_mesh(dir / "keep.stl", make_tetrahedron());
  EXPECT_EQ(read_mesh(dir / "keep.stl").triangles.size(), 4u);
}

TEST(MeshIo, ThrowingBeforeCommitLeavesExistingFileUntouched) {
  // The hook runs once every byte is in the temporary file (write_verified_mesh finishes its
  // check there): throwing from it must leave the old file and no temporary behind.
  TempDir dir("sf-mesh");
  const fs::path p = dir / "keep.stl";
  write_mesh(p, make_cube());
  const std::string before = read_bytes(p);
  bool called = false;
  expect_error(
      [&] {
        write_mesh(p, make_tetrahedron(), MeshFormat::stl, [&] {
          called = true;
          std::size_t files = 0;
          for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
          EXPECT_EQ(files, 2u) << "the temporary is written before the hook runs";
          throw Error(ErrorKind::internal, "refused by the hook");
        });
      },
      ErrorKind::internal, "refused by the hook");
  EXPECT_TRUE(called);
  EXPECT_EQ(read_bytes(p), before);
  EXPECT_EQ(sftest::entry_count(dir.path()), 1u);
  // A hook that returns lets the write commit.
  write_mesh(p, make_tetrahedron(), MeshFormat::stl, [] {});
  EXPECT_EQ(read_mesh(p).triangles.size(), 4u);
}

TEST(MeshIo, EncodeRejectsBadMeshes) {
  Mesh bad = make_tetrahedron();
  bad.triangles.push_back({0, 1, 4});
  expect_error([&] { encode_mesh(bad, MeshFormat::stl); }, ErrorKind::invalid_input, "vertex 4");
}

TEST(MeshTransform, RotationTranslationScale) {
  Mesh m = make_cube();
  for (const auto& p : m.positions) m.normals.push_back(to_f(normalized(to_d(p) - Vec3d{0.5, 0.5, 0.5})));
  Rigid3d T;
  T.R = quat_to_matrix(0, 0, std::sin(std::numbers::pi / 4), std::cos(std::numbers::pi / 4));  // 90 deg about z
  T.t = {1, 2, 3};
  Mesh out = transformed(m, T, 1000.0);
  ASSERT_EQ(out.positions.size(), m.positions.size());
  EXPECT_EQ(out.triangles, m.triangles);
  for (std::size_t i = 0; i < m.positions.size(); ++i) {
    const Vec3f& p = m.positions[i];
    // (x, y, z) -> (-y, x, z) + t, then * 1000
    EXPECT_NEAR(out.positions[i].x, 1000.0 * (-p.y + 1), 1e-3);
    EXPECT_NEAR(out.positions[i].y, 1000.0 * (p.x + 2), 1e-3);
    EXPECT_NEAR(out.positions[i].z, 1000.0 * (p.z + 3), 1e-3);
    EXPECT_NEAR(out.normals[i].x, -m.normals[i].y, 1e-6);
    EXPECT_NEAR(out.normals[i].y, m.normals[i].x, 1e-6);
    EXPECT_NEAR(norm(to_d(out.normals[i])), 1.0, 1e-6);
  }
  MeshCheckReport r = check_mesh(out);
  EXPECT_TRUE(r.printable);
  EXPECT_NEAR(r.volume, 1e9, 1e9 * 1e-6);  // scale^3
  Mesh mirrored = transformed(m, Rigid3d::identity(), -1.0);
  EXPECT_NEAR(mirrored.normals[0].x, -m.normals[0].x, 1e-7);
}

TEST(MeshTransform, InPlaceGivesTheSameBitsInTheSameArrays) {
  Mesh m = make_cube();
  for (const auto& p : m.positions) m.normals.push_back(to_f(normalized(to_d(p) - Vec3d{0.5, 0.5, 0.5})));
  Rigid3d T;
  T.R = quat_to_matrix(0.1, -0.2, 0.3, std::sqrt(0.86));  // a unit quaternion
  T.t = {0.25, -2, 7};
  for (double scale : {1000.0, -1.0}) {
    const Mesh copied = transformed(m, T, scale);
    Mesh src = m;
    const Vec3f* storage = src.positions.data();
    const Mesh moved = transformed(std::move(src), T, scale);
    EXPECT_EQ(moved.positions.data(), storage) << "no second copy of the positions";
    ASSERT_EQ(moved.positions.size(), copied.positions.size());
    ASSERT_EQ(moved.normals.size(), copied.normals.size());
    EXPECT_EQ(moved.triangles, copied.triangles);
    for (std::size_t i = 0; i < copied.positions.size(); ++i) {
      for (int a = 0; a < 3; ++a) {
        EXPECT_EQ(moved.positions[i][a], copied.positions[i][a]);
        EXPECT_EQ(moved.normals[i][a], copied.normals[i][a]);
      }
    }
  }
}

TEST(MeshIo, MutatedFilesGiveAMeshOrAnError) {
  // Random byte edits, truncations and insertions on valid files of every format: the decoder
  // must return a well-formed mesh (indices in range, finite coordinates) or throw Error.
  Mesh src = make_torus(6, 5);
  std::mt19937 rng(12345);
  Limits limits = default_limits();
  std::vector<std::pair<MeshFormat, std::string>> seeds;
  for (MeshFormat f : {MeshFormat::stl, MeshFormat::obj, MeshFormat::ply, MeshFormat::off})
    seeds.push_back({f, encode_mesh(src, f)});
  seeds.push_back({MeshFormat::stl, "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
                                    "vertex 0 1 0\nendloop\nendfacet\nendsolid t\n"});
  seeds.push_back({MeshFormat::ply,
                   "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                   "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"});
  std::size_t errors = 0, meshes = 0;
  const char alphabet[] = "0123456789 -+.eE\n/#nanif";
  for (const auto& [format, seed] : seeds) {
    for (int iter = 0; iter < 600; ++iter) {
      std::string s = seed;
      int edits = 1 + int(rng() % 4);
      for (int e = 0; e < edits && !s.empty(); ++e) {
        std::size_t at = rng() % s.size();
        switch (rng() % 4) {
          case 0: s[at] = char(rng() & 0xff); break;
          case 1: s[at] = alphabet[rng() % (sizeof(alphabet) - 1)]; break;
          case 2: s.resize(at); break;
          case 3: s.insert(at, 1, alphabet[rng() % (sizeof(alphabet) - 1)]); break;
        }
      }
      try {
        Mesh m = meshio::decode_mesh(s, format, "fuzz", limits);
        ++meshes;
        for (const auto& t : m.triangles)
          for (auto v : t) ASSERT_LT(v, m.positions.size());
        for (const auto& p : m.positions) ASSERT_TRUE(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z));
        ASSERT_TRUE(m.normals.empty() || m.normals.size() == m.positions.size());
        check_mesh(m);  // must not throw on anything a reader returns
      } catch (const Error& e) {
        ++errors;
        ASSERT_EQ(std::string(e.what()).rfind("fuzz", 0), 0u) << e.what();
      }
    }
  }
  EXPECT_GT(errors, 0u);
  EXPECT_GT(meshes, 0u);
}
