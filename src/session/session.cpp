// The guided scan session: the paper's phases as an explicit state machine, driven frame by
// frame by a capture thread while a user interface reads it.
//
// Concurrency. Mutating calls (start, add_frame, confirm_box, finish, cancel, abort, reset) take
// the `work` mutex, so they are serialised and each sees a consistent phase; add_frame fuses
// its frame synchronously under it, which is the back-pressure: at most one frame is ever held
// and frames arriving faster than the cadence are dropped by timestamp before any work. What a
// reader may ask for (state, coverage, stats, events) is published into a snapshot guarded by a
// second, short-held `snap` mutex, so readers never wait for an integration. Processing runs
// outside `work` (the phase itself keeps everyone else out: add_frame returns "ignored" at once
// and the other calls are rejected), so a capture thread is never blocked by the extraction.
// Events are delivered in order under a third mutex on the thread that caused them; a callback
// that calls back into a mutating method is refused instead of deadlocking.
#include <chrono>
#include <cmath>
#include <deque>
#include <mutex>
#include <nlohmann/json.hpp>

#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/pipeline.hpp"
#include "scanforge/session.hpp"
#include "color/color_report.hpp"
#include "pipeline/verified_write.hpp"
#include "refine/refine.hpp"
#include "session/session_internal.hpp"

namespace scanforge {
namespace session_detail {
nlohmann::ordered_json box_json(const ScanBox& b);  // coverage.cpp
}  // namespace session_detail

namespace {
using Clock = std::chrono::steady_clock;
constexpr double kPi = 3.14159265358979323846;
constexpr std::size_t kMaxStoredEvents = 10000;  // same-phase updates past this are delivered, not stored

thread_local const void* tl_in_callback = nullptr;

struct FrameLog {
  std::size_t index = 0;
  std::string name;
  double t = 0;
  FrameOutcome outcome = FrameOutcome::ignored;
  double seen_fraction = 0;
  int sector = -1, band = -1;
};

Error bad_state(const char* op, ScanPhase phase, const char* allowed) {
  return Error(ErrorKind::invalid_state, std::string("scan session: ") + op + " is not allowed while " +
                                             to_string(phase) + " (only while " + allowed + ")");
}

void validate_options(const SessionOptions& o) {
  auto bad = [](const std::string& m) { throw Error(ErrorKind::invalid_input, "scan session: " + m); };
  if (!(o.voxel_size_m > 0) || !std::isfinite(o.voxel_size_m)) bad("voxel size must be a positive number of metres");
  if (!(o.truncation_m >= 0) || !std::isfinite(o.truncation_m)) bad("truncation must be >= 0 metres (0 = 4 voxels)");
  if (o.fit_frames < 1) bad("fit_frames must be at least 1");
  if (!(o.base_clearance_m >= 0) || o.base_clearance_m > 0.05) bad("base clearance must be 0-0.05 m");
  if (!(o.min_interval_s >= 0) || !std::isfinite(o.min_interval_s)) bad("the cadence interval must be >= 0 s");
  if (!(o.cadence_tolerance_s >= 0)) bad("the cadence tolerance must be >= 0 s");
  if (o.coverage.sectors < 1 || o.coverage.sectors > 360) bad("sectors must be 1-360");
  for (std::size_t i = 0; i < o.coverage.band_edges_deg.size(); ++i) {
    const double e = o.coverage.band_edges_deg[i];
    if (!(e > -90 && e < 90) || (i > 0 && !(e > o.coverage.band_edges_deg[i - 1])))
      bad("elevation band edges must be ascending angles between -90 and 90 degrees");
  }
  if (!(o.coverage.min_seen_fraction >= 0 && o.coverage.min_seen_fraction <= 1))
    bad("min_seen_fraction must be between 0 and 1");
  if (o.gate.min_frames < 0 || o.gate.min_frames_per_sector < 1) bad("gate: min_frames >= 0, min_frames_per_sector >= 1");
  if (o.gate.min_bands < 0 || o.gate.min_bands > int(o.coverage.band_edges_deg.size()) + 1)
    bad("gate: min_bands must be between 0 and the number of elevation bands");
  const BoxFitOptions& b = o.box_fit;
  if (!(b.margin_m >= 0) || !(b.margin_fraction >= 0) || !std::isfinite(b.margin_m) || b.margin_fraction > 2)
    bad("box margin must be >= 0 (metres) and the margin fraction 0-2");
  if (!(b.max_depth_m > b.min_depth_m) || !(b.min_depth_m >= 0)) bad("box fit depth range must have max > min >= 0");
  if (b.sample_stride_px < 1 || b.ransac_iterations < 1) bad("box fit stride and RANSAC iterations must be >= 1");
}

bool is_rotation(const Mat3d& R) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double d = 0;
      for (int k = 0; k < 3; ++k) d += R.m[k][i] * R.m[k][j];
      if (!std::isfinite(d) || std::fabs(d - (i == j ? 1.0 : 0.0)) > 1e-4) return false;
    }
  const Vec3d x{R.m[0][0], R.m[1][0], R.m[2][0]}, y{R.m[0][1], R.m[1][1], R.m[2][1]}, z{R.m[0][2], R.m[1][2], R.m[2][2]};
  return dot(cross(x, y), z) > 0;
}
}  // namespace

