// scanforge scan INPUT -o OUTPUT: replays a recorded capture through the guided scan session as
// if it were live. The first frames fit the box (or --box gives it), the box is confirmed at
// once, frames are fed at the session's cadence, and the run finishes exactly when the finish
// gate opens; at the end of a capture whose coverage is incomplete it fails and says what is
// missing, unless --force. The terminal shows the phase, a coverage ring (one cell per sector)
// and the frame count on one redrawn line; a pipe or file gets plain lines.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <thread>

#include "apps/cli_limits.hpp"
#include "apps/cli_util.hpp"
#include "apps/commands.hpp"
#include "io/file_io.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/session.hpp"

namespace scanforge::cli {
namespace {

struct Args {
  std::string input, output, report, events, box, margin, weights, max_memory;
  double voxel = 0.002, trunc = 0, max_depth = 5.0, min_depth = 0.1, rate_hz = 10, fps = 30, min_seen = 0.1;
  int sectors = 12, min_frames = 60, min_bands = 1, fit_frames = 5;
  bool realtime = false, force = false, world_frame = false, quiet = false, color = false, refine_poses = false;
  ExtractCliOptions ex;
  LimitCliOptions limits;
};

/// "#" for a covered sector, "." for a missing one, sector 1 first.
std::string ring(const Coverage& c) {
  std::string s;
  for (int n : c.sector_frames) s += n > 0 ? '#' : '.';
  return s;
}

/// The live view: phase, coverage ring, frame count.
class LiveView {
 public:
  explicit LiveView(bool quiet) : quiet_(quiet), tty_(stderr_is_terminal()) {}
  ~LiveView() { end_line(); }

  void on_event(const SessionEvent& e) {
    if (quiet_) return;
    const ScanPhase p = e.state.phase;
    if (p == ScanPhase::placing_box && e.from == p) {
      if (e.state.box && !proposed_) {
        proposed_ = true;
        line("placing_box: box proposed");
      }
      return;
    }
    if (p == ScanPhase::processing) {
      char buf[64];
      std::snprintf(buf, sizeof buf, "processing: %3d%%", int(std::lround(100 * e.state.progress)));
      line(buf);
      return;
    }
    std::string msg = std::string(to_string(p));
    if (p == ScanPhase::complete) msg += ": " + e.state.output.string();
    else if (!e.state.message.empty()) msg += ": " + e.state.message;
    line(msg);
  }

  void on_scanning(const Coverage& c, const SessionStats& s, int needed) {
    if (quiet_) return;
    int covered = 0;
    for (int n : c.sector_frames) covered += n > 0;
    char buf[256];
    std::snprintf(buf, sizeof buf, "scanning [%s] %d/%d sectors  %zu/%d frames  (%zu thinned, %zu off the box)",
                  ring(c).c_str(), covered, c.sectors, s.frames_integrated, needed, s.frames_thinned,
                  s.frames_too_little_of_box);
    if (tty_) {
      auto now = std::chrono::steady_clock::now();
      if (open_ && now - last_ < std::chrono::milliseconds(50)) return;
      last_ = now;
      std::fprintf(stderr, "\r%-100s", buf);
      std::fflush(stderr);
      open_ = true;
    } else if (covered != last_covered_ || s.frames_integrated >= last_frames_ + 20) {
      last_covered_ = covered;
      last_frames_ = s.frames_integrated;
      std::fprintf(stderr, "%s\n", buf);
    }
  }

  void end_line() {
    if (open_) std::fputc('\n', stderr);
    open_ = false;
  }

