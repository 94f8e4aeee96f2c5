#pragma once
/// \file mesh.hpp
/// Triangle meshes: plain arrays, file I/O (STL, OBJ, PLY, OFF) and the printability check.
#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "scanforge/geometry.hpp"
#include "scanforge/limits.hpp"

namespace scanforge {

/// Indexed triangle mesh. Triangles are counter-clockwise seen from outside (outward normals).
/// Units are whatever the producer states (the library produces metres, world frame).
struct Mesh {
  std::vector<Vec3f> positions;
  std::vector<Vec3f> normals;  ///< per-vertex unit normals, or empty
  /// Per-vertex colours (8-bit red, green, blue), or empty. Written to PLY (red, green, blue
  /// uchar properties) and OBJ ("v x y z r g b", components 0-1); STL and OFF have no place
  /// for them and refuse a coloured mesh rather than drop the colours silently.
  std::vector<std::array<std::uint8_t, 3>> colors;
  std::vector<std::array<std::uint32_t, 3>> triangles;
};

enum class MeshFormat { stl, obj, ply, off };

/// Format from a path's extension (case-insensitive). Throws Error(invalid_input) naming the
/// path for an unknown extension.
MeshFormat mesh_format_from_path(const std::filesystem::path& path);

/// Whether the format stores per-vertex colours (Mesh::colors): PLY and OBJ.
bool mesh_format_has_colors(MeshFormat format);

/// Reads STL (binary or ASCII; vertices welded by exact coordinates, as slicers do), OBJ
/// (v/f, polygons fan-triangulated, negative indices), PLY (ascii, binary little/big endian)
/// or OFF. Throws Error(invalid_input) naming the file for malformed content and
/// Error(limit_exceeded) for meshes past `limits`.
Mesh read_mesh(const std::filesystem::path& path, const Limits& limits = default_limits());

/// Serialises a mesh in memory. STL: binary, facet normals computed from the triangle.
/// OBJ: "v"/"vn"/"f". PLY: binary little endian, float xyz (+ normals when present).
std::string encode_mesh(const Mesh& mesh, MeshFormat format);

/// Writes a mesh atomically: to a temporary file beside `path`, flushed and fsync'ed, then
/// renamed over `path`. On any failure the temporary file is removed, an existing file at
/// `path` is untouched, and Error(io) says what happened.
void write_mesh(const std::filesystem::path& path, const Mesh& mesh);
void write_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format);
/// As above, and calls `before_commit` once every byte is in the temporary file, before it is
/// fsync'ed and renamed over `path`: an exception from it removes the temporary, leaves `path`
/// untouched and propagates (for a check that runs while the file is being written).
void write_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format,
                const std::function<void()>& before_commit);

/// Per connected component (triangles connected through shared edges).
struct MeshComponentReport {
  std::size_t vertices = 0, triangles = 0;
  std::size_t boundary_edges = 0;
  long long euler = 0;      ///< V - E + F
  long long genus = -1;     ///< (2 - euler) / 2 for a closed orientable component, else -1
  double volume = 0;        ///< signed enclosed volume (units^3), meaningful when closed
  double area = 0;
};

/// The project's own validator. "printable" is true only when the mesh is non-empty,
/// closed (no boundary edges), 2-manifold (every edge in exactly two triangles, every
/// vertex's triangles forming one disk), consistently oriented (each edge traversed in
/// opposite directions), free of degenerate (zero-area) triangles and of coincident
/// vertices, and encloses a positive volume per component (outward normals).
struct MeshCheckReport {
  std::size_t vertices = 0, triangles = 0, components = 0;
  std::size_t boundary_edges = 0;
  std::size_t nonmanifold_edges = 0;     ///< edges in more than two triangles
  std::size_t nonmanifold_vertices = 0;  ///< vertices whose triangle fan is not one disk
  std::size_t degenerate_triangles = 0;  ///< zero area or repeated vertex index
  std::size_t coincident_vertices = 0;   ///< distinct vertices with equal coordinates
  std::size_t misoriented_edges = 0;     ///< manifold edges traversed in the same direction
  std::size_t unreferenced_vertices = 0;
  long long euler = 0;
  double volume = 0, area = 0;
  bool oriented_outward = false;         ///< every closed component has positive volume
  bool printable = false;
  std::vector<MeshComponentReport> component_reports;  ///< largest first
  std::vector<std::string> problems;     ///< one human-readable line per failed criterion
};

MeshCheckReport check_mesh(const Mesh& mesh);
/// JSON object with every field above.
std::string to_json(const MeshCheckReport& report);

/// Applies p' = scale * (T * p) to positions and rotates normals (colours are kept). Returns a
/// new mesh.
Mesh transformed(const Mesh& mesh, const Rigid3d& T, double scale = 1.0);
/// The same, in the given mesh's own arrays (no second copy of a large mesh in memory).
Mesh transformed(Mesh&& mesh, const Rigid3d& T, double scale = 1.0);

}  // namespace scanforge