struct ScanSession::Impl {
  SessionOptions opt;
  EventFn on_event;
  Clock::time_point t0 = Clock::now();
  IntegrationParams ip;

  std::mutex work;
  mutable std::mutex snap;
  std::mutex emit_mx;

  // ---- guarded by `work`
  ScanPhase phase = ScanPhase::idle;
  std::deque<session_detail::FitView> window;
  std::optional<BoxFit> fit;
  std::string fit_message;
  std::optional<ScanBox> box;
  Rigid3d T_box_world;
  Rigid3d T_box_ref;  // the coverage reference (object's seen extent, or the box), box frame
  Vec3d ref_size;
  std::unique_ptr<Integrator> integrator;
  bool have_last = false, last_wall = false;
  double last_t = 0;
  Frame scratch;
  bool gate_seen_open = false;
  // refine_poses: the last alignment's correction (box frame), the frames fused so far, and
  // the sum of the fused poses' translations from the capture's.
  Rigid3d pose_correction;
  std::size_t frames_fused = 0;
  double correction_sum_m = 0;

  // ---- guarded by `snap`
  ScanState state;
  Coverage cov;
  SessionStats stats;
  std::vector<SessionEvent> events;
  std::uint64_t seq = 0;
  std::optional<BoxFit> fit_pub;
  std::optional<VolumeGeometry> geom_pub;
  std::optional<FinishReport> finish_pub;
  std::optional<ScanBox> measured_pub;
  std::vector<FrameLog> log;
  std::string box_source;
  std::optional<std::size_t> gate_open_frame_index;
  int gate_open_frames = 0;
  std::map<std::size_t, Rigid3d> fused_poses;  // refine_poses: world pose fused, by Frame::index

  double now_s() const { return std::chrono::duration<double>(Clock::now() - t0).count(); }

  void check_not_in_callback(const char* op) const {
    if (tl_in_callback == this)
      throw Error(ErrorKind::invalid_state,
                  std::string("scan session: ") + op + " called from inside the session's event callback");
  }

  /// Publishes `st` and delivers the event. Caller holds `work` (or is the processing thread).
  void emit(ScanPhase from, ScanState st) {
    SessionEvent ev;
    {
      std::lock_guard<std::mutex> lk(snap);
      ev.sequence = seq++;
      ev.time_s = now_s();
      ev.from = from;
      ev.state = std::move(st);
      state = ev.state;
      if (from != ev.state.phase || events.size() < kMaxStoredEvents) events.push_back(ev);
    }
    if (on_event) {
      std::lock_guard<std::mutex> lk(emit_mx);
      const void* prev = tl_in_callback;
      tl_in_callback = this;
      try {
        on_event(ev);
      } catch (...) {
        // Documented: callbacks must not throw; a throwing one cannot be allowed to break the
        // session's invariants halfway through a transition.
      }
      tl_in_callback = prev;
    }
  }

  void transition(ScanPhase to, ScanState st) {
    const ScanPhase from = phase;
    phase = to;
    st.phase = to;
    emit(from, std::move(st));
  }

