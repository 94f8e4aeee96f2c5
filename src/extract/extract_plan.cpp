// Backend-independent parts of an extraction: see extract_plan.hpp and marching_cubes.cpp.
#include "extract/extract_plan.hpp"

#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "extract/components.hpp"
#include "scanforge/error.hpp"

namespace scanforge::extract_detail {

using mc::kCB;
using mc::kG;
using mc::kGS;

mc::BlockFrame ExtractPlan::frame(std::size_t rank, const float* val, const std::uint8_t* unobs, bool normals) const {
  mc::BlockFrame f{};
  f.val = val;
  f.unobs = unobs;
  for (int a = 0; a < 3; ++a) {
    f.b0[a] = coords[3 * rank + a] * kCB;
    f.n[a] = n[a];
  }
  f.origin[0] = geom->origin_m.x;
  f.origin[1] = geom->origin_m.y;
  f.origin[2] = geom->origin_m.z;
  f.h = geom->voxel_size_m;
  f.normals = normals;
  return f;
}

void ExtractPlan::cell_extent(std::size_t rank, int ncell[3]) const {
  for (int a = 0; a < 3; ++a) ncell[a] = std::min(kCB, n[a] + 1 - coords[3 * rank + a] * kCB);
}

ExtractPlan plan_extraction(const TsdfVolume& volume, const ExtractParams& params) {
  const VolumeGeometry& g = volume.geometry();
  if (g.nx <= 0 || g.ny <= 0 || g.nz <= 0 || volume.size() != g.voxel_count())
    throw Error(ErrorKind::invalid_input,
                "extract: the volume is empty or its voxel array does not match its geometry");
  if (!(g.voxel_size_m > 0) || !std::isfinite(g.voxel_size_m) || !std::isfinite(g.origin_m.x) ||
      !std::isfinite(g.origin_m.y) || !std::isfinite(g.origin_m.z))
    throw Error(ErrorKind::invalid_input, "extract: the volume's origin or voxel size is not a finite number");
  if (std::isnan(params.min_weight))
    throw Error(ErrorKind::invalid_input, "extract: min_weight is not a number");
  if (std::isnan(params.min_component_fraction))
    throw Error(ErrorKind::invalid_input, "extract: min_component_fraction is not a number");

  ExtractPlan plan;
  plan.geom = &g;
  plan.tables = &mc::tables();
  plan.field = std::make_unique<FilledField>(volume, params.min_weight);
  const FilledField& field = *plan.field;
  if (!field.any_inside())
    throw Error(ErrorKind::no_surface,
                "no surface found: every voxel is outside (observed tsdf >= 0, unobserved space "
                "voted outside); check that frames were integrated into this volume and min_weight");
  if (!field.any_outside())
    throw Error(ErrorKind::no_surface,
                "no surface found: every voxel is inside (observed tsdf < 0, unobserved space "
                "voted inside); the volume box may lie within the object");

  // Active cell blocks: the voxel blocks under their corners (and the padding) hold both signs.
  const int n[3] = {g.nx, g.ny, g.nz};
  int* ncb = plan.ncb;
  for (int a = 0; a < 3; ++a) {
    plan.n[a] = n[a];
    ncb[a] = (n[a] + 1 + kCB - 1) / kCB;
  }
  plan.active_rank.assign(std::size_t(ncb[0]) * ncb[1] * ncb[2], -1);
  std::vector<int> lo[3], hi[3];
  std::vector<char> pad[3];
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < ncb[a]; ++b) {
      const int r0 = kCB * b - 1, r1 = kCB * b + kCB - 1;  // voxel range of the corners
      pad[a].push_back(r0 < 0 || r1 > n[a] - 1);
      lo[a].push_back(std::max(0, r0) / kBlockSide);
      hi[a].push_back(std::min(n[a] - 1, r1) / kBlockSide);
    }
  }
  std::int32_t count = 0;
  for (int bz = 0; bz < ncb[2]; ++bz)
    for (int by = 0; by < ncb[1]; ++by)
      for (int bx = 0; bx < ncb[0]; ++bx) {
        bool in = false, outv = pad[0][bx] || pad[1][by] || pad[2][bz];
        for (int k = lo[2][bz]; k <= hi[2][bz]; ++k)
          for (int j = lo[1][by]; j <= hi[1][by]; ++j)
            for (int i = lo[0][bx]; i <= hi[0][bx]; ++i) {
              const VoxelBlock& B = field.block(i, j, k);
              in = in || B.has_inside;
              outv = outv || B.has_outside;
            }
        if (!(in && outv)) continue;
        plan.active_rank[std::size_t(bx) + std::size_t(ncb[0]) * (by + std::size_t(ncb[1]) * bz)] = count++;
        plan.coords.insert(plan.coords.end(), {bx, by, bz});
        std::size_t cells = 1;
        for (int a = 0; a < 3; ++a) cells *= std::size_t(std::min(kCB, n[a] + 1 - (a == 0 ? bx : a == 1 ? by : bz) * kCB));
        plan.cells_visited += cells;
      }
  return plan;
}

