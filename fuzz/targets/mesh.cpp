// Mesh readers used by `scanforge check` and `simulate` (one target per format, chosen by
// SF_FUZZ_MESH_FORMAT). A mesh that parses is also checked (check_mesh, what `check` runs next)
// and round-tripped through the PLY and OBJ writers: reading what we wrote must give back the
// same positions, normals, vertex colours and triangles bit for bit.
#include <cstring>

#include <oneapi/tbb/global_control.h>

#include "fuzz/fuzz_common.hpp"
#include "mesh/mesh_io_internal.hpp"

using namespace scanforge;

namespace {

const char* kNames[] = {"fuzz/mesh.stl", "fuzz/mesh.obj", "fuzz/mesh.ply", "fuzz/mesh.off"};

bool same_bits(const std::vector<Vec3f>& a, const std::vector<Vec3f>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(Vec3f)) == 0);
}

bool same(const Mesh& a, const Mesh& b, bool normals) {
  return a.triangles == b.triangles && same_bits(a.positions, b.positions) &&
         (!normals || same_bits(a.normals, b.normals)) && a.colors == b.colors;
}

void round_trip(const Mesh& m, MeshFormat f, const char* what) {
  const std::string name = std::string("fuzz/round-trip.") + what;
  Mesh back;
  try {
    back = meshio::decode_mesh(encode_mesh(m, f), f, name, default_limits());
  } catch (const std::exception& e) {
    sffuzz::finding("cannot read back what the writer wrote", e.what());
  }
  // OBJ keeps normals only when the mesh has triangles to attach them to.
  const bool normals = f == MeshFormat::ply || !m.triangles.empty();
  if (!same(m, back, normals)) sffuzz::finding("write -> read is not the identity", name);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  // One thread: inputs are small, and waking TBB workers for each one costs more than the
  // parse (and makes timings noisy on a shared machine). The code paths are the same.
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  static const Limits limits = [] {
    Limits l = default_limits();
    l.max_mesh_vertices = 200000;  // the limit paths are reachable with small inputs
    l.max_mesh_triangles = 200000;
    return l;
  }();
  constexpr MeshFormat format = MeshFormat(SF_FUZZ_MESH_FORMAT);
  const std::string name = kNames[SF_FUZZ_MESH_FORMAT];
  sffuzz::run_parser(name, [&] {
    Mesh m = meshio::decode_mesh(sffuzz::as_text(data, size), format, name, limits);
    if (m.positions.size() > limits.max_mesh_vertices || m.triangles.size() > limits.max_mesh_triangles)
      sffuzz::finding("mesh over its limits was accepted", name);
    if (!m.normals.empty() && m.normals.size() != m.positions.size())
      sffuzz::finding("normals do not match vertices", name);
    if (!m.colors.empty() && m.colors.size() != m.positions.size())
      sffuzz::finding("vertex colours do not match vertices", name);
    for (const auto& t : m.triangles)
      for (std::uint32_t i : t)
        if (i >= m.positions.size()) sffuzz::finding("triangle index out of range was accepted", name);
    for (const Vec3f& p : m.positions)
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z))
        sffuzz::finding("non-finite vertex was accepted", name);
    MeshCheckReport r = check_mesh(m);
    if (r.vertices != m.positions.size() || r.triangles != m.triangles.size())
      sffuzz::finding("check_mesh counts differ from the mesh", name);
    if (r.printable && !r.problems.empty()) sffuzz::finding("printable mesh with problems", to_json(r));
    round_trip(m, MeshFormat::ply, "ply");
    round_trip(m, MeshFormat::obj, "obj");
  });
  return 0;
}