  Coverage empty_coverage() const {
    Coverage c;
    c.sectors = opt.coverage.sectors;
    c.sector_frames.assign(std::size_t(c.sectors), 0);
    c.band_edges_deg = opt.coverage.band_edges_deg;
    c.band_frames.assign(c.band_edges_deg.size() + 1, 0);
    return c;
  }

  void release_volume() { integrator.reset(); }

  std::size_t stats_fit_so_far() const {
    std::lock_guard<std::mutex> lk(snap);
    return stats.frames_fit;
  }

  /// The cadence: true when `f` comes at least min_interval after the last accepted frame.
  bool due(const Frame& f, double& t, bool& wall) const {
    wall = !std::isfinite(f.timestamp_s);
    t = wall ? now_s() : f.timestamp_s;
    if (!have_last || wall != last_wall || t < last_t) return true;  // first, or the clock restarted
    return t - last_t >= opt.min_interval_s - opt.cadence_tolerance_s;
  }

  void count(std::size_t SessionStats::*field) {
    std::lock_guard<std::mutex> lk(snap);
    ++(stats.*field);
  }

  void log_frame(const Frame& f, double t, const FrameResult& r) {
    FrameLog l;
    l.index = f.index;
    l.name = f.name;
    l.t = t;
    l.outcome = r.outcome;
    l.seen_fraction = r.seen_fraction;
    l.sector = r.sector;
    l.band = r.band;
    log.push_back(std::move(l));
  }

  FrameResult placing_frame(const Frame& f, double t) {
    session_detail::FitView v = session_detail::make_fit_view(f, opt.box_fit);
    window.push_back(std::move(v));
    while (int(window.size()) > opt.fit_frames) window.pop_front();
    if (int(window.size()) < opt.fit_frames) {
      fit.reset();
      fit_message = "fitting the box: " + std::to_string(window.size()) + " of " + std::to_string(opt.fit_frames) +
                    " frames";
    } else {
      try {
        std::vector<session_detail::FitView> views(window.begin(), window.end());
        const bool first = stats_fit_so_far() + 1 == window.size();
        fit = session_detail::fit_box_views(views, opt.world_up, opt.box_fit, first);
        fit_message.clear();
      } catch (const Error& e) {
        if (e.kind() != ErrorKind::invalid_input) throw;
        fit.reset();
        fit_message = e.what();
      }
    }
    FrameResult r;
    r.outcome = FrameOutcome::fit;
    {
      std::lock_guard<std::mutex> lk(snap);
      ++stats.frames_fit;
      fit_pub = fit;
      log_frame(f, t, r);
    }
    ScanState st;
    st.message = fit_message;
    if (fit) st.box = fit->box;
    transition(ScanPhase::placing_box, std::move(st));
    return r;
  }

