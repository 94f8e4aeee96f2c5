// scanforge mesh V.npy -o OUT: re-extracts a saved TSDF volume with other settings.
#include <memory>
#include <cstdio>

#include "apps/cli_limits.hpp"
#include "apps/cli_util.hpp"
#include "apps/commands.hpp"
#include "scanforge/error.hpp"
#include "scanforge/pipeline.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string volume, output, up = "y", max_memory;
  bool world_frame = false;
  ExtractCliOptions ex;
  LimitCliOptions limits;
};

Vec3d parse_up(const std::string& s) {
  if (s == "x" || s == "+x") return {1, 0, 0};
  if (s == "-x") return {-1, 0, 0};
  if (s == "y" || s == "+y") return {0, 1, 0};
  if (s == "-y") return {0, -1, 0};
  if (s == "z" || s == "+z") return {0, 0, 1};
  if (s == "-z") return {0, 0, -1};
  throw Error(ErrorKind::invalid_input, "--up must be one of x, -x, y, -y, z, -z");
}

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand("mesh", "Extract a mesh from a saved TSDF volume (.npy from --save-volume)");
  sub->add_option("VOLUME", a->volume, "Saved volume (.npy with its .json sidecar)")->required();
  sub->add_option("-o,--output", a->output, "Output mesh: .stl, .obj or .ply")->required();
  sub->add_option("--up", a->up, "World axis that points up, for the printer frame")->capture_default_str();
  sub->add_option("--max-memory", a->max_memory, "Largest volume to load, e.g. 4G");
  sub->add_flag("--world-frame", a->world_frame, "Write metres in the world frame (no printer frame)");
  a->ex.add_to(sub);
  a->limits.add_to(sub, true, false);  // the sidecar is JSON: --max-json-depth, --max-text-bytes
  add_command(sub, [a]() -> int {
    check_output_target(a->output, "-o");
    RemeshOptions o;
    o.volume = a->volume;
    o.finish.output = a->output;
    o.finish.world_frame = a->world_frame;
    o.finish.up_in_volume = parse_up(a->up);
    a->ex.apply(o.finish.extraction);
    o.finish.device = parse_device(a->ex.device);
    set_cpu_threads(a->ex.threads);
    a->limits.apply(o.limits);
    if (!a->max_memory.empty()) o.limits.max_volume_bytes = parse_bytes(a->max_memory);
    FinishReport r = remesh(o);
    const auto& e = r.extraction;
    std::printf("mesh        %zu triangles, %zu vertices, %zu component(s) kept, %zu dropped\n", r.triangles,
                r.vertices, e.components_kept, e.components_dropped);
    std::printf("seconds     extract %.3f write %.3f (%s)\nwritten     %s\n", r.extract_s, r.write_s, r.device.c_str(),
                a->output.c_str());
    return 0;
  });
}

const CommandRegistrar reg(40, register_fn);
}  // namespace
}  // namespace scanforge::cli
