// The reconstruction pipeline: capture -> volume box -> integration -> finish (extraction,
// printer frame, verified atomic write). Streaming: frames are read one at a time, twice when
// the box comes from the observed points (a bounds pass, then the integration pass).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "color/color_report.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"
#include "pipeline/verified_write.hpp"
#include "refine/refine.hpp"

namespace scanforge {
namespace {

using Clock = std::chrono::steady_clock;
double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// Robust bounds of the observed points: per-axis 0.5% / 99.5% quantiles of a deterministic
/// subsample, so a few flying pixels do not blow up the volume.
Box3d observed_bounds(CaptureSource& src, const IntegrationParams& ip, const ProgressFn& progress,
                      Vec3d* up_sum) {
  std::vector<float> pts[3];
  const std::size_t cap = 3'000'000;
  int stride = 4;
  Frame f;
  std::size_t n = 0, total = std::max<std::size_t>(1, src.info().frames_usable);
  while (src.next(f)) {
    const Rigid3d& T = f.T_world_camera;
    for (int v = stride / 2; v < f.height; v += stride)
      for (int u = stride / 2; u < f.width; u += stride) {
        float d = f.depth_m[std::size_t(v) * f.width + u];
        if (!(d >= ip.min_depth_m) || !(d <= ip.max_depth_m)) continue;
        if (!f.confidence.empty() && ip.weight_low <= 0 && f.confidence[std::size_t(v) * f.width + u] == 0) continue;
        Vec3d pc{(u - f.K.cx) / f.K.fx * d, (v - f.K.cy) / f.K.fy * d, d};
        Vec3d pw = T * pc;
        for (int a = 0; a < 3; ++a) pts[a].push_back(float(pw[a]));
      }
    if (up_sum) *up_sum = *up_sum + T.R * Vec3d{0, -1, 0};
    if (pts[0].size() > cap) {  // decimate deterministically
      for (auto& p : pts) {
        std::size_t w = 0;
        for (std::size_t i = 0; i < p.size(); i += 2) p[w++] = p[i];
        p.resize(w);
      }
      stride *= 2;
    }
    ++n;
    if (progress) progress("bounds", double(n) / double(total));
  }
  src.rewind();
  if (pts[0].empty())
    throw Error(ErrorKind::invalid_input,
                src.info().root.string() + ": no valid depth in any frame within the depth range [" +
                    std::to_string(ip.min_depth_m) + ", " + std::to_string(ip.max_depth_m) + "] m");
  Box3d b;
  for (int a = 0; a < 3; ++a) {
    auto& p = pts[a];
    std::size_t lo = std::size_t(double(p.size() - 1) * 0.005), hi = std::size_t(double(p.size() - 1) * 0.995);
    std::nth_element(p.begin(), p.begin() + lo, p.end());
    double vlo = p[lo];
    std::nth_element(p.begin(), p.begin() + hi, p.end());
    double vhi = p[hi];
    b.min[a] = vlo;
    b.max[a] = vhi;
  }
  return b;
}

Vec3d up_from_sum(Vec3d s) {
  double n = norm(s);
  return n > 1e-9 ? s * (1.0 / n) : Vec3d{0, 1, 0};
}

/// Volume face (0:-x ... 5:+z) whose outward normal points most nearly down.
int support_face_for_up(const Vec3d& up) {
  int axis = 0;
  for (int a = 1; a < 3; ++a)
    if (std::fabs(up[a]) > std::fabs(up[axis])) axis = a;
  return axis * 2 + (up[axis] > 0 ? 0 : 1);
}

}  // namespace

ReconstructReport reconstruct(const ReconstructOptions& opt, const ProgressFn& progress) {
  ReconstructReport rep;
  if (opt.output.empty()) throw Error(ErrorKind::invalid_input, "no output file given (-o OUTPUT)");
  // Fail early: an unknown extension, colours in STL, colour asked of a capture without any.
  (void)output_mesh_format(opt.output, opt.extraction, opt.color);
  if (!(opt.voxel_size_m > 0) || !std::isfinite(opt.voxel_size_m))
    throw Error(ErrorKind::invalid_input, "--voxel must be a positive number of metres");
  CaptureOptions co;
  co.limits = opt.limits;
  auto t0 = Clock::now();
  auto src = open_capture(opt.input, co);
  rep.capture = src->info();
  if (opt.color && rep.capture.frames_with_color == 0)
    throw Error(ErrorKind::invalid_input, "--color: " + no_color_images_message(rep.capture));
  for (auto& [reason, count] : rep.capture.skipped) {
    rep.frames_skipped[to_string(reason)] += count;
    rep.first_skipped[to_string(reason)] = rep.capture.first_skipped[reason];
  }

  IntegrationParams ip = opt.integration;
  ip.truncation_m = opt.truncation_m > 0 ? opt.truncation_m : 4.0 * opt.voxel_size_m;

  Vec3d up_sum{0, 0, 0};
  Box3d box;
  if (opt.box) {
    box = *opt.box;
  } else {
    box = observed_bounds(*src, ip, progress, &up_sum);
    const double margin = ip.truncation_m + 2 * opt.voxel_size_m;
    box.min = box.min - Vec3d{margin, margin, margin};
    box.max = box.max + Vec3d{margin, margin, margin};
  }
  rep.stage_seconds["bounds"] = seconds_since(t0);

  std::size_t max_bytes = opt.limits.max_volume_bytes ? opt.limits.max_volume_bytes : default_limits().max_volume_bytes;
  rep.volume = geometry_for_box(box, opt.voxel_size_m, max_bytes);
  rep.volume_bytes = rep.volume.bytes();

  auto t1 = Clock::now();
  auto integrator = make_integrator(rep.volume, ip, opt.device);
  rep.device = to_string(integrator->device());
  Frame f;
  const std::size_t total = std::max<std::size_t>(1, rep.capture.frames_usable);
  double integrate_only = 0;
  FrameRefineOptions refine = opt.refine;
  refine.reject_outliers = opt.reject_outliers.value_or(opt.box.has_value());
  rep.outlier_rejection = refine.reject_outliers;
  std::map<std::size_t, Rigid3d> fused_poses;  // with --refine-poses, for the colour pass
  if (refine.enabled()) {  // src/refine: frame-to-model alignment, outlier rejection, edge dropping
    integrator.reset();
    refine::FusionStats fs;
    integrator = refine::fuse_capture(
        *src, refine, ip, [&] { return make_integrator(rep.volume, ip, opt.device); },
        [&](const Frame& fr) {
          ++rep.frames_read;
          if (opt.box) up_sum = up_sum + fr.T_world_camera.R * Vec3d{0, -1, 0};
        },
        [&](int pass, int passes, double x) {
          if (progress) progress("integrate", (pass - 1 + x) / passes);
        },
        &fs);
    rep.frames_integrated = fs.frames_integrated;
    if (fs.frames_seeing_nothing) rep.frames_skipped["sees nothing of the volume"] += fs.frames_seeing_nothing;
    rep.refinement = {{"passes", fs.passes},
                      {"poses_refined", double(fs.poses_refined)},
                      {"mean_pose_correction_mm", fs.mean_correction_m * 1e3},
                      {"max_pose_correction_mm", fs.max_correction_m * 1e3},
                      {"mean_pose_correction_deg", fs.mean_correction_deg},
                      {"rejected_depth_share", fs.rejected_share},
                      {"edge_pixels_dropped", double(fs.edge_pixels_dropped)}};
    fused_poses = std::move(fs.fused_poses);
  }
  while (!refine.enabled() && src->next(f)) {
    ++rep.frames_read;
    if (opt.box) up_sum = up_sum + f.T_world_camera.R * Vec3d{0, -1, 0};  // else summed in the bounds pass
    auto ti = Clock::now();
    std::size_t updated = integrator->integrate(f);
    integrate_only += seconds_since(ti);
    if (updated == 0) {
      if (rep.frames_skipped["sees nothing of the volume"]++ == 0) rep.first_skipped["sees nothing of the volume"] = f.name;
    } else {
      ++rep.frames_integrated;
    }
    if (progress) progress("integrate", double(rep.frames_read) / double(total));
  }
  rep.stage_seconds["integrate"] = seconds_since(t1);
  // Kernel time is measured per frame in the single fusion pass; the two-pass fusion of src/refine
  // interleaves model sampling with integration, so it reports only the whole stage.
  if (!refine.enabled()) rep.stage_seconds["integrate_kernels"] = integrate_only;
  if (rep.frames_integrated == 0)
    throw Error(ErrorKind::invalid_input, opt.input.string() + ": no frame could be integrated: " +
                                              std::to_string(rep.frames_read) +
                                              " frames read, none sees the volume box");

  const TsdfVolume& vol = integrator->volume();
  if (!opt.save_volume.empty()) {
    auto ts = Clock::now();
    save_volume(opt.save_volume, vol);
    rep.stage_seconds["save_volume"] = seconds_since(ts);
  }

  FinishOptions fo;
  fo.output = opt.output;
  fo.extraction = opt.extraction;
  fo.device = opt.device;
  fo.world_frame = opt.world_frame;
  fo.up_in_volume = rep.capture.world_up ? *rep.capture.world_up : up_from_sum(up_sum);
  if (fo.extraction.support_face < 0) fo.extraction.support_face = support_face_for_up(fo.up_in_volume);
  // The integrator (and with it the volume, on the host or the GPU) is freed once the mesh is
  // extracted, before the mesh is transformed, checked and written.
  fo.release_volume = [&integrator] { integrator.reset(); };
  if (opt.color) {
    ColorOptions co = opt.color_options;
    co.limits = opt.limits;
    if (!(co.surface_tolerance_m > 0)) co.surface_tolerance_m = color_tolerance_for_voxel(opt.voxel_size_m);
    if (progress) co.progress = [&progress](double x) { progress("color", x); };
    co.poses = std::move(fused_poses);  // the colour images are registered with the poses the depths were fused with
    fo.color = [&src, co](Mesh& m, const Rigid3d& T) { return color_mesh_from_capture(m, T, *src, co); };
  }
  fo.progress = progress;
  FinishReport fr = finish_volume(vol, fo);
  rep.extraction = fr.extraction;
  rep.extract_device = fr.device;
  rep.vertices = fr.vertices;
  rep.triangles = fr.triangles;
  rep.stage_seconds["extract"] = fr.extract_s;
  if (opt.color) rep.stage_seconds["color"] = fr.color_s;
  rep.color = std::move(fr.color);
  rep.stage_seconds["write"] = fr.write_s;
  rep.output = opt.output;
  return rep;
}

std::string ReconstructReport::to_json() const {
  nlohmann::ordered_json j;
  j["input"] = capture.root.string();
  j["layout"] = capture.layout;
  j["output"] = output.string();
  j["device"] = device;
  j["extract_device"] = extract_device;
  j["frames"] = {{"listed", capture.frames_listed},
                 {"read", frames_read},
                 {"integrated", frames_integrated},
                 {"skipped", frames_skipped},
                 {"first_skipped", first_skipped}};
  j["volume"] = {{"origin_m", {volume.origin_m.x, volume.origin_m.y, volume.origin_m.z}},
                 {"voxel_size_m", volume.voxel_size_m},
                 {"dims", {volume.nx, volume.ny, volume.nz}},
                 {"voxels", volume.voxel_count()},
                 {"bytes", volume_bytes}};
  const ExtractStats& e = extraction;
  double share_unobs = e.area_m2 > 0 ? e.area_closed_unobserved_m2 / e.area_m2 : 0;
  double share_box = e.area_m2 > 0 ? e.area_closed_box_m2 / e.area_m2 : 0;
  double share_inferred = e.area_m2 > 0 ? e.area_inferred_m2 / e.area_m2 : 0;
  j["mesh"] = {{"vertices", vertices},
               {"triangles", triangles},
               {"area_m2", e.area_m2},
               {"components_kept", e.components_kept},
               {"components_dropped", e.components_dropped},
               {"triangles_dropped", e.triangles_dropped},
               {"ambiguous_faces", e.ambiguous_faces}};
  j["closure"] = {{"closed_against_unobserved_m2", e.area_closed_unobserved_m2},
                  {"closed_against_unobserved_share", share_unobs},
                  {"inferred_m2", e.area_inferred_m2},
                  {"inferred_share", share_inferred},
                  {"closed_against_box_m2", e.area_closed_box_m2},
                  {"closed_against_box_share", share_box},
                  {"flat_base_m2", e.area_base_m2}};
  if (color) j["color"] = color_detail::color_stats_json(*color);
  j["outlier_rejection"] = outlier_rejection;
  if (!refinement.empty()) j["refinement"] = refinement;
  j["stage_seconds"] = stage_seconds;
  return j.dump(2);
}

}  // namespace scanforge
