// simulate_capture: known-answer test input for the whole reconstruction chain. It writes a
// capture in exactly the layout and conventions of a real Stray Scanner capture (uint16 mm
// depth, 0/1/2 confidence, c2w poses in CV axes in a +Y-up ARKit world, K at the RGB size)
// together with the geometry it was rendered from, so a reconstruction can be scored against
// ground truth and every convention (pose direction, axes, intrinsics scaling, depth = z) is
// checked end to end by anything that reconstructs it.
//
// The folder appears complete or not at all: everything is written into a hidden temporary
// sibling folder, which is renamed onto the output path at the end (rename(2) also replaces an
// empty folder), and removed on any failure.
#include <fmt/format.h>
#include <fmt/ranges.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <optional>
#include <string>
#include <system_error>
#include <vector>

#include "image/image_io.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"
#include "scanforge/simulate.hpp"
#include "sim/measured_noise.hpp"
#include "sim/noise_model.hpp"
#include "sim/pose_noise.hpp"
#include "sim/scene.hpp"
#include "sim/trajectory.hpp"

namespace scanforge {
namespace fs = std::filesystem;
using sim::PinholeK;

namespace {

constexpr double kTableHeightM = 0.75;
constexpr double kRateHz = 10;

[[noreturn]] void bad_option(const std::string& what) {
  throw Error(ErrorKind::invalid_input, "simulate: " + what);
}

void validate(const SimulateOptions& o) {
  if (o.frames < 1) bad_option("frames is " + std::to_string(o.frames) + "; give at least 1");
  if (o.frames > 100000)
    bad_option("frames is " + std::to_string(o.frames) + "; at most 100000 (2.8 hours at 10 Hz)");
  if (!std::isfinite(o.size_m) || o.size_m < 0.001 || o.size_m > 2.0)
    bad_option(fmt::format("size {} m is outside 0.001-2 m; give the object's largest dimension in metres",
                           o.size_m));
  for (auto [name, v] : {std::pair{"width", o.width}, std::pair{"height", o.height}})
    if (v < 8 || v > 4096)
      bad_option(fmt::format("depth {} {} px is outside 8-4096 px (the iPhone's is 256x192)", name, v));
  if (!std::isfinite(o.orbit_radius_m) || o.orbit_radius_m < 0 || o.orbit_radius_m > 4.0)
    bad_option(fmt::format("orbit radius {} m is outside 0-4 m (0 = chosen from the size)", o.orbit_radius_m));
  if (!std::isfinite(o.noise_scale) || o.noise_scale < 0 || o.noise_scale > 100)
    bad_option(fmt::format("noise scale {} is outside 0-100 (1 = the default sensor model)", o.noise_scale));
  if (!std::isfinite(o.pose_noise_scale) || o.pose_noise_scale < 0 || o.pose_noise_scale > 100)
    bad_option(fmt::format("pose noise scale {} is outside 0-100 (0 = exact poses, 1 = measured ARKit error)",
                           o.pose_noise_scale));
  if (o.pitch_deg.size() > 12)
    bad_option(fmt::format("{} orbit heights; give at most 12 viewing angles", o.pitch_deg.size()));
  for (double p : o.pitch_deg)
    if (!std::isfinite(p) || p < 0 || p > 80)
      bad_option(fmt::format("viewing angle (pitch) {} degrees is outside 0-80 (degrees below horizontal)", p));
  if (!std::isfinite(o.speed_wobble) || o.speed_wobble < 0 || o.speed_wobble > 0.9)
    bad_option(fmt::format("speed wobble {} is outside 0-0.9", o.speed_wobble));
  if (o.color_width || o.color_height) {
    if (o.color_width < 8 || o.color_width > 8192 || o.color_height < 8 || o.color_height > 8192)
      bad_option(fmt::format("colour image size {}x{} px is outside 8-8192 px a side", o.color_width, o.color_height));
    if (std::abs(double(o.color_width) / o.width / (double(o.color_height) / o.height) - 1) > 0.02)
      bad_option(fmt::format("colour image size {}x{} has another aspect ratio than the depth maps ({}x{})",
                             o.color_width, o.color_height, o.width, o.height));
  }
  if (!(o.arc_deg > 0 && o.arc_deg <= 360))
    bad_option(fmt::format("arc {} degrees is outside 0-360 (how far round the object the camera goes)", o.arc_deg));
}

// The output path without a trailing separator ("out/" -> "out").
fs::path normalized_target(const fs::path& out_dir) {
  if (out_dir.empty()) bad_option("no output folder given");
  fs::path p = out_dir.lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  if (p.empty() || p.filename() == "." || p.filename() == "..")
    bad_option(out_dir.string() + ": give a new folder name for the capture");
  return p;
}

void check_target(const fs::path& target) {
  std::error_code ec;
  const auto st = fs::symlink_status(target, ec);
  if (!fs::exists(st)) return;
  if (!fs::is_directory(st))
    throw Error(ErrorKind::invalid_input,
                target.string() + ": exists and is not a folder; give a new folder for the capture");
  if (!fs::is_empty(target, ec) || ec)
    throw Error(ErrorKind::invalid_input,
                target.string() + ": folder is not empty; give a new or empty folder for the capture");
}

std::string odometry_csv(const std::vector<sim::CameraPose>& poses) {  // Stray's layout
  std::string s = "timestamp, frame, x, y, z, qx, qy, qz, qw\n";
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const auto& T = poses[i].T_world_camera;
    const auto q = sim::quaternion_xyzw(T.R);
    s += fmt::format("{:.9f}, {:06d}, {:.9f}, {:.9f}, {:.9f}, {:.9f}, {:.9f}, {:.9f}, {:.9f}\n",
                     poses[i].timestamp_s, i, T.t.x, T.t.y, T.t.z, q[0], q[1], q[2], q[3]);
  }
  return s;
}

std::string camera_matrix_csv(const PinholeK& K) {
  return fmt::format("{:.6f}, 0.0, {:.6f}\n0.0, {:.6f}, {:.6f}\n0.0, 0.0, 1.0\n", K.fx, K.cx, K.fy, K.cy);
}

/// Creates a hidden temporary folder beside `target` in `guard` (registered for the signal
/// handlers before it exists) and returns its path.
fs::path make_temp_sibling(const fs::path& target, std::optional<io::TemporaryFolder>& guard) {
  static std::atomic<unsigned> counter{0};
  fs::path parent = target.parent_path();
  if (parent.empty()) parent = ".";
  const auto now = std::uint64_t(std::chrono::steady_clock::now().time_since_epoch().count());
  for (int attempt = 0; attempt < 100; ++attempt) {
    guard.emplace(parent / fmt::format(".{}.tmp-{}-{}-{}", target.filename().string(), ::getpid(),
                                       now % 1000000, counter++));
    if (guard->created()) return guard->path();
    const int e = guard->error();
    guard.reset();
    if (e != EEXIST)
      throw Error(ErrorKind::io, target.string() + ": cannot create a temporary folder beside it: " +
                                     std::strerror(e));
  }
  throw Error(ErrorKind::io, target.string() + ": cannot create a temporary folder beside it");
}

// Creates the missing ancestors of `target`; returns them deepest first (for cleanup).
std::vector<fs::path> create_parents(const fs::path& target) {
  std::vector<fs::path> missing;
  std::error_code ec;
  for (fs::path p = target.parent_path(); !p.empty() && !fs::exists(p, ec); p = p.parent_path()) {
    missing.push_back(p);
    if (p == p.parent_path()) break;
  }
  for (auto it = missing.rbegin(); it != missing.rend(); ++it) {
    fs::create_directory(*it, ec);
    if (ec)
      throw Error(ErrorKind::io, target.string() + ": cannot create folder " + it->string() + ": " +
                                     ec.message());
  }
  return missing;
}

void fsync_folder(const fs::path& dir) {
  int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_DIRECTORY);
  if (fd >= 0) {
    ::fsync(fd);
    ::close(fd);
  }
}

}  // namespace