void gather_block_samples(const ExtractPlan& plan, std::size_t rank, bool gradient_layer, float* val,
                          std::uint8_t* unobs) {
  const int b0[3] = {plan.coords[3 * rank] * kCB, plan.coords[3 * rank + 1] * kCB, plan.coords[3 * rank + 2] * kCB};
  if (gradient_layer) {
    plan.field->gather_box(b0[0] - 2, b0[1] - 2, b0[2] - 2, kG, kG, kG, val, unobs);
  } else {
    const int o = 1 + kG + kG * kG;
    plan.field->gather_box(b0[0] - 1, b0[1] - 1, b0[2] - 1, kCB + 1, kCB + 1, kCB + 1, val + o, unobs + o, kG,
                           kG * kG);
  }
}

void prefetch_block_samples(const ExtractPlan& plan, std::size_t rank, bool gradient_layer) {
  const int d = gradient_layer ? 2 : 1, s = gradient_layer ? kG : kCB + 1;
  plan.field->prefetch_box(plan.coords[3 * rank] * kCB - d, plan.coords[3 * rank + 1] * kCB - d,
                           plan.coords[3 * rank + 2] * kCB - d, s, s, s);
}

void gather_samples(const ExtractPlan& plan, std::size_t begin, std::size_t end, bool gradient_layer, float* val,
                    std::uint8_t* unobs) {
  tbb::parallel_for(tbb::blocked_range<std::size_t>(begin, end, 4), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i != r.end(); ++i)
      gather_block_samples(plan, i, gradient_layer, val + (i - begin) * kGS, unobs + (i - begin) * kGS);
  });
}

