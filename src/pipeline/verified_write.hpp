#pragma once
// The last step of every command that writes an extracted mesh (internal).
#include <filesystem>

#include "scanforge/extract.hpp"
#include "scanforge/geometry.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::pipeline_detail {

/// Writes `mesh` to `path` (write_mesh: temporary file, fsync, rename) only if check_mesh
/// finds it printable. The check runs on another thread while the bytes are encoded and
/// written, and the file is committed only after it passed; a mesh that fails is not written
/// (`path` untouched) and Error(internal) names the problems: the extraction guarantees a
/// printable mesh, so a failure is a bug to report.
void write_verified_mesh(const std::filesystem::path& path, const Mesh& mesh, MeshFormat format);

/// An extracted mesh (volume frame, metres) in the frame it is written in: the capture's world
/// in metres (T_world_volume) or the printer frame in millimetres (printer_transform, with
/// `up_in_volume`); transformed in its own arrays.
Mesh to_output_frame(Mesh&& volume_mesh, bool world_frame, const Rigid3d& T_world_volume, const Vec3d& up_in_volume);

/// The extraction's mesh, coloured by its vertex evidence when it has any (evidence_color).
Mesh colored_by_evidence(ExtractResult&& extracted);

}  // namespace scanforge::pipeline_detail