/// SimulateReport::suggested_box: the object's box with 2 cm margins, its bottom face 1 mm
/// above the table top when there is a table.
static Box3d suggested_box(const sim::Scene& scene, const SimulateOptions& o) {
  const Box3d b = scene.object_box_world;
  const double m = 0.02;
  return {{b.min.x - m, o.table ? b.min.y + 0.001 : b.min.y - m, b.min.z - m}, b.max + Vec3d{m, m, m}};
}

/// Known answers beside the capture (not part of the Stray layout, ignored by readers):
/// the placed object's box, the table height, and a volume box for `reconstruct --box` that
/// encloses the object with a margin and whose bottom face sits 1 mm above the table top, so
/// the reconstruction gets a flat base and none of the table.
/// "compare_clip_box" is the box `scanforge compare --clip-box` should count samples in: the
/// same, but starting 3 mm above the table, so that neither the reconstruction's flat base (the
/// cut at the box's bottom face) nor the ground truth's contact with the table is judged.
static std::string truth_json(const sim::Scene& scene, const SimulateOptions& o, double radius,
                              const std::vector<double>& pitches, std::size_t seen) {
  const Box3d b = scene.object_box_world, v = suggested_box(scene, o);
  Box3d clip = v;
  if (o.table) clip.min.y = b.min.y + 0.003;
  std::string pitch_list, overrides;
  for (std::size_t i = 0; i < o.noise_overrides.size(); ++i)
    overrides += fmt::format("{}\"{}\": {}", i ? ", " : "", o.noise_overrides[i].first, o.noise_overrides[i].second);
  for (std::size_t i = 0; i < pitches.size(); ++i) pitch_list += fmt::format("{}{:g}", i ? ", " : "", pitches[i]);
  return fmt::format(
      "{{\n  \"object_box_world\": [{:.6f}, {:.6f}, {:.6f}, {:.6f}, {:.6f}, {:.6f}],\n"
      "  \"table\": {},\n  \"table_height_m\": {:.6f},\n"
      "  \"suggested_box\": \"{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f}\",\n"
      "  \"compare_clip_box\": \"{:.4f},{:.4f},{:.4f},{:.4f},{:.4f},{:.4f}\",\n"
      "  \"size_m\": {:.6f},\n  \"frames\": {},\n  \"rate_hz\": {},\n  \"seed\": {},\n"
      "  \"noise_profile\": \"{}\",\n  \"noise_scale\": {},\n  \"pose_noise_scale\": {},\n"
      "  \"orbit_radius_m\": {:.4f},\n  \"pitch_deg\": [{}],\n  \"arc_deg\": {},\n  \"speed_wobble\": {},\n"
      "  \"object_triangles\": {},\n  \"object_triangles_seen\": {},\n  \"noise_overrides\": {{{}}},\n  \"color\": {}\n}}\n",
      b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z, o.table ? "true" : "false", b.min.y,
      v.min.x, v.min.y, v.min.z, v.max.x, v.max.y, v.max.z,
      clip.min.x, clip.min.y, clip.min.z, clip.max.x, clip.max.y, clip.max.z, o.size_m,
      o.frames, kRateHz, o.seed, o.noise_profile == NoiseProfile::plain ? "plain" : "measured", o.noise_scale,
      o.pose_noise_scale, radius, pitch_list, o.arc_deg, o.speed_wobble, scene.object_world.triangles.size(), seen, overrides,
      o.color ? "\"rgb/: red, green, blue rise 0-255 across object_box_world along x, y, z (simulated_color)\""
              : "null");
}

