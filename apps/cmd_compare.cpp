// scanforge compare MESH REFERENCE: symmetric surface distance between two meshes.
#include <memory>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <vector>

#include "apps/cli_limits.hpp"
#include "apps/commands.hpp"
#include "scanforge/compare.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string mesh, reference, visible, clip_box, thresholds = "1,2,5", units = "m";
  std::size_t samples = 200000;
  std::uint64_t seed = 1;
  bool json = false;
  LimitCliOptions limits;
};

std::vector<double> parse_list(const std::string& text, const char* option) {
  std::vector<double> v;
  std::stringstream ss(text);
  for (std::string item; std::getline(ss, item, ',');) {
    try {
      std::size_t used = 0;
      const double d = std::stod(item, &used);
      if (used != item.size() || !std::isfinite(d)) throw std::invalid_argument("x");
      v.push_back(d);
    } catch (const std::exception&) {
      throw Error(ErrorKind::invalid_input, std::string(option) + ": '" + item + "' is not a number");
    }
  }
  return v;
}

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand(
      "compare", "Surface distance between a mesh and a reference: accuracy, completeness, Hausdorff");
  sub->add_option("MESH", a->mesh, "Mesh to judge, e.g. the output of reconstruct --world-frame")->required();
  sub->add_option("REFERENCE", a->reference, "Reference mesh in the same frame, e.g. CAPTURE/ground_truth.ply")
      ->required();
  sub->add_option("--samples", a->samples, "Area-weighted samples per surface")->capture_default_str();
  sub->add_option("--seed", a->seed, "Sampling seed (deterministic for a seed)")->capture_default_str();
  sub->add_option("--thresholds", a->thresholds, "Precision/completeness thresholds in mm, comma-separated")
      ->capture_default_str();
  sub->add_option("--clip-box", a->clip_box,
                  "Count only samples inside xmin,ymin,zmin,xmax,ymax,zmax (mesh units), on both surfaces");
  sub->add_option("--visible-reference", a->visible,
                  "The observable part of the reference (e.g. CAPTURE/ground_truth_visible.ply): adds "
                  "completeness over it");
  sub->add_option("--units", a->units, "Units of both meshes: m or mm")->capture_default_str();
  sub->add_flag("--json", a->json, "Print the report as JSON");
  a->limits.add_to(sub, false, true);
  add_command(sub, [a]() -> int {
    if (a->units != "m" && a->units != "mm")
      throw Error(ErrorKind::invalid_input, "--units must be m or mm");
    const double to_m = a->units == "mm" ? 1e-3 : 1.0;
    CompareOptions o;
    o.samples = a->samples;
    o.seed = a->seed;
    o.thresholds.clear();
    for (double t : parse_list(a->thresholds, "--thresholds")) {
      if (!(t > 0)) throw Error(ErrorKind::invalid_input, "--thresholds must be positive millimetres");
      o.thresholds.push_back(t * 1e-3);
    }
    if (o.thresholds.empty()) throw Error(ErrorKind::invalid_input, "--thresholds needs at least one value");
    if (!a->clip_box.empty()) {
      const auto v = parse_list(a->clip_box, "--clip-box");
      if (v.size() != 6)
        throw Error(ErrorKind::invalid_input, "--clip-box needs 6 numbers: xmin,ymin,zmin,xmax,ymax,zmax");
      Box3d b{{v[0] * to_m, v[1] * to_m, v[2] * to_m}, {v[3] * to_m, v[4] * to_m, v[5] * to_m}};
      if (!b.valid()) throw Error(ErrorKind::invalid_input, "--clip-box: each max must be greater than its min");
      o.clip_box = b;
    }
    auto load = [&](const std::string& path) {
      Limits limits = default_limits();
      a->limits.apply(limits);
      Mesh m = read_mesh(path, limits);
      if (to_m != 1.0) m = transformed(m, Rigid3d::identity(), to_m);
      return m;
    };
    const Mesh mesh = load(a->mesh), ref = load(a->reference);
    if (!a->visible.empty()) o.visible_reference = load(a->visible);
    const CompareReport r = compare_meshes(mesh, ref, o);
    if (a->json) {
      std::printf("%s\n", r.to_json().c_str());
      return 0;
    }
    auto row = [](const char* name, const DistanceStats& s) {
      std::printf("%-22s %8.3f %8.3f %8.3f %8.3f %8.3f %+8.3f %9zu\n", name, s.mean * 1e3, s.rms * 1e3, s.median * 1e3,
                  s.p95 * 1e3, s.max * 1e3, s.signed_mean * 1e3, s.samples);
    };
    std::printf("mesh       %s\nreference  %s\n", a->mesh.c_str(), a->reference.c_str());
    std::printf("%-22s %8s %8s %8s %8s %8s %8s %9s\n", "distances (mm)", "mean", "rms", "median", "p95", "max",
                "signed", "samples");
    row("mesh -> reference", r.mesh_to_reference);
    row("reference -> mesh", r.reference_to_mesh);
    if (r.visible_reference_to_mesh) row("visible ref -> mesh", *r.visible_reference_to_mesh);
    if (r.observed_mesh_to_reference) row("observed mesh -> ref", *r.observed_mesh_to_reference);
    std::printf("chamfer %.3f mm, hausdorff (sampled) %.3f mm\n", r.chamfer * 1e3, r.hausdorff * 1e3);
    for (std::size_t k = 0; k < r.thresholds.size(); ++k) {
      std::printf("at %g mm: precision %.2f%%, completeness %.2f%%", r.thresholds[k] * 1e3, 100 * r.precision[k],
                  100 * r.completeness[k]);
      if (!r.completeness_visible.empty()) std::printf(" (visible %.2f%%)", 100 * r.completeness_visible[k]);
      std::printf(", F %.2f%%\n", 100 * r.fscore[k]);
    }
    return 0;
  });
}

const CommandRegistrar reg(35, register_fn);
}  // namespace
}  // namespace scanforge::cli