 private:
  void line(const std::string& s) {
    end_line();
    std::fprintf(stderr, "%s\n", s.c_str());
  }
  bool quiet_, tty_, open_ = false, proposed_ = false;
  int last_covered_ = -1;
  std::size_t last_frames_ = 0;
  std::chrono::steady_clock::time_point last_{};
};

void parse_margin(const std::string& text, BoxFitOptions& o) {
  if (text.empty()) return;
  std::string t = text;
  const bool percent = !t.empty() && t.back() == '%';
  if (percent) t.pop_back();
  double v = 0;
  std::size_t used = 0;
  try {
    v = std::stod(t, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != t.size() || !(v >= 0) || !std::isfinite(v) || (percent && v > 200))
    throw Error(ErrorKind::invalid_input, "--margin: '" + text + "' is not a margin (metres, e.g. 0.02, or a percentage of the object, e.g. 10%)");
  if (percent) {
    o.margin_m = 0;
    o.margin_fraction = v / 100;
  } else {
    o.margin_m = v;
    o.margin_fraction = 0;
  }
}

std::string default_report_path(const std::string& output) {
  std::filesystem::path p(output);
  return p.replace_extension(".scan.json").string();
}

void print_summary(const nlohmann::ordered_json& j, const ScanSession& s, const std::string& report_path) {
  auto num = [](const nlohmann::ordered_json& v) { return v.is_number() ? v.get<double>() : 0.0; };
  std::printf("capture     %s (%s)\n", j["input"].get<std::string>().c_str(), j["layout"].get<std::string>().c_str());
  if (j.contains("box")) {
    const auto& b = j["box"];
    std::printf("box         %.3f x %.3f x %.3f m (%s)", num(b["size_m"][0]), num(b["size_m"][1]), num(b["size_m"][2]),
                b["source"].get<std::string>().c_str());
    if (j.contains("box_fit") && b["source"] == "fitted") {
      const auto& f = j["box_fit"];
      std::printf(", from %d frames, support plane rms %.1f mm%s", f["frames_used"].get<int>(),
                  1000 * num(f["plane"]["rms_m"]), f["hidden_side_completed"].get<bool>() ? ", hidden back completed" : "");
    }
    std::printf("\n");
  }
  if (j.contains("object_measured")) {
    const auto& m = j["object_measured"]["size_m"];
    std::printf("object      %.3f x %.3f x %.3f m as reconstructed (same axes)\n", num(m[0]), num(m[1]), num(m[2]));
  }
  const Coverage c = s.coverage();
  const GateStatus g = s.gate();
  int covered = 0;
  for (int n : c.sector_frames) covered += n > 0;
  std::printf("coverage    [%s] %d/%d sectors; bands:", ring(c).c_str(), covered, c.sectors);
  for (std::size_t b = 0; b < c.band_frames.size(); ++b)
    std::printf(" %s %d%s", band_name(int(b), c.band_edges_deg).c_str(), c.band_frames[b],
                b + 1 < c.band_frames.size() ? "," : "");
  std::printf("\n");
  if (!g.message.empty()) std::printf("            missing: %s\n", g.message.c_str());
  if (!g.note.empty()) std::printf("            note: %s\n", g.note.c_str());
  const auto& fr = j["frames"];
  std::printf("frames      %d read: %d fit the box, %d integrated, %d thinned, %d saw too little of the box", fr["read"].get<int>(),
              fr["fit"].get<int>(), fr["integrated"].get<int>(), fr["thinned"].get<int>(),
              fr["too_little_of_box"].get<int>());
  if (j["gate"].contains("opened_at_frame_index"))
    std::printf("; gate opened at frame %d", j["gate"]["opened_at_frame_index"].get<int>());
  std::printf("\n");
  if (j.contains("pose_refinement")) {
    const auto& p = j["pose_refinement"];
    std::printf("poses       %d of the integrated frames aligned to the model; fused %.1f mm from the capture's "
                "poses on average, %.1f mm at most\n",
                p["frames_refined"].get<int>(), num(p["mean_correction_mm"]), num(p["max_correction_mm"]));
  }
  if (j.contains("mesh"))
    std::printf("mesh        %d triangles, %d vertices, flat base %.4g m2\n", j["mesh"]["triangles"].get<int>(),
                j["mesh"]["vertices"].get<int>(), num(j["mesh"]["flat_base_m2"]));
  if (j.contains("color")) {
    const auto& c = j["color"];
    const double n = num(c["vertices_seen"]) + num(c["vertices_filled"]) + num(c["vertices_default"]);
    std::printf("colour      %.1f%% of the vertices from %d of %d colour images, %.1f%% from their neighbours\n",
                n > 0 ? 100 * num(c["vertices_seen"]) / n : 0.0, c["frames_used"].get<int>(),
                c["frames_with_color"].get<int>(), n > 0 ? 100 * num(c["vertices_filled"]) / n : 0.0);
  }
  if (j.contains("output")) std::printf("written     %s\n", j["output"].get<std::string>().c_str());
  std::printf("report      %s\n", report_path.c_str());
}

void register_fn(CLI::App& app) {
  auto a = std::make_shared<Args>();  // owned by the run function, freed at exit
  CLI::App* sub = app.add_subcommand("scan", "Replay a capture through the guided scan session (box, coverage, finish gate)");
  sub->footer(
      "Outputs are written as one unit: each goes to a hidden temporary beside it and all are renamed into\n"
      "place together at the end. A completed scan replaces the mesh (-o), the report and the --events file;\n"
      "a scan that fails once started (no box, coverage incomplete without --force, an unreadable frame)\n"
      "writes only its record, the report and the --events file, which say it failed, and no mesh (an\n"
      "existing mesh is left as it was); an interrupted run (SIGINT, SIGTERM) or an I/O failure replaces\n"
      "none of them. The events file is complete only at the end; the live progress is on stderr.");
  sub->add_option("INPUT", a->input, "Capture folder (Stray Scanner, Record3D EXR export, 7-Scenes/3DMatch)")->required();
  sub->add_option("-o,--output", a->output, "Output mesh: .stl (mm, printer frame), .obj or .ply")->required();
  sub->add_option("--report", a->report, "JSON report (default: OUTPUT with extension .scan.json)");
  sub->add_option("--events", a->events,
                  "Write every state transition as one JSON line to this file (staged while scanning, "
                  "renamed into place with the other outputs at the end; the live view is on stderr)");
  sub->add_flag("--realtime", a->realtime, "Replay at the capture's own pace (default: as fast as possible)");
  sub->add_flag("--force", a->force, "Mesh what was seen even when the coverage is incomplete at the end");
  sub->add_option("--box", a->box, "Box xmin,ymin,zmin,xmax,ymax,zmax in world metres instead of fitting one");
  sub->add_option("--margin", a->margin, "Margin around the fitted object: metres (default 0.02) or a percentage, e.g. 10%");
  sub->add_option("--voxel", a->voxel, "Voxel size in metres")->capture_default_str();
  sub->add_option("--trunc", a->trunc, "Truncation distance mu in metres (default 4 voxels)");
  sub->add_option("--sectors", a->sectors, "Coverage sectors around the object")->capture_default_str();
  sub->add_option("--min-frames", a->min_frames, "Integrated frames needed to finish")->capture_default_str();
  sub->add_option("--min-bands", a->min_bands, "Elevation bands (below 20, 20-50, above 50 deg) needed to finish")
      ->capture_default_str();
  sub->add_option("--min-seen", a->min_seen,
                  "A frame counts when its box points cover this fraction of the box's projected area")
      ->capture_default_str();
  sub->add_option("--rate", a->rate_hz, "Integration cadence in Hz (faster frames are thinned)")->capture_default_str();
  sub->add_option("--fit-frames", a->fit_frames, "Frames the box is fitted from")->capture_default_str();
  sub->add_option("--fps", a->fps, "Frame rate assumed for captures without timestamps")->capture_default_str();
  sub->add_option("--max-depth", a->max_depth, "Ignore depths beyond this (metres)")->capture_default_str();
  sub->add_option("--min-depth", a->min_depth, "Ignore depths nearer than this (metres)")->capture_default_str();
  sub->add_option("--confidence-weights", a->weights, "Observation weights low,medium,high (default 0.2,0.6,1)");
  sub->add_option("--max-memory", a->max_memory, "Largest volume to allocate, e.g. 4G (default: half of RAM)");
  sub->add_flag("--world-frame", a->world_frame, "Write metres in the capture's world frame (no printer frame)");
  sub->add_flag("--color,--colour", a->color,
                "Colour the vertices from the capture's colour images (every image of the capture, read again "
                "after the scan; a .ply or .obj output)");
  sub->add_flag("--refine-poses", a->refine_poses,
                "Align each frame to the model fused so far (frame-to-model ICP) before fusing it, instead of "
                "trusting the capture's poses");
  sub->add_flag("-q,--quiet", a->quiet, "No progress output and no summary");
  a->ex.add_to(sub);
  a->limits.add_to(sub, true, false);

  add_command(sub, [a]() -> int {
    if (a->report.empty()) a->report = default_report_path(a->output);
    check_output_target(a->output, "-o");
    check_output_target(a->report, "--report");
    check_output_target(a->events, "--events");
    {
      ExtractParams xp;
      a->ex.apply(xp);
      (void)output_mesh_format(a->output, xp, a->color);  // an unknown extension, or colours STL cannot hold
    }
    if (!(a->rate_hz > 0) || !std::isfinite(a->rate_hz)) throw Error(ErrorKind::invalid_input, "--rate must be a positive number of Hz");
    if (!(a->fps > 0) || !std::isfinite(a->fps)) throw Error(ErrorKind::invalid_input, "--fps must be a positive number");
    if (!(a->max_depth > a->min_depth) || !(a->min_depth >= 0))
      throw Error(ErrorKind::invalid_input, "--max-depth must be greater than --min-depth (metres)");

    CaptureOptions co;
    a->limits.apply(co.limits);
    if (!a->max_memory.empty()) co.limits.max_volume_bytes = parse_bytes(a->max_memory);
    auto src = open_capture(a->input, co);
    const CaptureInfo info = src->info();
    if (a->color && info.frames_with_color == 0)
      throw Error(ErrorKind::invalid_input, "--color: " + no_color_images_message(info));

    SessionOptions so;
    so.voxel_size_m = a->voxel;
    so.truncation_m = a->trunc;
    so.integration.max_depth_m = a->max_depth;
    so.integration.min_depth_m = a->min_depth;
    if (!a->weights.empty()) parse_weights(a->weights, so.integration);
    a->ex.apply(so.extraction);
    so.device = parse_device(a->ex.device);
    set_cpu_threads(a->ex.threads);
    so.limits = co.limits;
    so.world_up = info.world_up;
    parse_margin(a->margin, so.box_fit);
    so.fit_frames = a->fit_frames;
    so.min_interval_s = 1.0 / a->rate_hz;
    so.coverage.sectors = a->sectors;
    so.coverage.min_seen_fraction = a->min_seen;
    so.gate.min_frames = a->min_frames;
    so.gate.min_bands = a->min_bands;
    so.world_frame = a->world_frame;
    so.refine_poses = a->refine_poses;
    // The colour function runs inside the session's finish(); with --refine-poses it registers
    // the images with the poses the session fused them with.
    const ScanSession* session_ptr = nullptr;
    if (a->color) {
      ColorOptions cop;
      cop.surface_tolerance_m = color_tolerance_for_voxel(a->voxel);
      cop.limits = co.limits;
      // After the scan: every colour image of the capture, read from its start again.
      so.color = [&src, &session_ptr, cop](Mesh& m, const Rigid3d& T) {
        ColorOptions c = cop;
        if (session_ptr) c.poses = session_ptr->fused_poses();
        return color_mesh_from_capture(m, T, *src, c);
      };
    }
    std::optional<Box3d> given;
    if (!a->box.empty()) given = parse_box(a->box);

    // Outputs are one unit (see the footer of --help): everything the run writes is staged and
    // renamed into place together. A successful scan commits the mesh, the report and the
    // events file; a scan that fails commits its record (the report and the events file, both
    // saying "failed") and never a mesh; an interrupt or an I/O failure commits nothing. The event
    // stream goes to a temporary beside --events while scanning (a live view reads stderr).
    std::optional<io::OutputTransaction> outputs;
    outputs.emplace();
    std::unique_ptr<io::AtomicFile> events;
    if (!a->events.empty()) events = std::make_unique<io::AtomicFile>(a->events);
    std::optional<Error> events_error;
    LiveView view(a->quiet);
    ScanSession session(so, [&](const SessionEvent& e) {
      view.on_event(e);
      if (events && !events_error) {
        try {
          events->write(to_json(e) + "\n");
        } catch (const Error& err) {
          events_error = err;
        }
      }
    });

    session_ptr = &session;

    std::size_t frames_read = 0;
    auto write_outputs = [&]() {
      view.end_line();
      nlohmann::ordered_json j;
      j["input"] = info.root.string();
      j["layout"] = info.layout;
      nlohmann::ordered_json rest = nlohmann::ordered_json::parse(session.report_json());
      for (auto it = rest.begin(); it != rest.end(); ++it) j[it.key()] = it.value();
      j["frames"]["read"] = frames_read;
      j["frames"]["listed"] = info.frames_listed;
      nlohmann::ordered_json skipped = nlohmann::ordered_json::object();
      for (const auto& [reason, n] : info.skipped) skipped[to_string(reason)] = n;
      j["frames"]["skipped_by_reader"] = skipped;
      nlohmann::ordered_json first = nlohmann::ordered_json::object();
      for (const auto& [reason, name] : info.first_skipped) first[to_string(reason)] = name;
      j["frames"]["first_skipped_by_reader"] = first;
      j["frames"]["not_read_after_finish"] = info.frames_usable > frames_read ? info.frames_usable - frames_read : 0;
      j["options"] = {{"voxel_size_m", so.voxel_size_m},
                      {"sectors", so.coverage.sectors},
                      {"min_frames", so.gate.min_frames},
                      {"min_bands", so.gate.min_bands},
                      {"rate_hz", a->rate_hz},
                      {"fit_frames", so.fit_frames},
                      {"margin_m", so.box_fit.margin_m},
                      {"margin_fraction", so.box_fit.margin_fraction},
                      {"realtime", a->realtime},
                      {"refine_poses", so.refine_poses},
                      {"force", a->force}};
      io::write_file_atomic(a->report, j.dump(2) + "\n");
      if (events) {
        if (events_error) throw *events_error;
        events->commit();
      }
      return j;
    };
    // A failed scan's outputs: its record only. Anything already staged (a mesh) is dropped.
    auto write_failure_record = [&]() {
      outputs.reset();
      io::OutputTransaction record;
      write_outputs();
      record.commit();
    };
    auto fail = [&](ErrorKind kind, const std::string& message) {
      const ScanPhase p = session.state().phase;
      if (p == ScanPhase::placing_box || p == ScanPhase::scanning) session.abort(message);
      write_failure_record();
      throw Error(kind, info.root.string() + ": " + message);
    };

    const int max_fit_frames = std::max(30, 6 * a->fit_frames);  // about 3 s of aiming
    bool gate_open = false;
    try {
      session.start();
      Frame f;
      std::optional<double> t_capture0;
      const auto t_wall0 = std::chrono::steady_clock::now();
      while (src->next(f)) {
        ++frames_read;
        if (!std::isfinite(f.timestamp_s)) f.timestamp_s = double(f.index) / a->fps;
        if (a->realtime) {
          if (!t_capture0) t_capture0 = f.timestamp_s;
          const double dt = f.timestamp_s - *t_capture0;
          if (dt > 0) std::this_thread::sleep_until(t_wall0 + std::chrono::duration<double>(dt));
        }
        if (given && session.state().phase == ScanPhase::placing_box) {
          const Vec3d up = info.world_up ? *info.world_up : f.T_world_camera.R * Vec3d{0, -1, 0};
          session.confirm_box(scan_box_from_world_aabb(*given, up));
        }
        session.add_frame(f);
        const ScanState st = session.state();
        if (st.phase == ScanPhase::placing_box) {
          if (st.box) {
            session.confirm_box();
          } else if (int(session.stats().frames_fit) >= max_fit_frames) {
            fail(ErrorKind::invalid_input, st.message + " (no box after " + std::to_string(max_fit_frames) +
                                               " frames; give one with --box)");
          }
        } else if (st.phase == ScanPhase::scanning) {
          view.on_scanning(session.coverage(), session.stats(), so.gate.min_frames);
          if (session.gate().open) {
            gate_open = true;
            break;
          }
        }
      }
    } catch (const Error& e) {
      const ScanPhase p = session.state().phase;
      if (p == ScanPhase::placing_box || p == ScanPhase::scanning) {
        session.abort(e.what());
        write_failure_record();
      }
      throw;
    }

    const ScanState st = session.state();
    if (st.phase == ScanPhase::placing_box) {
      const std::size_t used = session.stats().frames_fit;
      if (int(used) < so.fit_frames)
        fail(ErrorKind::invalid_input, "the capture ended after " + std::to_string(used) + " usable frame" +
                                           (used == 1 ? "" : "s") + " (" + std::to_string(frames_read) +
                                           " read, the rest thinned to the cadence), before a box could be fitted "
                                           "from " + std::to_string(so.fit_frames) +
                                           ": lower --fit-frames or give the box with --box");
      fail(ErrorKind::invalid_input, st.message + " (the capture ended before a box was found; give one with --box)");
    }
    if (!gate_open && !a->force)
      fail(ErrorKind::invalid_input, "coverage incomplete at the end of the capture: " + session.gate().message +
                                         "; scan all the way around the object, or pass --force to mesh what was seen");
    try {
      session.finish(a->output, /*force=*/!gate_open);
    } catch (const Error&) {
      write_failure_record();
      throw;
    }
    nlohmann::ordered_json j = write_outputs();
    outputs->commit();
    if (!a->quiet) print_summary(j, session, a->report);
    return 0;
  });
}

const CommandRegistrar reg(50, register_fn);
}  // namespace
}  // namespace scanforge::cli