std::vector<std::string> measured_noise_parameter_names() { return sim::measured_noise_parameter_list(); }

std::array<double, 3> simulated_color(const Vec3d& p, const Box3d& b) {
  std::array<double, 3> c{};
  for (int a = 0; a < 3; ++a) {
    const double extent = b.max[a] - b.min[a];
    c[a] = 255.0 * std::clamp(extent > 0 ? (p[a] - b.min[a]) / extent : 0.5, 0.0, 1.0);
  }
  return c;
}

namespace {
/// The colour image of one frame: the scene rendered exactly at the colour size, each hit point
/// painted with simulated_color, no hit a dark grey.
image::ImageRgb8 render_color(const sim::Scene& scene, const sim::PinholeK& Kc, int w, int h, const Rigid3d& T,
                              double max_range_m) {
  const sim::ExactDepth ex = sim::render_exact(scene, Kc, w, h, T, max_range_m);
  image::ImageRgb8 img;
  img.width = w;
  img.height = h;
  img.pixels.assign(std::size_t(w) * h, {40, 40, 40});
  for (int v = 0; v < h; ++v)
    for (int u = 0; u < w; ++u) {
      const std::size_t i = std::size_t(v) * w + u;
      const double z = ex.depth_m[i];
      if (!(z > 0)) continue;
      const Vec3d pc{(u - Kc.cx) / Kc.fx * z, (v - Kc.cy) / Kc.fy * z, z};
      const std::array<double, 3> c = simulated_color(T * pc, scene.object_box_world);
      for (int k = 0; k < 3; ++k) img.pixels[i][k] = std::uint8_t(std::lround(c[k]));
    }
  return img;
}
}  // namespace