  FrameResult scanning_frame(const Frame& f, double t) {
    session_detail::check_frame(f);
    const Rigid3d T_box_capture = T_box_world * f.T_world_camera;
    // With refine_poses the best guess is the capture's pose under the last correction.
    Rigid3d T_box_camera = opt.refine_poses ? pose_correction * T_box_capture : T_box_capture;
    const double base_excl = std::max(opt.base_clearance_m, opt.box_fit.min_height_m);
    const session_detail::ViewMeasure vm = session_detail::measure_view(f, T_box_camera, box->size_m, base_excl,
                                                                        T_box_ref, ref_size, opt.coverage, ip);
    FrameResult r;
    r.seen_fraction = vm.seen_fraction;
    bool refined = false;
    if (vm.seen_fraction >= opt.coverage.min_seen_fraction && vm.box_points > 0) {
      if (opt.refine_poses && frames_fused > 0) {
        const TsdfVolume& volume = integrator->volume();  // a GPU backend downloads it here, once
        const refine::TsdfSampler model(volume, ip.truncation_m, refine::PoseRefineParams{}.min_weight,
                                        /*cell_bits=*/false);
        const Box3d vb = volume.geometry().bounds();
        const refine::PoseRefineResult pr = refine::refine_pose(model, f, T_box_camera, (vb.min + vb.max) * 0.5, ip);
        if (pr.refined) {
          T_box_camera = pr.T_world_camera;
          pose_correction = T_box_camera * T_box_capture.inverse();
          refined = true;
        }
      }
      scratch = f;
      scratch.T_world_camera = T_box_camera;
      r.voxels_updated = integrator->integrate(scratch);
    }
    std::lock_guard<std::mutex> lk(snap);
    if (r.voxels_updated > 0 && opt.refine_poses) {
      ++frames_fused;
      const Rigid3d T_world_fused = box->T_world_box * T_box_camera;
      fused_poses[f.index] = T_world_fused;
      const double d = norm(T_world_fused.t - f.T_world_camera.t);
      correction_sum_m += d;
      stats.frames_pose_refined += refined ? 1 : 0;
      stats.max_pose_correction_m = std::max(stats.max_pose_correction_m, d);
      stats.mean_pose_correction_m = correction_sum_m / double(frames_fused);
    }
    if (r.voxels_updated == 0) {
      r.outcome = FrameOutcome::too_little_of_box;
      ++stats.frames_too_little_of_box;
      log_frame(f, t, r);
      return r;
    }
    r.outcome = FrameOutcome::integrated;
    if (!cov.origin_deg) cov.origin_deg = vm.bearing_rad * 180 / kPi;
    r.sector = sector_of_bearing(vm.bearing_rad, *cov.origin_deg * kPi / 180, cov.sectors);
    r.band = band_of_elevation(vm.elevation_deg, cov.band_edges_deg);
    ++cov.sector_frames[std::size_t(r.sector)];
    ++cov.band_frames[std::size_t(r.band)];
    ++stats.frames_integrated;
    log_frame(f, t, r);
    if (!gate_seen_open && evaluate_gate(cov, int(stats.frames_integrated), opt.gate).open) {
      gate_seen_open = true;
      gate_open_frame_index = f.index;
      gate_open_frames = int(stats.frames_integrated);
    }
    return r;
  }

  /// placing_box -> scanning with `b`; caller holds `work` and has checked the phase.
  void confirm(const ScanBox& b, const char* source, const std::optional<ScanBox>& reference = std::nullopt) {
    const Vec3d& sz = b.size_m;
    if (!(sz.x > 0) || !(sz.y > 0) || !(sz.z > 0) || !std::isfinite(sz.x) || !std::isfinite(sz.y) ||
        !std::isfinite(sz.z))
      throw Error(ErrorKind::invalid_input, "scan session: the box size must be positive and finite (metres)");
    if (!is_rotation(b.T_world_box.R) || !std::isfinite(b.T_world_box.t.x) || !std::isfinite(b.T_world_box.t.y) ||
        !std::isfinite(b.T_world_box.t.z))
      throw Error(ErrorKind::invalid_input, "scan session: T_world_box is not a rigid transform");
    const double clear = opt.base_clearance_m;
    if (!(sz.z > clear + 2 * opt.voxel_size_m))
      throw Error(ErrorKind::invalid_input, "scan session: the box is too low (" + std::to_string(sz.z) +
                                                " m) for its base clearance and voxel size");
    const Box3d vb{{-0.5 * sz.x, -0.5 * sz.y, clear}, {0.5 * sz.x, 0.5 * sz.y, sz.z}};
    const std::size_t max_bytes =
        opt.limits.max_volume_bytes ? opt.limits.max_volume_bytes : default_limits().max_volume_bytes;
    VolumeGeometry g = geometry_for_box(vb, opt.voxel_size_m, max_bytes);
    g.origin_m.z = clear;  // the lowest voxel layer exactly at the clearance above the plane
    integrator = make_integrator(g, ip, opt.device);
    box = b;
    T_box_world = b.T_world_box.inverse();
    T_box_ref = reference ? T_box_world * reference->T_world_box : Rigid3d::identity();
    pose_correction = Rigid3d::identity();
    frames_fused = 0;
    correction_sum_m = 0;
    ref_size = reference ? reference->size_m : b.size_m;
    {
      std::lock_guard<std::mutex> lk(snap);
      geom_pub = g;
      cov = empty_coverage();
      box_source = source;
    }
    ScanState st;
    st.box = b;
    transition(ScanPhase::scanning, std::move(st));
  }
};

