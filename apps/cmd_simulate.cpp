// scanforge simulate MESH -o CAPTURE_DIR: renders a simulated LiDAR orbit of a mesh.
#include <cstdio>

#include "apps/commands.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/simulate.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string mesh, out;
  SimulateOptions o;
  bool no_table = false, quiet = false;
};

void register_fn(CLI::App& app) {
  auto* a = new Args();
  CLI::App* sub = app.add_subcommand("simulate", "Render a simulated iPhone LiDAR orbit of a mesh into a Stray Scanner folder");
  sub->add_option("MESH", a->mesh, "Mesh to scan (OBJ, OFF, PLY or STL)")->required();
  sub->add_option("-o,--output", a->out, "Capture folder to create (must not exist or be empty)")->required();
  sub->add_option("--size", a->o.size_m, "Largest dimension of the placed object, metres")->capture_default_str();
  sub->add_option("--frames", a->o.frames, "Frames (10 Hz) over one orbit")->capture_default_str();
  sub->add_option("--seed", a->o.seed, "Random seed (deterministic output for a seed)")->capture_default_str();
  sub->add_option("--radius", a->o.orbit_radius_m, "Orbit radius in metres (0 = from the size)")->capture_default_str();
  sub->add_option("--noise", a->o.noise_scale, "Depth noise scale (0 = exact depth)")->capture_default_str();
  sub->add_flag("--no-table", a->no_table, "No table under the object");
  sub->add_flag("-q,--quiet", a->quiet, "No summary");
  add_command(sub, [a]() -> int {
    if (a->o.frames < 1) throw Error(ErrorKind::invalid_input, "--frames must be at least 1");
    if (!(a->o.size_m > 0)) throw Error(ErrorKind::invalid_input, "--size must be a positive number of metres");
    a->o.table = !a->no_table;
    Mesh m = read_mesh(a->mesh);
    SimulateReport r = simulate_capture(m, a->out, a->o);
    if (!a->quiet) {
      const Box3d& b = r.object_box_world;
      std::printf("simulated   %d frames of %s -> %s\n", r.frames_written, a->mesh.c_str(), a->out.c_str());
      std::printf("object box  %.4f,%.4f,%.4f,%.4f,%.4f,%.4f (world metres, +Y up)\n", b.min.x, b.min.y, b.min.z,
                  b.max.x, b.max.y, b.max.z);
      if (a->o.table) std::printf("table top   y = %.4f m\n", r.table_height_m);
      std::printf("known answers in %s/scanforge_sim.json (ground truth mesh: ground_truth.ply)\n", a->out.c_str());
    }
    return 0;
  });
}

const CommandRegistrar reg(20, register_fn);
}  // namespace
}  // namespace scanforge::cli
