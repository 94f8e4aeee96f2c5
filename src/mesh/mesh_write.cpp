// Mesh writers (binary STL, OBJ, binary PLY, OFF), format detection and rigid transforms.
//
// The encoders stream into a sink in chunks so that write_mesh never holds a second copy of a
// large mesh in memory; encode_mesh uses the same encoders with a string sink. The mesh is
// validated completely before the first byte is produced, so a mesh that cannot be written
// never creates (or replaces) a file. Floats are printed with 9 significant digits, which
// round-trips every float exactly; STL facet normals are computed from the triangle in double.
#include <algorithm>
#include <cctype>
#include <charconv>
#include <functional>
#include <utility>

#include "io/file_io.hpp"
#include "mesh/mesh_io_internal.hpp"
#include "util/ascii.hpp"

namespace scanforge {
namespace {

using Sink = std::function<void(std::string_view)>;

/// Buffers output and hands it to the sink in chunks.
class ChunkWriter {
 public:
  // Starts small and grows to kChunk: a 1 MB reservation per encode made small meshes cost a
  // fresh mmap and page faults each time (it dominated the mesh fuzz targets).
  explicit ChunkWriter(const Sink& sink) : sink_(sink) { buf_.reserve(4096); }
  ~ChunkWriter() = default;
  std::string& buf() { return buf_; }
  void maybe_flush() {
    if (buf_.size() >= kChunk) flush();
  }
  void flush() {
    if (!buf_.empty()) sink_(buf_);
    buf_.clear();
  }
  void put_float(float v) {
    char tmp[32];
    auto r = std::to_chars(tmp, tmp + sizeof(tmp), v, std::chars_format::general, 9);
    buf_.append(tmp, r.ptr);
  }
  void put_uint(std::uint64_t v) {
    char tmp[24];
    auto r = std::to_chars(tmp, tmp + sizeof(tmp), v);
    buf_.append(tmp, r.ptr);
  }

