// The finish step: extraction, the printer frame (millimetres, +Z up, resting on z = 0),
// a final verification of the mesh exactly as it will be written (float32, file units), and
// the atomic write. If the verification finds any defect nothing is written: the watertight
// guarantee is checked, not assumed.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>

#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"
#include "pipeline/verified_write.hpp"

namespace scanforge {
namespace {
using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

/// Rotation taking unit vector `up` to +Z (exact for the ARKit +Y-up world).
Mat3d rotation_up_to_z(Vec3d up) {
  up = normalized(up);
  Mat3d R;
  if (std::fabs(up.x) < 1e-12 && std::fabs(up.z) < 1e-12 && up.y > 0) {
    // (x, y, z) -> (x, -z, y)
    R.m[0][0] = 1; R.m[0][1] = 0; R.m[0][2] = 0;
    R.m[1][0] = 0; R.m[1][1] = 0; R.m[1][2] = -1;
    R.m[2][0] = 0; R.m[2][1] = 1; R.m[2][2] = 0;
    return R;
  }
  const Vec3d z{0, 0, 1};
  Vec3d axis = cross(up, z);
  double s = norm(axis), c = dot(up, z);
  if (s < 1e-12) {
    if (c > 0) return Mat3d::identity();
    R.m[1][1] = -1; R.m[2][2] = -1;  // 180 degrees about x
    return R;
  }
  axis = axis * (1.0 / s);
  const double t = 1 - c;
  const double x = axis.x, y = axis.y, w = axis.z;
  R.m[0][0] = c + x * x * t;     R.m[0][1] = x * y * t - w * s; R.m[0][2] = x * w * t + y * s;
  R.m[1][0] = y * x * t + w * s; R.m[1][1] = c + y * y * t;     R.m[1][2] = y * w * t - x * s;
  R.m[2][0] = w * x * t - y * s; R.m[2][1] = w * y * t + x * s; R.m[2][2] = c + w * w * t;
  return R;
}
}  // namespace

Rigid3d printer_transform(const Mesh& mesh, const Vec3d& world_up) {
  Rigid3d T;
  T.R = rotation_up_to_z(world_up);
  double lo[3] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity(),
                  std::numeric_limits<double>::infinity()};
  double hi[3] = {-lo[0], -lo[1], -lo[2]};
  for (const Vec3f& p : mesh.positions) {
    Vec3d q = T.R * to_d(p);
    for (int a = 0; a < 3; ++a) {
      lo[a] = std::min(lo[a], q[a]);
      hi[a] = std::max(hi[a], q[a]);
    }
  }
  if (mesh.positions.empty()) return T;
  T.t = Vec3d{-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]};
  return T;
}

Mesh pipeline_detail::to_output_frame(Mesh&& volume_mesh, bool world_frame, const Rigid3d& T_world_volume,
                                      const Vec3d& up_in_volume) {
  if (world_frame) return transformed(std::move(volume_mesh), T_world_volume, 1.0);
  const Rigid3d T = printer_transform(volume_mesh, up_in_volume);
  return transformed(std::move(volume_mesh), T, 1000.0);
}

MeshFormat output_mesh_format(const std::filesystem::path& output, const ExtractParams& extraction, bool colors) {
  const MeshFormat fmt = mesh_format_from_path(output);
  if (extraction.vertex_evidence && colors)
    throw Error(ErrorKind::invalid_input,
                output.string() + ": --evidence-colors and --color both colour the vertices: choose one");
  if ((extraction.vertex_evidence || colors) && !mesh_format_has_colors(fmt))
    throw Error(ErrorKind::invalid_input, output.string() + ": " +
                                              (colors ? "vertex colours" : "evidence colours") +
                                              " need a .ply or .obj file name (STL and OFF store no vertex colours)");
  return fmt;
}

Mesh pipeline_detail::colored_by_evidence(ExtractResult&& ex) {
  Mesh m = std::move(ex.mesh);
  if (!ex.vertex_evidence.empty()) {
    m.colors.resize(ex.vertex_evidence.size());
    for (std::size_t v = 0; v < m.colors.size(); ++v) m.colors[v] = evidence_color(ex.vertex_evidence[v]);
  }
  return m;
}

FinishReport finish_volume(const TsdfVolume& volume, const FinishOptions& opt) {
  FinishReport rep;
  const MeshFormat fmt = output_mesh_format(opt.output, opt.extraction, bool(opt.color));
  auto t0 = Clock::now();
  // STL stores facet normals computed from the triangles, never vertex normals: don't compute
  // (and transform) per-vertex normals that the file would drop.
  ExtractParams xp = opt.extraction;
  if (fmt == MeshFormat::stl) xp.compute_normals = false;
  if (opt.progress) opt.progress("extract", 0.0);
  ExtractResult ex = extract_surface(volume, xp, opt.device);
  rep.extract_s = seconds_since(t0);
  if (opt.progress) opt.progress("extract", 1.0);
  rep.extraction = ex.stats;
  rep.device = to_string(extraction_device(opt.device));

  if (opt.release_volume) opt.release_volume();  // `volume` is not read after this

  Mesh mesh = pipeline_detail::colored_by_evidence(std::move(ex));
  if (opt.color) {
    auto tc = Clock::now();
    rep.color = opt.color(mesh, opt.T_world_volume);
    rep.color_s = seconds_since(tc);
  }
  if (opt.progress) opt.progress("write", 0.0);
  auto t1 = Clock::now();
  const Mesh out =
      pipeline_detail::to_output_frame(std::move(mesh), opt.world_frame, opt.T_world_volume, opt.up_in_volume);
  if (opt.verify)
    pipeline_detail::write_verified_mesh(opt.output, out, fmt);
  else
    write_mesh(opt.output, out, fmt);
  rep.write_s = seconds_since(t1);
  if (opt.progress) opt.progress("write", 1.0);
  rep.vertices = out.positions.size();
  rep.triangles = out.triangles.size();
  return rep;
}

FinishReport remesh(const RemeshOptions& opt) {
  (void)output_mesh_format(opt.finish.output, opt.finish.extraction, bool(opt.finish.color));
  TsdfVolume vol = load_volume(opt.volume, opt.limits);
  FinishOptions fo = opt.finish;
  fo.release_volume = [&vol, release = opt.finish.release_volume] {
    vol = TsdfVolume();
    if (release) release();
  };
  return finish_volume(vol, fo);
}

}  // namespace scanforge