ScanSession::ScanSession(const SessionOptions& options, EventFn on_event) : impl_(std::make_unique<Impl>()) {
  validate_options(options);
  impl_->opt = options;
  impl_->opt.extraction.support_face = 4;  // -z: the base on the support plane
  impl_->on_event = std::move(on_event);
  impl_->ip = options.integration;
  impl_->ip.truncation_m = options.truncation_m > 0 ? options.truncation_m : 4.0 * options.voxel_size_m;
  impl_->cov = impl_->empty_coverage();
}

ScanSession::~ScanSession() = default;

const SessionOptions& ScanSession::options() const { return impl_->opt; }

void ScanSession::start() {
  Impl& s = *impl_;
  s.check_not_in_callback("start()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::idle) throw bad_state("start()", s.phase, "idle");
  s.window.clear();
  s.fit.reset();
  s.box.reset();
  s.have_last = false;
  s.gate_seen_open = false;
  s.fit_message = "fitting the box: 0 of " + std::to_string(s.opt.fit_frames) + " frames";
  {
    std::lock_guard<std::mutex> lk2(s.snap);
    s.cov = s.empty_coverage();
    s.stats = {};
    s.fit_pub.reset();
    s.geom_pub.reset();
    s.finish_pub.reset();
    s.measured_pub.reset();
    s.log.clear();
    s.box_source.clear();
    s.gate_open_frame_index.reset();
    s.gate_open_frames = 0;
    s.fused_poses.clear();
  }
  ScanState st;
  st.message = s.fit_message;
  s.transition(ScanPhase::placing_box, std::move(st));
}

FrameResult ScanSession::add_frame(const Frame& frame) {
  Impl& s = *impl_;
  s.check_not_in_callback("add_frame()");
  std::lock_guard<std::mutex> lk(s.work);
  s.count(&SessionStats::frames_received);
  if (s.phase != ScanPhase::placing_box && s.phase != ScanPhase::scanning) {
    s.count(&SessionStats::frames_ignored);
    return {};
  }
  double t = 0;
  bool wall = false;
  if (!s.due(frame, t, wall)) {
    s.count(&SessionStats::frames_thinned);
    FrameResult r;
    r.outcome = FrameOutcome::thinned;
    return r;
  }
  try {
    FrameResult r = s.phase == ScanPhase::placing_box ? s.placing_frame(frame, t) : s.scanning_frame(frame, t);
    s.have_last = true;
    s.last_t = t;
    s.last_wall = wall;
    return r;
  } catch (const Error&) {
    s.count(&SessionStats::frames_rejected);
    throw;
  }
}

void ScanSession::confirm_box() {
  Impl& s = *impl_;
  s.check_not_in_callback("confirm_box()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::placing_box) throw bad_state("confirm_box()", s.phase, "placing_box");
  if (!s.fit) throw Error(ErrorKind::invalid_state, "scan session: no box to confirm yet: " + s.fit_message);
  const ScanBox proposal = s.fit->box, object = s.fit->object_box;
  s.confirm(proposal, "fitted", object);
}

void ScanSession::confirm_box(const ScanBox& box) {
  Impl& s = *impl_;
  s.check_not_in_callback("confirm_box()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::placing_box) throw bad_state("confirm_box()", s.phase, "placing_box");
  s.confirm(box, "given");
}

std::filesystem::path ScanSession::finish(const std::filesystem::path& output, bool force) {
  Impl& s = *impl_;
  s.check_not_in_callback("finish()");
  ScanBox box;
  {
    std::lock_guard<std::mutex> lk(s.work);
    if (s.phase != ScanPhase::scanning) throw bad_state("finish()", s.phase, "scanning");
    GateStatus g;
    {
      std::lock_guard<std::mutex> lk2(s.snap);
      g = evaluate_gate(s.cov, int(s.stats.frames_integrated), s.opt.gate);
    }
    if (!g.open && !force) throw Error(ErrorKind::invalid_state, "cannot finish yet: " + g.message);
    (void)output_mesh_format(output, s.opt.extraction, bool(s.opt.color));  // an unknown extension fails here, still scanning
    box = *s.box;
    ScanState st;
    st.box = box;
    st.progress = 0;
    s.transition(ScanPhase::processing, std::move(st));
  }
  // Processing: only this thread touches the integrator now (everyone else sees "processing").
  auto fail = [&](const std::string& message) {
    std::lock_guard<std::mutex> lk(s.work);
    s.release_volume();
    ScanState st;
    st.box = box;
    st.message = message;
    s.transition(ScanPhase::failed, std::move(st));
  };
  try {
    const TsdfVolume& volume = s.integrator->volume();
    // Processing in its real stages (the same steps as finish_volume), each reported:
    //   extracting the surface 0.05 -> 0.6, measuring the object 0.65, to the output frame 0.7,
    //   checking printability 0.85, writing 0.95, complete 1.
    auto progress = [&](double p) {
      ScanState st;
      st.phase = ScanPhase::processing;
      st.box = box;
      st.progress = p;
      s.emit(ScanPhase::processing, std::move(st));
    };
    FinishReport fr;
    const MeshFormat fmt = output_mesh_format(output, s.opt.extraction, bool(s.opt.color));
    progress(0.05);
    const auto t0 = Clock::now();
    ExtractResult ex = extract_surface(volume, s.opt.extraction, s.opt.device);
    fr.extract_s = std::chrono::duration<double>(Clock::now() - t0).count();
    fr.extraction = ex.stats;
    fr.device = to_string(extraction_device(s.opt.device));
    {
      // The volume is not needed past the extraction: freed before the mesh is transformed,
      // checked and written, so those never hold memory next to it.
      std::lock_guard<std::mutex> lk(s.work);
      s.release_volume();
    }
    progress(0.6);
    // The object as reconstructed, in the box frame (the volume's): what the orbit showed of
    // its extent, including the back the box fit could only bound.
    std::optional<ScanBox> measured;
    if (!ex.mesh.positions.empty()) {
      Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
      for (const Vec3f& q : ex.mesh.positions)
        for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], double(q[a])), hi[a] = std::max(hi[a], double(q[a]));
      ScanBox m;
      m.T_world_box.R = box.T_world_box.R;
      m.T_world_box.t = box.T_world_box * Vec3d{0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y), 0.0};
      m.size_m = {hi.x - lo.x, hi.y - lo.y, hi.z};
      measured = m;
    }
    {
      std::lock_guard<std::mutex> lk(s.snap);
      s.measured_pub = measured;
    }
    progress(0.65);
    Mesh mesh = pipeline_detail::colored_by_evidence(std::move(ex));
    if (s.opt.color) {
      const auto tc = Clock::now();
      fr.color = s.opt.color(mesh, box.T_world_box);
      fr.color_s = std::chrono::duration<double>(Clock::now() - tc).count();
    }
    const auto t1 = Clock::now();
    const Mesh out = pipeline_detail::to_output_frame(std::move(mesh), s.opt.world_frame, box.T_world_box, Vec3d{0, 0, 1});
    progress(0.7);
    pipeline_detail::write_verified_mesh(output, out, fmt);  // checked while written
    fr.write_s = std::chrono::duration<double>(Clock::now() - t1).count();
    fr.vertices = out.positions.size();
    fr.triangles = out.triangles.size();
    progress(0.95);
    std::lock_guard<std::mutex> lk(s.work);
    s.release_volume();
    {
      std::lock_guard<std::mutex> lk2(s.snap);
      s.finish_pub = fr;
    }
    ScanState st;
    st.box = box;
    st.progress = 1;
    st.output = output;
    s.transition(ScanPhase::complete, std::move(st));
    return output;
  } catch (const Error& e) {
    fail(e.what());
    throw;
  } catch (const std::bad_alloc&) {
    fail("out of memory while processing: try a coarser voxel size or a smaller box");
    throw;
  } catch (const std::exception& e) {
    fail(std::string("processing failed: ") + e.what());
    throw;
  }
}