SimulateReport simulate_capture(const Mesh& mesh, const fs::path& out_dir, const SimulateOptions& options) {
  validate(options);
  const fs::path target = normalized_target(out_dir);
  check_target(target);

  sim::SceneParams sp;
  sp.size_m = options.size_m;
  sp.table_height_m = kTableHeightM;
  sp.table = options.table;
  sim::Scene scene = sim::place_on_table(mesh, sp);
  const Box3d& box = scene.object_box_world;

  // The orbit: the camera 30-60 cm from the object's centre for 10-50 cm objects (at every
  // height: the radius is the camera's distance, see sim::OrbitParams), and never nearer than
  // 25 cm to the object's box on any turn (5 cm for a radius the user gave), measured in 3D: a
  // steep turn passes above the object, not beside it.
  const Vec3d half = box.size() * 0.5;
  sim::OrbitParams orbit;
  orbit.ring_pitch_deg = options.pitch_deg;
  constexpr double kAutoClearanceM = 0.25, kMinClearanceM = 0.05;
  double radius = options.orbit_radius_m;
  if (radius == 0) {
    radius = std::max(std::clamp(0.3 + options.size_m, 0.3, 0.6),
                      sim::radius_for_clearance(orbit, half, kAutoClearanceM));
  } else {
    orbit.radius_m = radius;
    const double clearance = sim::orbit_clearance_m(orbit, half);
    if (clearance < kMinClearanceM) {
      bad_option(fmt::format("orbit radius {} m would put the camera inside or against the object at the "
                             "viewing angle(s) {} degrees (it comes within {:.3f} m of the object's box, "
                             "which is {:.3f} x {:.3f} x {:.3f} m); give at least {:.3f} m or 0",
                             radius, fmt::join(sim::turn_pitches_deg(orbit), ","), clearance, 2 * half.x, 2 * half.y, 2 * half.z,
                             sim::radius_for_clearance(orbit, half, kMinClearanceM)));
    }
  }
  orbit.target_world = (box.min + box.max) * 0.5;
  orbit.radius_m = radius;
  orbit.frames = options.frames;
  orbit.rate_hz = kRateHz;
  orbit.seed = options.seed;
  orbit.speed_wobble = options.speed_wobble;
  orbit.arc_deg = options.arc_deg;
  const std::vector<sim::CameraPose> poses = sim::orbit_trajectory(orbit);  // the true path
  const std::vector<sim::CameraPose> reported =
      sim::perturb_poses(poses, sim::PoseNoiseParams{}, options.pose_noise_scale, options.seed);

  const PinholeK K_rgb = sim::iphone_rgb_intrinsics();
  const PinholeK K = K_rgb.scaled(double(options.width) / sim::kRgbWidth, double(options.height) / sim::kRgbHeight);
  const bool measured = options.noise_profile == NoiseProfile::measured;
  const sim::NoiseModelParams noise;
  sim::MeasuredNoiseParams mnoise;
  for (const auto& [name, value] : options.noise_overrides) {
    if (!std::isfinite(value)) bad_option("noise parameter " + name + " must be a finite number");
    if (!sim::set_measured_noise_parameter(mnoise, name, value))
      bad_option("unknown noise parameter '" + name + "'; known: " + fmt::format("{}", fmt::join(sim::measured_noise_parameter_list(), ", ")));
  }
  const double max_range_m = measured ? mnoise.max_range_m : noise.max_range_m;
  const std::vector<sim::FrameNoiseState> frame_states =
      measured ? sim::frame_noise_states(mnoise, std::size_t(options.frames), kRateHz, options.seed)
               : std::vector<sim::FrameNoiseState>{};
  const sim::NoiseCamera ncam{K.fx, K.fy, K.cx, K.cy, kRateHz};
  // Which object triangles some depth ray hit (ground_truth_visible.ply).
  std::vector<std::atomic<std::uint8_t>> seen(scene.object_triangles);
  for (auto& v : seen) v.store(0, std::memory_order_relaxed);

  std::size_t triangles_seen = 0;
  const std::vector<fs::path> created_parents = create_parents(target);
  // SIGINT/SIGTERM remove the folder under construction too (scanforge's handlers call
  // io::remove_pending_temporaries); a normal failure removes it below.
  std::optional<io::TemporaryFolder> tmp_guard;
  const fs::path tmp = make_temp_sibling(target, tmp_guard);
  try {
    fs::create_directory(tmp / "depth");
    fs::create_directory(tmp / "confidence");
    const int cw = options.color_width ? options.color_width : 2 * options.width;
    const int ch = options.color_height ? options.color_height : 2 * options.height;
    const sim::PinholeK Kc = K_rgb.scaled(double(cw) / sim::kRgbWidth, double(ch) / sim::kRgbHeight);
    if (options.color) fs::create_directory(tmp / "rgb");
    tbb::parallel_for(tbb::blocked_range<int>(0, options.frames, 1), [&](const tbb::blocked_range<int>& r) {
      for (int f = r.begin(); f < r.end(); ++f) {
        const sim::ExactDepth exact =
            sim::render_exact(scene, K, options.width, options.height, poses[std::size_t(f)].T_world_camera,
                              max_range_m);
        for (std::uint32_t t : exact.triangle)
          if (t < scene.object_triangles) seen[t].store(1, std::memory_order_relaxed);
        image::ImageU16 depth;
        image::ImageU8 conf;
        if (measured)
          sim::apply_measured_noise(mnoise, exact, ncam, frame_states[std::size_t(f)], options.noise_scale,
                                    options.seed, std::uint64_t(f), depth, conf);
        else
          sim::apply_noise_model(noise, exact, options.noise_scale, options.seed, std::uint64_t(f), depth, conf);
        const std::string name = fmt::format("{:06d}.png", f);
        io::write_file_atomic(tmp / "depth" / name, image::encode_png_u16(depth));
        io::write_file_atomic(tmp / "confidence" / name, image::encode_png_u8(conf));
        if (options.color)
          io::write_file_atomic(tmp / "rgb" / name,
                                image::encode_png_rgb8(render_color(scene, Kc, cw, ch,
                                                                    poses[std::size_t(f)].T_world_camera, max_range_m)));
      }
    });
    io::write_file_atomic(tmp / "odometry.csv", odometry_csv(reported));
    if (options.pose_noise_scale > 0) io::write_file_atomic(tmp / "odometry_true.csv", odometry_csv(poses));
    io::write_file_atomic(tmp / "camera_matrix.csv", camera_matrix_csv(K_rgb));
    write_mesh(tmp / "ground_truth.ply", scene.object_world, MeshFormat::ply);
    Mesh visible = scene.object_world;
    visible.triangles.clear();
    for (std::size_t t = 0; t < seen.size(); ++t)
      if (seen[t].load(std::memory_order_relaxed)) visible.triangles.push_back(scene.object_world.triangles[t]);
    triangles_seen = visible.triangles.size();
    if (!visible.triangles.empty()) write_mesh(tmp / "ground_truth_visible.ply", visible, MeshFormat::ply);
    io::write_file_atomic(tmp / "scanforge_sim.json",
                          truth_json(scene, options, radius, sim::turn_pitches_deg(orbit), triangles_seen));
    fsync_folder(tmp / "depth");
    fsync_folder(tmp / "confidence");
    if (options.color) fsync_folder(tmp / "rgb");
    fsync_folder(tmp);

    std::error_code ec;
    tmp_guard->rename_into_place(target, ec);  // replaces an empty folder; fails if it was filled meanwhile
    if (ec) {
      check_target(target);  // explains a folder that was filled meanwhile
      throw Error(ErrorKind::io, target.string() + ": cannot move the finished capture into place: " +
                                     ec.message());
    }
    fsync_folder(target.parent_path());
  } catch (...) {
    std::error_code ec;
    fs::remove_all(tmp, ec);
    for (const auto& p : created_parents) fs::remove(p, ec);  // deepest first; only if still empty
    throw;
  }

  SimulateReport report;
  report.frames_written = options.frames;
  report.object_box_world = box;
  report.suggested_box = suggested_box(scene, options);
  report.table_height_m = scene.table_height_m;
  report.triangles_seen = triangles_seen;
  return report;
}

}  // namespace scanforge
