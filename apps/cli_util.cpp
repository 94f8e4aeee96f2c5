#include "apps/cli_util.hpp"

#include <cmath>
#include <cstdio>
#include <sstream>

#include "scanforge/error.hpp"

namespace scanforge::cli {

Box3d parse_box(const std::string& text) {
  std::vector<double> v;
  std::stringstream ss(text);
  std::string item;
  while (std::getline(ss, item, ',')) {
    try {
      std::size_t used = 0;
      double d = std::stod(item, &used);
      if (used != item.size() || !std::isfinite(d)) throw std::invalid_argument("x");
      v.push_back(d);
    } catch (const std::exception&) {
      throw Error(ErrorKind::invalid_input, "--box: '" + item + "' is not a number (expected xmin,ymin,zmin,xmax,ymax,zmax in metres)");
    }
  }
  if (v.size() != 6) throw Error(ErrorKind::invalid_input, "--box needs 6 numbers: xmin,ymin,zmin,xmax,ymax,zmax (metres)");
  Box3d b{{v[0], v[1], v[2]}, {v[3], v[4], v[5]}};
  if (!b.valid()) throw Error(ErrorKind::invalid_input, "--box: each max must be greater than its min");
  return b;
}

std::size_t parse_bytes(const std::string& text) {
  std::size_t used = 0;
  double v = 0;
  try {
    v = std::stod(text, &used);
  } catch (const std::exception&) {
    throw Error(ErrorKind::invalid_input, "--max-memory: '" + text + "' is not a size (e.g. 4G, 512M)");
  }
  std::string unit = text.substr(used);
  for (auto& c : unit) c = char(std::toupper(static_cast<unsigned char>(c)));
  double mul = 1;
  if (unit == "" || unit == "B") mul = 1;
  else if (unit == "K" || unit == "KB" || unit == "KIB") mul = 1024.0;
  else if (unit == "M" || unit == "MB" || unit == "MIB") mul = 1024.0 * 1024;
  else if (unit == "G" || unit == "GB" || unit == "GIB") mul = 1024.0 * 1024 * 1024;
  else throw Error(ErrorKind::invalid_input, "--max-memory: unknown unit '" + unit + "' (use K, M or G)");
  if (!(v > 0) || !std::isfinite(v * mul)) throw Error(ErrorKind::invalid_input, "--max-memory must be positive");
  return std::size_t(v * mul);
}

void parse_weights(const std::string& text, IntegrationParams& p) {
  float w[3];
  if (std::sscanf(text.c_str(), "%f,%f,%f", &w[0], &w[1], &w[2]) != 3 || !(w[0] >= 0) || !(w[1] >= 0) || !(w[2] >= 0))
    throw Error(ErrorKind::invalid_input, "--confidence-weights needs three non-negative numbers low,medium,high");
  p.weight_low = w[0];
  p.weight_medium = w[1];
  p.weight_high = w[2];
}

void ExtractCliOptions::add_to(CLI::App* sub) {
  sub->add_option("--min-weight", min_weight, "Voxels with less weight are unobserved (closed by policy)")
      ->capture_default_str();
  sub->add_flag("--keep-all", keep_all, "Keep every connected component (no small-part cleanup)");
  sub->add_flag("--evidence-colors", evidence_colors,
                "Colour each vertex by what placed it: grey measured, yellow the assumed back of a part seen "
                "from one side, orange closed against unobserved space, blue cut by the box (.ply or .obj)");
  sub->add_option("--min-component", min_component,
                  "Drop components with fewer triangles than this fraction of the largest")
      ->capture_default_str();
  sub->add_option("--device", device, "Compute device: auto, cpu or cuda")->capture_default_str();
  sub->add_option("--threads", threads, "CPU threads (0 = all cores)")->capture_default_str();
}

void ExtractCliOptions::apply(ExtractParams& p) const {
  p.min_weight = min_weight;
  p.keep_all = keep_all;
  p.vertex_evidence = evidence_colors;
  if (!(min_component >= 0) || !(min_component <= 1))
    throw Error(ErrorKind::invalid_input, "--min-component must be a fraction between 0 and 1");
  p.min_component_fraction = min_component;
}

std::string human_bytes(double b) {
  char buf[64];
  if (b >= 1e9) std::snprintf(buf, sizeof buf, "%.2f GB", b / 1e9);
  else if (b >= 1e6) std::snprintf(buf, sizeof buf, "%.1f MB", b / 1e6);
  else std::snprintf(buf, sizeof buf, "%.1f kB", b / 1e3);
  return buf;
}

void print_summary(const ReconstructReport& r) {
  std::printf("capture     %s (%s)\n", r.capture.root.string().c_str(), r.capture.layout.c_str());
  std::printf("frames      %zu listed, %zu read, %zu integrated", r.capture.frames_listed, r.frames_read,
              r.frames_integrated);
  std::size_t skipped = 0;
  for (auto& [k, n] : r.frames_skipped) skipped += n;
  std::printf(", %zu skipped\n", skipped);
  for (auto& [k, n] : r.frames_skipped) {
    auto first = r.first_skipped.find(k);
    if (first != r.first_skipped.end() && !first->second.empty())
      std::printf("            - %zu: %s (first: frame %s)\n", n, k.c_str(), first->second.c_str());
    else
      std::printf("            - %zu: %s\n", n, k.c_str());
  }
  std::printf("volume      %d x %d x %d voxels of %.4g m = %s (%s)\n", r.volume.nx, r.volume.ny, r.volume.nz,
              r.volume.voxel_size_m, human_bytes(double(r.volume_bytes)).c_str(), r.device.c_str());
  const auto& e = r.extraction;
  std::printf("mesh        %zu triangles, %zu vertices, %zu component(s) kept, %zu dropped\n", r.triangles,
              r.vertices, e.components_kept, e.components_dropped);
  if (e.area_m2 > 0)
    std::printf("closure     %.1f%% of the surface closed against unobserved space, %.1f%% inferred (a back "
                "assumed, not measured), %.1f%% against the box (flat base %.4g m2)\n",
                100 * e.area_closed_unobserved_m2 / e.area_m2, 100 * e.area_inferred_m2 / e.area_m2,
                100 * e.area_closed_box_m2 / e.area_m2, e.area_base_m2);
  if (r.color)
    std::printf("colour      %.1f%% of the vertices from %zu of %zu colour images, %.1f%% from their neighbours%s\n",
                r.color->vertices ? 100.0 * double(r.color->vertices_seen) / double(r.color->vertices) : 0.0,
                r.color->frames_used, r.color->frames_with_color,
                r.color->vertices ? 100.0 * double(r.color->vertices_filled) / double(r.color->vertices) : 0.0,
                r.color->vertices_default ? (", " + std::to_string(r.color->vertices_default) +
                                             " in parts no image sees left grey").c_str()
                                          : "");
  std::printf("seconds    ");
  for (auto& [k, s] : r.stage_seconds) std::printf(" %s %.3f", k.c_str(), s);
  std::printf("\nwritten     %s\n", r.output.string().c_str());
}

}  // namespace scanforge::cli

namespace scanforge::cli {
void check_output_target(const std::string& path, const char* option) {
  if (path.empty()) return;
  namespace fs = std::filesystem;
  fs::path p(path);
  fs::path dir = p.parent_path().empty() ? fs::path(".") : p.parent_path();
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw Error(ErrorKind::io, std::string(option) + " " + path + ": folder " + dir.string() + " does not exist");
  if (fs::is_directory(p, ec))
    throw Error(ErrorKind::io, std::string(option) + " " + path + ": is a folder; give a file name");
}
}  // namespace scanforge::cli