void ScanSession::cancel() {
  Impl& s = *impl_;
  s.check_not_in_callback("cancel()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::placing_box && s.phase != ScanPhase::scanning)
    throw bad_state("cancel()", s.phase, "placing_box or scanning");
  s.release_volume();
  s.window.clear();
  s.fit.reset();
  ScanState st;
  st.message = "cancelled";
  s.transition(ScanPhase::idle, std::move(st));
}

void ScanSession::abort(const std::string& message) {
  Impl& s = *impl_;
  s.check_not_in_callback("abort()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::placing_box && s.phase != ScanPhase::scanning)
    throw bad_state("abort()", s.phase, "placing_box or scanning");
  s.release_volume();
  s.window.clear();
  ScanState st;
  st.message = message.empty() ? "aborted" : message;
  st.box = s.box;
  s.transition(ScanPhase::failed, std::move(st));
}

void ScanSession::reset() {
  Impl& s = *impl_;
  s.check_not_in_callback("reset()");
  std::lock_guard<std::mutex> lk(s.work);
  if (s.phase != ScanPhase::complete && s.phase != ScanPhase::failed)
    throw bad_state("reset()", s.phase, "complete or failed");
  s.release_volume();
  s.window.clear();
  s.fit.reset();
  s.box.reset();
  s.transition(ScanPhase::idle, ScanState{});
}

ScanState ScanSession::state() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->state;
}

Coverage ScanSession::coverage() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->cov;
}