 private:
  static constexpr std::size_t kChunk = std::size_t(1) << 20;
  const Sink& sink_;
  std::string buf_;
};

/// Throws Error(invalid_input) prefixed by `who` when the mesh cannot be written as `format`.
void validate_for_writing(const Mesh& mesh, MeshFormat format, const std::string& who) {
  const std::size_t V = mesh.positions.size();
  if (!mesh.normals.empty() && mesh.normals.size() != V)
    throw Error(ErrorKind::invalid_input, who + ": cannot write: the mesh has " + std::to_string(mesh.normals.size()) +
                                              " normals for " + std::to_string(V) + " vertices");
  if (!mesh.colors.empty() && mesh.colors.size() != V)
    throw Error(ErrorKind::invalid_input, who + ": cannot write: the mesh has " + std::to_string(mesh.colors.size()) +
                                              " vertex colours for " + std::to_string(V) + " vertices");
  if (!mesh.colors.empty() && (format == MeshFormat::stl || format == MeshFormat::off))
    throw Error(ErrorKind::invalid_input,
                who + ": cannot write vertex colours to " + (format == MeshFormat::stl ? "STL" : "OFF") +
                    ", which has no place for them; use a .ply or .obj file name");
  for (std::size_t v = 0; v < V; ++v) {
    const Vec3f& p = mesh.positions[v];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
      throw Error(ErrorKind::invalid_input,
                  who + ": cannot write: vertex " + std::to_string(v) + " has a non-finite coordinate");
  }
  for (std::size_t t = 0; t < mesh.triangles.size(); ++t)
    for (std::uint32_t i : mesh.triangles[t])
      if (i >= V)
        throw Error(ErrorKind::invalid_input, who + ": cannot write: triangle " + std::to_string(t) + " uses vertex " +
                                                  std::to_string(i) + " but the mesh has " + std::to_string(V) +
                                                  " vertices");
  if (format == MeshFormat::stl && mesh.triangles.size() > 0xffffffffull)
    throw Error(ErrorKind::invalid_input, who + ": cannot write: binary STL holds at most 4294967295 triangles");
}

void encode_stl(const Mesh& mesh, const Sink& sink) {
  std::string header = "ScanForge binary STL (facet normals computed from the triangles)";
  header.resize(80, ' ');
  meshio::append_le<std::uint32_t>(header, std::uint32_t(mesh.triangles.size()));
  sink(header);
  // 50-byte records written in place, a batch of triangles per chunk handed to the sink.
  constexpr std::size_t kRecord = 50, kBatch = std::size_t(1) << 14;
  const std::size_t F = mesh.triangles.size();
  std::string buf;
  for (std::size_t t0 = 0; t0 < F; t0 += kBatch) {
    const std::size_t n = std::min(kBatch, F - t0);
    buf.resize(n * kRecord);
    char* o = buf.data();
    for (std::size_t i = 0; i < n; ++i, o += kRecord) {
      const auto& t = mesh.triangles[t0 + i];
      const Vec3f& a = mesh.positions[t[0]];
      const Vec3f& c1 = mesh.positions[t[1]];
      const Vec3f& c2 = mesh.positions[t[2]];
      const Vec3d nd = normalized(cross(to_d(c1) - to_d(a), to_d(c2) - to_d(a)));
      const float rec[12] = {float(nd.x), float(nd.y), float(nd.z), a.x, a.y, a.z, c1.x, c1.y, c1.z, c2.x, c2.y, c2.z};
      for (int k = 0; k < 12; ++k) meshio::store_le<float>(o + 4 * k, rec[k]);
      o[48] = 0;  // attribute byte count
      o[49] = 0;
    }
    sink(buf);
  }
}

void encode_obj(const Mesh& mesh, const Sink& sink) {
  ChunkWriter w(sink);
  std::string& b = w.buf();
  b += "# ScanForge OBJ: " + std::to_string(mesh.positions.size()) + " vertices, " +
       std::to_string(mesh.triangles.size()) + " triangles\n";
  const bool normals = !mesh.normals.empty(), colors = !mesh.colors.empty();
  for (std::size_t v = 0; v < mesh.positions.size(); ++v) {
    const Vec3f& p = mesh.positions[v];
    b += "v ";
    w.put_float(p.x);
    b += ' ';
    w.put_float(p.y);
    b += ' ';
    w.put_float(p.z);
    if (colors)  // the "v x y z r g b" extension MeshLab, Blender and CloudCompare read
      for (std::uint8_t c : mesh.colors[v]) {
        b += ' ';
        w.put_float(float(c) / 255.0f);
      }
    b += '\n';
    w.maybe_flush();
  }
  if (normals)
    for (const Vec3f& n : mesh.normals) {
      b += "vn ";
      w.put_float(n.x);
      b += ' ';
      w.put_float(n.y);
      b += ' ';
      w.put_float(n.z);
      b += '\n';
      w.maybe_flush();
    }
  for (const auto& t : mesh.triangles) {
    b += 'f';
    for (std::uint32_t i : t) {
      b += ' ';
      w.put_uint(std::uint64_t(i) + 1);
      if (normals) {
        b += "//";
        w.put_uint(std::uint64_t(i) + 1);
      }
    }
    b += '\n';
    w.maybe_flush();
  }
  w.flush();
}

void encode_ply(const Mesh& mesh, const Sink& sink) {
  ChunkWriter w(sink);
  std::string& b = w.buf();
  const bool normals = !mesh.normals.empty(), colors = !mesh.colors.empty();
  b += "ply\nformat binary_little_endian 1.0\ncomment ScanForge\n";
  b += "element vertex " + std::to_string(mesh.positions.size()) + "\n";
  b += "property float x\nproperty float y\nproperty float z\n";
  if (normals) b += "property float nx\nproperty float ny\nproperty float nz\n";
  if (colors) b += "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  b += "element face " + std::to_string(mesh.triangles.size()) + "\n";
  b += "property list uchar uint vertex_indices\nend_header\n";
  for (std::size_t v = 0; v < mesh.positions.size(); ++v) {
    for (int k = 0; k < 3; ++k) meshio::append_le<float>(b, mesh.positions[v][k]);
    if (normals)
      for (int k = 0; k < 3; ++k) meshio::append_le<float>(b, mesh.normals[v][k]);
    if (colors)
      for (std::uint8_t c : mesh.colors[v]) b += char(c);
    w.maybe_flush();
  }
  for (const auto& t : mesh.triangles) {
    b += char(3);
    for (std::uint32_t i : t) meshio::append_le<std::uint32_t>(b, i);
    w.maybe_flush();
  }
  w.flush();
}

void encode_off(const Mesh& mesh, const Sink& sink) {
  ChunkWriter w(sink);
  std::string& b = w.buf();
  b += "OFF\n# ScanForge\n" + std::to_string(mesh.positions.size()) + " " + std::to_string(mesh.triangles.size()) +
       " 0\n";
  for (const Vec3f& p : mesh.positions) {
    w.put_float(p.x);
    b += ' ';
    w.put_float(p.y);
    b += ' ';
    w.put_float(p.z);
    b += '\n';
    w.maybe_flush();
  }
  for (const auto& t : mesh.triangles) {
    b += '3';
    for (std::uint32_t i : t) {
      b += ' ';
      w.put_uint(i);
    }
    b += '\n';
    w.maybe_flush();
  }
  w.flush();
}

void encode_to(const Mesh& mesh, MeshFormat format, const Sink& sink) {
  switch (format) {
    case MeshFormat::stl: return encode_stl(mesh, sink);
    case MeshFormat::obj: return encode_obj(mesh, sink);
    case MeshFormat::ply: return encode_ply(mesh, sink);
    case MeshFormat::off: return encode_off(mesh, sink);
  }
}

}  // namespace

MeshFormat mesh_format_from_path(const std::filesystem::path& path) {
  const std::string ext = util::ascii_lower(path.extension().string());
  if (ext == ".stl") return MeshFormat::stl;
  if (ext == ".obj") return MeshFormat::obj;
  if (ext == ".ply") return MeshFormat::ply;
  if (ext == ".off") return MeshFormat::off;
  throw Error(ErrorKind::invalid_input, path.string() + ": unknown mesh format '" + ext +
                                            "'; use a .stl, .obj, .ply or .off file name");
}

bool mesh_format_has_colors(MeshFormat format) { return format == MeshFormat::ply || format == MeshFormat::obj; }

std::string encode_mesh(const Mesh& mesh, MeshFormat format) {
  validate_for_writing(mesh, format, "mesh");
  std::string out;
  if (format == MeshFormat::stl) out.reserve(84 + 50 * mesh.triangles.size());  // the exact size
  Sink sink = [&out](std::string_view s) { out.append(s); };
  encode_to(mesh, format, sink);
  return out;
}

void write_mesh(const std::filesystem::path& path, const Mesh& mesh) {
  write_mesh(path, mesh, mesh_format_from_path(path));
}

void write_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format) {
  write_mesh(path, mesh, format, [] {});
}

void write_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format,
                const std::function<void()>& before_commit) {
  validate_for_writing(mesh, format, path.string());  // before any file exists
  io::AtomicFile file(path);
  Sink sink = [&file](std::string_view s) { file.write(s); };
  encode_to(mesh, format, sink);
  before_commit();
  file.commit();
}

Mesh transformed(const Mesh& mesh, const Rigid3d& T, double scale) {
  Mesh out;
  out.triangles = mesh.triangles;
  out.positions = mesh.positions;
  out.normals = mesh.normals;
  out.colors = mesh.colors;
  return transformed(std::move(out), T, scale);
}

Mesh transformed(Mesh&& mesh, const Rigid3d& T, double scale) {
  Mesh out = std::move(mesh);
  for (Vec3f& p : out.positions) p = to_f((T * to_d(p)) * scale);
  // A negative scale is a point reflection: it turns surfaces inside out, so normals follow.
  const double s = scale < 0 ? -1.0 : 1.0;
  for (Vec3f& n : out.normals) n = to_f((T.R * to_d(n)) * s);
  return out;
}

}  // namespace scanforge
