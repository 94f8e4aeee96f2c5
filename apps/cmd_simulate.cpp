// scanforge simulate MESH -o CAPTURE_DIR: renders a simulated LiDAR orbit of a mesh.
#include <memory>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "apps/cli_limits.hpp"
#include "apps/commands.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/simulate.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string mesh, out, profile = "measured";
  SimulateOptions o;
  std::vector<double> pitch;
  std::vector<std::string> noise_params;
  double duration_s = 0;
  bool no_table = false, quiet = false;
  std::string color_size;
  LimitCliOptions limits;
};

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand("simulate", "Render a simulated iPhone LiDAR orbit of a mesh into a Stray Scanner folder");
  sub->add_option("MESH", a->mesh, "Mesh to scan (OBJ, OFF, PLY or STL)")->required();
  sub->add_option("-o,--output", a->out, "Capture folder to create (must not exist or be empty)")->required();
  sub->add_option("--size", a->o.size_m, "Largest dimension of the placed object, metres")->capture_default_str();
  sub->add_option("--frames", a->o.frames, "Frames (10 Hz) over one orbit")->capture_default_str();
  sub->add_option("--seed", a->o.seed, "Random seed (deterministic output for a seed)")->capture_default_str();
  sub->add_option("--radius", a->o.orbit_radius_m,
                  "Camera-to-object distance in metres, kept at every height (0 = from the size, and at least 25 cm "
                  "from the object's box on every turn)")
      ->capture_default_str();
  sub->add_option("--noise", a->o.noise_scale, "Depth noise scale (0 = exact depth)")->capture_default_str();
  sub->add_option("--noise-profile", a->profile,
                  "Sensor model: measured (fitted to real iPhone captures, docs/NOISE_MODEL.md) or plain")
      ->capture_default_str();
  sub->add_option("--pose-noise", a->o.pose_noise_scale,
                  "Pose error of the written trajectory: 0 = exact, 1 = measured ARKit drift and jitter")
      ->capture_default_str();
  sub->add_option("--pitch", a->pitch,
                  "Viewing angles below horizontal in degrees, one full turn each (e.g. --pitch 20,45); "
                  "default one turn at 27")
      ->delimiter(',');
  sub->add_option("--noise-param", a->noise_params,
                  "Override one parameter of the measured model, NAME=VALUE (repeatable; for ablations)");
  sub->add_option("--duration", a->duration_s, "Capture length in seconds (sets --frames at 10 Hz)");
  sub->add_option("--speed-wobble", a->o.speed_wobble, "Relative swing of the walking speed (0-0.9)")
      ->capture_default_str();
  sub->add_option("--arc", a->o.arc_deg,
                  "How far round the object each turn goes, degrees (below 360: a one-sided scan, e.g. an "
                  "object against a wall; several turns sweep back and forth)")
      ->capture_default_str();
  sub->add_flag("--color,--colour", a->o.color,
                "Also write a colour image per frame (rgb/NNNNNN.png): surfaces painted with a known colour "
                "gradient across the object's box (red along x, green along y, blue along z)");
  sub->add_option("--color-size", a->color_size, "Colour image size WxH (default twice the depth size)");
  sub->add_flag("--no-table", a->no_table, "No table under the object");
  sub->add_flag("-q,--quiet", a->quiet, "No summary");
  a->limits.add_to(sub, false, true);
  add_command(sub, [a]() -> int {
    if (a->o.frames < 1) throw Error(ErrorKind::invalid_input, "--frames must be at least 1");
    if (!(a->o.size_m > 0)) throw Error(ErrorKind::invalid_input, "--size must be a positive number of metres");
    a->o.table = !a->no_table;
    if (a->profile == "measured") a->o.noise_profile = NoiseProfile::measured;
    else if (a->profile == "plain") a->o.noise_profile = NoiseProfile::plain;
    else throw Error(ErrorKind::invalid_input, "--noise-profile must be measured or plain");
    a->o.pitch_deg = a->pitch;
    for (const std::string& kv : a->noise_params) {
      const auto eq = kv.find('=');
      double v = 0;
      try {
        if (eq == std::string::npos) throw std::invalid_argument("no =");
        std::size_t used = 0;
        v = std::stod(kv.substr(eq + 1), &used);
        if (used != kv.size() - eq - 1) throw std::invalid_argument("trailing");
      } catch (const std::exception&) {
        throw Error(ErrorKind::invalid_input, "--noise-param '" + kv + "': give NAME=NUMBER");
      }
      a->o.noise_overrides.emplace_back(kv.substr(0, eq), v);
    }
    if (a->duration_s != 0) {
      if (!(a->duration_s >= 0.1) || !(a->duration_s <= 10000))
        throw Error(ErrorKind::invalid_input, "--duration must be 0.1-10000 seconds");
      a->o.frames = int(std::lround(a->duration_s * 10));
    }
    if (!a->color_size.empty()) {
      int w = 0, h = 0;
      char tail = 0;
      if (std::sscanf(a->color_size.c_str(), "%dx%d%c", &w, &h, &tail) != 2)
        throw Error(ErrorKind::invalid_input, "--color-size '" + a->color_size + "': give WIDTHxHEIGHT, e.g. 512x384");
      a->o.color_width = w;
      a->o.color_height = h;
      a->o.color = true;
    }
    Limits limits = default_limits();
    a->limits.apply(limits);
    Mesh m = read_mesh(a->mesh, limits);
    SimulateReport r = simulate_capture(m, a->out, a->o);
    if (!a->quiet) {
      const Box3d& b = r.object_box_world;
      std::printf("simulated   %d frames of %s -> %s\n", r.frames_written, a->mesh.c_str(), a->out.c_str());
      std::printf("object box  %.4f,%.4f,%.4f,%.4f,%.4f,%.4f (world metres, +Y up)\n", b.min.x, b.min.y, b.min.z,
                  b.max.x, b.max.y, b.max.z);
      if (a->o.table) std::printf("table top   y = %.4f m\n", r.table_height_m);
      const Box3d& v = r.suggested_box;
      std::printf("volume box  --box=%.4f,%.4f,%.4f,%.4f,%.4f,%.4f (for reconstruct and scan)\n", v.min.x, v.min.y,
                  v.min.z, v.max.x, v.max.y, v.max.z);
      std::printf("known answers in %s/scanforge_sim.json (ground truth mesh: ground_truth.ply)\n", a->out.c_str());
    }
    return 0;
  });
}

const CommandRegistrar reg(20, register_fn);
}  // namespace
}  // namespace scanforge::cli
