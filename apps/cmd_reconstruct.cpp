// scanforge reconstruct INPUT -o OUTPUT: the whole pipeline on a recorded capture.
#include <memory>
#include <cmath>
#include <cstdio>

#include "apps/cli_limits.hpp"
#include "apps/cli_util.hpp"
#include "apps/commands.hpp"
#include "apps/progress.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"
#include "scanforge/pipeline.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string input, output, box, report, save_volume, weights, max_memory;
  double voxel = 0.002, trunc = 0, max_depth = 5.0, min_depth = 0.1;
  IntegrationParams integ;  // defaults of the integration levers below
  bool world_frame = false, quiet = false, color = false;
  FrameRefineOptions refine;
  CLI::Option* reject_flag = nullptr;
  ExtractCliOptions ex;
  LimitCliOptions limits;
};

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand("reconstruct", "Fuse a recorded depth capture into a watertight mesh");
  sub->footer(
      "Outputs (-o, --report, --save-volume's .npy and .json) are written as one unit: each goes to a hidden\n"
      "temporary beside it and all are renamed into place together when the run succeeds. A failed or\n"
      "interrupted (SIGINT, SIGTERM) run replaces none of them and leaves existing files untouched.");
  sub->add_option("INPUT", a->input, "Capture folder (Stray Scanner, Record3D EXR export, 7-Scenes/3DMatch)")
      ->required();
  sub->add_option("-o,--output", a->output, "Output mesh: .stl (mm, printer frame), .obj or .ply")->required();
  sub->add_option("--voxel", a->voxel, "Voxel size in metres")->capture_default_str();
  sub->add_option("--trunc", a->trunc, "Truncation distance mu in metres (default 4 voxels)");
  sub->add_option("--box", a->box, "Volume box xmin,ymin,zmin,xmax,ymax,zmax in world metres (default: observed bounds)");
  sub->add_option("--max-depth", a->max_depth, "Ignore depths beyond this (metres)")->capture_default_str();
  sub->add_option("--min-depth", a->min_depth, "Ignore depths nearer than this (metres)")->capture_default_str();
  sub->add_option("--confidence-weights", a->weights, "Observation weights low,medium,high (default 0.2,0.6,1)");
  sub->add_option("--front", a->integ.front_trunc,
                  "Free-space band in front of the surface, in truncation distances: voxels that far in "
                  "front of a depth are updated as seen empty (0 = only the truncation band's blocks)")
      ->capture_default_str();
  sub->add_option("--behind", a->integ.behind_trunc,
                  "Occupied band behind the surface, in truncation distances: voxels that far behind a "
                  "depth take -1 at a reduced weight (0 = plain TSDF)")
      ->capture_default_str();
  sub->add_option("--behind-weight", a->integ.behind_weight, "Weight of that band relative to the pixel's")
      ->capture_default_str();
  sub->add_option("--behind-max-weight", a->integ.behind_max_weight,
                  "Weight the band may give a voxel: its votes still move the average, but raise the weight "
                  "at most to this, below the outlier rejection's confidence (weight 3), so that a gap seen from one "
                  "side cannot turn solid however many frames vote (0 = no limit)")
      ->capture_default_str();
  sub->add_flag("--behind-limit-free", a->integ.behind_limit_free,
                "Apply --behind-max-weight also to voxels whose average says free space");
  sub->add_option("--carve-frames", a->integ.carve_min_frames,
                  "Frames that must see a block entirely empty before it is carved as free space")
      ->capture_default_str();
  sub->add_option("--report", a->report, "Write the summary as JSON to this file");
  sub->add_option("--save-volume", a->save_volume, "Also save the TSDF volume (.npy + .json sidecar)");
  sub->add_option("--max-memory", a->max_memory, "Largest volume to allocate, e.g. 4G (default: half of RAM)");
  sub->add_flag("--refine-poses", a->refine.refine_poses,
                "Align each frame to the model (frame-to-model ICP) instead of trusting the capture's poses");
  a->reject_flag = sub->add_flag("--reject-outliers,!--no-reject-outliers", a->refine.reject_outliers,
                                 "Re-fuse, dropping depths that contradict the first pass's model (heavy-tailed "
                                 "noise; default: on with --box (object scans), off without");
  sub->add_option("--outlier-sigmas", a->refine.outlier_sigmas, "Rejection threshold in robust sigmas")
      ->capture_default_str();
  sub->add_flag("--reject-first-pass", a->refine.reject_in_first_pass,
                "Also reject in the first pass, against the model of the frames before (measured less accurate; "
                "the default until 2026-12-20)");
  sub->add_option("--drop-edges", a->refine.drop_edges_px,
                  "Drop pixels within N px of a depth discontinuity (flying pixels; 0 = keep)")
      ->capture_default_str();
  sub->add_flag("--world-frame", a->world_frame, "Write metres in the capture's world frame (no printer frame)");
  sub->add_flag("--color,--colour", a->color,
                "Colour the vertices from the capture's colour images (JPEG or PNG beside the depth maps; "
                "a .ply or .obj output)");
  sub->add_flag("-q,--quiet", a->quiet, "No progress output");
  a->ex.add_to(sub);
  a->limits.add_to(sub, true, false);
  add_command(sub, [a]() -> int {
    check_output_target(a->output, "-o");
    check_output_target(a->report, "--report");
    check_output_target(a->save_volume, "--save-volume");
    ReconstructOptions o;
    o.input = a->input;
    o.output = a->output;
    o.voxel_size_m = a->voxel;
    if (a->trunc < 0 || !std::isfinite(a->trunc)) throw Error(ErrorKind::invalid_input, "--trunc must be positive");
    o.truncation_m = a->trunc;
    if (!a->box.empty()) o.box = parse_box(a->box);
    if (!(a->max_depth > a->min_depth) || !(a->min_depth >= 0))
      throw Error(ErrorKind::invalid_input, "--max-depth must be greater than --min-depth (metres)");
    if (!(a->integ.behind_trunc >= 0) || !std::isfinite(a->integ.behind_trunc) || a->integ.behind_trunc > 100)
      throw Error(ErrorKind::invalid_input, "--behind must be 0-100 truncation distances");
    if (!(a->integ.behind_weight >= 0) || !std::isfinite(a->integ.behind_weight) || a->integ.behind_weight > 1)
      throw Error(ErrorKind::invalid_input, "--behind-weight must be 0-1");
    if (!(a->integ.behind_max_weight >= 0) || !std::isfinite(a->integ.behind_max_weight) ||
        a->integ.behind_max_weight > 1000)
      throw Error(ErrorKind::invalid_input, "--behind-max-weight must be 0-1000");
    o.integration.behind_max_weight = a->integ.behind_max_weight;
    o.integration.behind_limit_free = a->integ.behind_limit_free;
    if (a->integ.carve_min_frames < 1 || a->integ.carve_min_frames > 255)
      throw Error(ErrorKind::invalid_input, "--carve-frames must be 1-255");
    if (!(a->integ.front_trunc >= 0) || !std::isfinite(a->integ.front_trunc) || a->integ.front_trunc > 100)
      throw Error(ErrorKind::invalid_input, "--front must be 0-100 truncation distances");
    o.integration.front_trunc = a->integ.front_trunc;
    o.integration.behind_trunc = a->integ.behind_trunc;
    o.integration.behind_weight = a->integ.behind_weight;
    o.integration.carve_min_frames = a->integ.carve_min_frames;
    o.integration.max_depth_m = a->max_depth;
    o.integration.min_depth_m = a->min_depth;
    if (!a->weights.empty()) parse_weights(a->weights, o.integration);
    a->limits.apply(o.limits);
    if (!a->max_memory.empty()) o.limits.max_volume_bytes = parse_bytes(a->max_memory);
    a->ex.apply(o.extraction);
    o.device = parse_device(a->ex.device);
    set_cpu_threads(a->ex.threads);
    o.world_frame = a->world_frame;
    o.color = a->color;
    if (a->refine.drop_edges_px < 0 || a->refine.drop_edges_px > 16)
      throw Error(ErrorKind::invalid_input, "--drop-edges must be 0-16 pixels");
    if (!(a->refine.outlier_sigmas > 0)) throw Error(ErrorKind::invalid_input, "--outlier-sigmas must be positive");
    o.refine = a->refine;
    if (a->reject_flag->count() > 0) o.reject_outliers = a->refine.reject_outliers;
    o.save_volume = a->save_volume;
    Progress progress(a->quiet);
    // Every output of the run (the mesh, --save-volume's .npy and .json, --report) is one unit:
    // each is staged as a temporary and all are renamed into place together at the end, so a
    // failed or interrupted run replaces all of them or none and leaves existing files as they were.
    io::OutputTransaction outputs;
    ReconstructReport r = reconstruct(o, [&](const std::string& s, double f) { progress.update(s, f); });
    progress.done();
    if (!a->report.empty()) io::write_file_atomic(a->report, r.to_json() + "\n");
    outputs.commit();
    if (!a->quiet) print_summary(r);
    return 0;
  });
}

const CommandRegistrar reg(10, register_fn);
}  // namespace
}  // namespace scanforge::cli