ExtractResult finish_extraction(const ExtractPlan& plan, RawSurface&& raw, const ExtractParams& params) {
  ExtractResult result;
  result.mesh = std::move(raw.mesh);
  Mesh& mesh = result.mesh;
  std::vector<std::uint8_t>& vflags = raw.flags;
  ExtractStats stats;
  stats.cells_visited = plan.cells_visited;
  stats.ambiguous_faces = raw.ambiguous_faces;

  // Normals where the field's gradient vanished: area-weighted triangle normals.
  if (params.compute_normals) {
    bool any = false;
    for (std::uint8_t f : vflags) any = any || (f & mc::kFlagNoGradient);
    if (any) {
      std::vector<Vec3d> acc(mesh.positions.size());
      for (const auto& t : mesh.triangles) {
        const Vec3d a = to_d(mesh.positions[t[0]]), b = to_d(mesh.positions[t[1]]), c = to_d(mesh.positions[t[2]]);
        const Vec3d nrm = cross(b - a, c - a);  // twice the area, outward
        for (std::uint32_t v : t)
          if (vflags[v] & mc::kFlagNoGradient) acc[v] = acc[v] + nrm;
      }
      for (std::size_t v = 0; v < acc.size(); ++v) {
        if (!(vflags[v] & mc::kFlagNoGradient)) continue;
        const double len = norm(acc[v]);
        mesh.normals[v] = len > 0 ? to_f(acc[v] * (1.0 / len)) : Vec3f{0, 0, 1};
      }
    }
  }
  // Cleanup and statistics.
  const CleanupCounts cc = drop_small_components(mesh, vflags, params);
  stats.components_kept = cc.kept;
  stats.components_dropped = cc.dropped;
  stats.triangles_dropped = cc.triangles_dropped;
  stats.vertices = mesh.positions.size();
  stats.triangles = mesh.triangles.size();
  // Areas summed per fixed run of triangles in parallel, then the runs' sums in order: the
  // same figures for any number of threads.
  struct Areas {
    double total = 0, unobserved = 0, inferred = 0, box = 0, base = 0;
  };
  constexpr std::size_t kRun = 16384;
  std::vector<Areas> runs((mesh.triangles.size() + kRun - 1) / kRun);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, runs.size(), 1), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t k = r.begin(); k != r.end(); ++k) {
      Areas s;
      for (std::size_t i = k * kRun; i < std::min(mesh.triangles.size(), (k + 1) * kRun); ++i) {
        const auto& t = mesh.triangles[i];
        const Vec3d a = to_d(mesh.positions[t[0]]), b = to_d(mesh.positions[t[1]]), c = to_d(mesh.positions[t[2]]);
        const double area = 0.5 * norm(cross(b - a, c - a));
        s.total += area;
        const std::uint8_t f0 = vflags[t[0]], f1 = vflags[t[1]], f2 = vflags[t[2]];
        const std::uint8_t any = f0 | f1 | f2;
        if (any & mc::kFlagUnobserved)
          s.unobserved += area;
        else if ((any & mc::kFlagUnmeasured) && !(any & mc::kFlagBoxMask))
          s.inferred += area;
        const int box0 = (f0 & mc::kFlagBoxMask) >> mc::kFlagBoxShift;
        if (box0 != 0 && box0 == ((f1 & mc::kFlagBoxMask) >> mc::kFlagBoxShift) &&
            box0 == ((f2 & mc::kFlagBoxMask) >> mc::kFlagBoxShift)) {
          s.box += area;
          if (box0 - 1 == params.support_face) s.base += area;
        }
      }
      runs[k] = s;
    }
  });
  for (const Areas& s : runs) {
    stats.area_m2 += s.total;
    stats.area_closed_unobserved_m2 += s.unobserved;
    stats.area_inferred_m2 += s.inferred;
    stats.area_closed_box_m2 += s.box;
    stats.area_base_m2 += s.base;
  }
  result.stats = stats;
  if (params.vertex_evidence) {
    // From the same flags as the areas above: on a padding edge = the box, an edge with an
    // unobserved end = the policy's closure, an edge with a clamped end = not placed by a depth
    // (mc::kFlagUnmeasured), anything else = measured.
    result.vertex_evidence.resize(vflags.size());
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, vflags.size(), 65536),
                      [&](const tbb::blocked_range<std::size_t>& r) {
      for (std::size_t v = r.begin(); v != r.end(); ++v)
        result.vertex_evidence[v] = (vflags[v] & mc::kFlagBoxMask)      ? VertexEvidence::box
                                    : (vflags[v] & mc::kFlagUnobserved) ? VertexEvidence::unobserved
                                    : (vflags[v] & mc::kFlagUnmeasured) ? VertexEvidence::inferred
                                                                        : VertexEvidence::measured;
    });
  }
  return result;
}

}  // namespace scanforge::extract_detail

namespace scanforge {

std::array<std::uint8_t, 3> evidence_color(VertexEvidence e) {
  switch (e) {
    case VertexEvidence::unobserved: return {235, 120, 30};
    case VertexEvidence::box: return {60, 120, 220};
    case VertexEvidence::inferred: return {240, 200, 40};
    case VertexEvidence::measured: break;
  }
  return {190, 190, 190};
}

}  // namespace scanforge