GateStatus ScanSession::gate() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return evaluate_gate(impl_->cov, int(impl_->stats.frames_integrated), impl_->opt.gate);
}

SessionStats ScanSession::stats() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->stats;
}

std::vector<SessionEvent> ScanSession::events() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->events;
}

std::optional<BoxFit> ScanSession::box_fit() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->fit_pub;
}

std::optional<VolumeGeometry> ScanSession::volume_geometry() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->geom_pub;
}

std::optional<ScanBox> ScanSession::measured_object() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->measured_pub;
}

std::optional<FinishReport> ScanSession::finish_report() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->finish_pub;
}

std::map<std::size_t, Rigid3d> ScanSession::fused_poses() const {
  std::lock_guard<std::mutex> lk(impl_->snap);
  return impl_->fused_poses;
}

std::string ScanSession::report_json() const {
  using json = nlohmann::ordered_json;
  const Impl& s = *impl_;
  std::lock_guard<std::mutex> lk(s.snap);
  json j;
  j["phase"] = to_string(s.state.phase);
  if (!s.state.message.empty()) j["message"] = s.state.message;
  if (s.state.phase == ScanPhase::complete) j["output"] = s.state.output.string();

  if (s.state.box) {
    json b = session_detail::box_json(*s.state.box);
    const Box3d wb = world_bounds(*s.state.box);
    b["world_bounds"] = {{"min", {wb.min.x, wb.min.y, wb.min.z}}, {"max", {wb.max.x, wb.max.y, wb.max.z}}};
    b["source"] = s.box_source.empty() ? "proposed" : s.box_source;
    j["box"] = b;
  }
  if (s.fit_pub) {
    const BoxFit& f = *s.fit_pub;
    json fj;
    fj["plane"] = {{"normal_world", {f.plane.normal_world.x, f.plane.normal_world.y, f.plane.normal_world.z}},
                   {"offset_m", f.plane.offset_m},
                   {"inliers", f.plane.inliers},
                   {"rms_m", f.plane.rms_m}};
    fj["up_world"] = {f.up_world.x, f.up_world.y, f.up_world.z};
    fj["gravity_known"] = f.gravity_known;
    fj["object_box"] = session_detail::box_json(f.object_box);
    fj["frames_used"] = f.frames_used;
    fj["points"] = f.points;
    fj["object_points"] = f.object_points;
    fj["points_inconsistent"] = f.points_inconsistent;
    fj["view_span_deg"] = f.view_span_deg;
    fj["hidden_side_completed"] = f.hidden_side_completed;
    j["box_fit"] = fj;
  }
  if (s.measured_pub) {
    // The object as reconstructed (after the orbit): a box standing on the same plane, tight
    // around the mesh. The fitted box can only bound the object's back from the first frames.
    json m = session_detail::box_json(*s.measured_pub);
    const Box3d wb = world_bounds(*s.measured_pub);
    m["world_bounds"] = {{"min", {wb.min.x, wb.min.y, wb.min.z}}, {"max", {wb.max.x, wb.max.y, wb.max.z}}};
    j["object_measured"] = m;
  }
  if (s.geom_pub) {
    const VolumeGeometry& g = *s.geom_pub;
    j["volume"] = {{"frame", "box"},
                   {"origin_m", {g.origin_m.x, g.origin_m.y, g.origin_m.z}},
                   {"voxel_size_m", g.voxel_size_m},
                   {"dims", {g.nx, g.ny, g.nz}},
                   {"bytes", g.bytes()}};
  }

  json cov;
  cov["sectors"] = s.cov.sectors;
  if (s.cov.origin_deg) cov["sector_1_center_deg"] = *s.cov.origin_deg;
  json sectors = json::array();
  for (int k = 0; k < s.cov.sectors; ++k) {
    json e;
    e["sector"] = k + 1;
    if (s.cov.origin_deg) {
      double c = std::fmod(*s.cov.origin_deg + 360.0 * k / s.cov.sectors, 360.0);
      if (c < 0) c += 360;
      e["center_deg"] = c;
    }
    e["frames"] = s.cov.sector_frames[std::size_t(k)];
    sectors.push_back(e);
  }
  cov["per_sector"] = sectors;
  json bands = json::array();
  for (std::size_t b = 0; b < s.cov.band_frames.size(); ++b)
    bands.push_back({{"band", band_name(int(b), s.cov.band_edges_deg)}, {"frames", s.cov.band_frames[b]}});
  cov["per_band"] = bands;
  j["coverage"] = cov;

  const GateStatus g = evaluate_gate(s.cov, int(s.stats.frames_integrated), s.opt.gate);
  json gj;
  gj["open"] = g.open;
  gj["missing_sectors"] = g.missing_sectors;
  gj["frames"] = g.frames;
  gj["frames_needed"] = g.frames_needed;
  gj["bands_seen"] = g.bands_seen;
  gj["bands_needed"] = g.bands_needed;
  if (!g.message.empty()) gj["message"] = g.message;
  if (!g.note.empty()) gj["note"] = g.note;
  if (s.gate_open_frame_index) {
    gj["opened_at_frame_index"] = *s.gate_open_frame_index;
    gj["opened_at_frames"] = s.gate_open_frames;
  }
  j["gate"] = gj;

  j["frames"] = {{"received", s.stats.frames_received},
                 {"ignored", s.stats.frames_ignored},
                 {"thinned", s.stats.frames_thinned},
                 {"fit", s.stats.frames_fit},
                 {"integrated", s.stats.frames_integrated},
                 {"too_little_of_box", s.stats.frames_too_little_of_box},
                 {"rejected", s.stats.frames_rejected}};
  if (s.opt.refine_poses)
    j["pose_refinement"] = {{"frames_refined", s.stats.frames_pose_refined},
                            {"mean_correction_mm", 1e3 * s.stats.mean_pose_correction_m},
                            {"max_correction_mm", 1e3 * s.stats.max_pose_correction_m}};
  json fl = json::array();
  for (const FrameLog& l : s.log) {
    json e;
    e["index"] = l.index;
    e["name"] = l.name;
    e["t"] = l.t;
    e["outcome"] = to_string(l.outcome);
    if (l.outcome != FrameOutcome::fit) e["seen_fraction"] = l.seen_fraction;
    if (l.sector >= 0) e["sector"] = l.sector + 1;
    if (l.band >= 0) e["band"] = l.band;
    fl.push_back(e);
  }
  j["frame_log"] = fl;

  json tl = json::array();
  for (const SessionEvent& e : s.events)
    if (e.sequence == 0 || e.from != e.state.phase) tl.push_back({{"phase", to_string(e.state.phase)}, {"t", e.time_s}});
  j["timeline"] = tl;

  if (s.finish_pub) {
    const FinishReport& r = *s.finish_pub;
    j["mesh"] = {{"vertices", r.vertices},
                 {"triangles", r.triangles},
                 {"area_m2", r.extraction.area_m2},
                 {"flat_base_m2", r.extraction.area_base_m2},
                 {"closed_against_unobserved_m2", r.extraction.area_closed_unobserved_m2},
                 {"inferred_m2", r.extraction.area_inferred_m2},
                 {"components_kept", r.extraction.components_kept},
                 {"components_dropped", r.extraction.components_dropped},
                 {"extract_s", r.extract_s},
                 {"write_s", r.write_s},
                 {"device", r.device}};
    if (r.color) {
      j["color"] = color_detail::color_stats_json(*r.color);
      j["color"]["color_s"] = r.color_s;
    }
  }
  return j.dump(2);
}

}  // namespace scanforge
