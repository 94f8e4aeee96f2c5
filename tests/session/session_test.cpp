// The scan session: phases and transitions (legal and illegal), cadence, coverage counting
// against an independent oracle, the gate opening exactly when it should, partial orbits, and
// the processing step writing a printable mesh.
#include <gtest/gtest.h>

#include <map>

#include <chrono>
#include <cmath>
#include <mutex>
#include <nlohmann/json.hpp>
#include <numeric>
#include <thread>

#include "common/pose_error.hpp"
#include "common/test_util.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/session.hpp"
#include "session/scene_fixture.hpp"

namespace {
using namespace scanforge;
using sftest::Scene;

/// An orbit capture of the analytic scene: 150 frames at 10 Hz over one turn (like the
/// simulator's), timestamps from 100 s.
struct Orbit {
  Scene scene;
  std::vector<Rigid3d> poses;
  explicit Orbit(int n = 150, double elevation = 27, bool cylinder = true) {
    scene.cylinder = cylinder;
    poses = sftest::orbit(scene.base + Vec3d{0, 0.5 * scene.height, 0}, 0.45, elevation, n, 0, 360);
  }
  Frame frame(std::size_t i, double dt = 0.1) const {
    return sftest::render(scene, poses[i], sftest::iphone_depth_K(), i, 100.0 + dt * double(i));
  }
};

SessionOptions fast_options() {
  SessionOptions o;
  o.world_up = Vec3d{0, 1, 0};
  o.device = Device::cpu;
  o.voxel_size_m = 0.004;  // keeps the tests fast; the default 2 mm is exercised by the CLI test
  return o;
}

/// A box around the analytic object, for sessions that skip the fit.
ScanBox given_box(const Scene& s) {
  ScanBox b;
  b.T_world_box.R.m[0][0] = 1, b.T_world_box.R.m[0][1] = 0, b.T_world_box.R.m[0][2] = 0;
  b.T_world_box.R.m[1][0] = 0, b.T_world_box.R.m[1][1] = 0, b.T_world_box.R.m[1][2] = 1;
  b.T_world_box.R.m[2][0] = 0, b.T_world_box.R.m[2][1] = -1, b.T_world_box.R.m[2][2] = 0;  // box +Z = world +Y
  b.T_world_box.t = s.base;
  b.size_m = {0.26, 0.26, s.height + 0.03};
  return b;
}

/// Expected 0-based sector of a camera: nearest sector centre to its bearing (an independent
/// formulation of the documented rule).
int oracle_sector(const ScanBox& box, const Rigid3d& pose, double origin_rad, int n) {
  const Vec3d c = box.T_world_box.inverse() * pose.t;
  double d = std::atan2(c.y, c.x) - origin_rad;
  while (d < 0) d += 2 * sftest::kPi;
  while (d >= 2 * sftest::kPi) d -= 2 * sftest::kPi;
  return int(std::lround(d / (2 * sftest::kPi / n))) % n;
}

double bearing_of(const ScanBox& box, const Rigid3d& pose) {
  const Vec3d c = box.T_world_box.inverse() * pose.t;
  return std::atan2(c.y, c.x);
}

std::string expected_message(const std::vector<int>& counts, int frames, int needed) {
  std::vector<int> missing;
  for (std::size_t k = 0; k < counts.size(); ++k)
    if (counts[k] == 0) missing.push_back(int(k) + 1);
  std::string s;
  if (missing.empty()) {
    s = "all " + std::to_string(counts.size()) + " sectors seen";
  } else {
    s = missing.size() == 1 ? "sector " : "sectors ";
    s += format_sector_runs(missing) + " of " + std::to_string(counts.size()) + " not yet seen";
  }
  return s + "; " + std::to_string(frames) + " of " + std::to_string(needed) + " frames";
}

TEST(Session, FullScanOpensTheGateExactlyWhenCoverageAndCountAreMet) {
  sftest::TempDir tmp("sf-session");
  Orbit orbit;
  std::vector<SessionEvent> seen;
  std::mutex mx;
  ScanSession session(fast_options(), [&](const SessionEvent& e) {
    std::lock_guard<std::mutex> lk(mx);
    seen.push_back(e);
  });
  EXPECT_EQ(session.state().phase, ScanPhase::idle);
  session.start();
  EXPECT_EQ(session.state().phase, ScanPhase::placing_box);
  std::size_t i = 0;
  for (; i < orbit.poses.size() && !session.state().box; ++i) {
    FrameResult r = session.add_frame(orbit.frame(i));
    EXPECT_EQ(r.outcome, FrameOutcome::fit);
  }
  ASSERT_TRUE(session.state().box) << session.state().message;
  EXPECT_EQ(i, 5u);  // fit_frames
  session.confirm_box();
  ASSERT_EQ(session.state().phase, ScanPhase::scanning);
  const ScanBox box = *session.state().box;
  // The fitted box encloses the object and stands on the table.
  for (const Vec3d& p : sftest::object_samples(orbit.scene)) EXPECT_TRUE(contains(box, p, 0.002));
  EXPECT_NEAR(box.T_world_box.t.y, orbit.scene.table_y, 0.002);

  std::vector<int> counts(12, 0);
  int frames = 0;
  std::optional<double> origin;
  bool opened = false;
  for (; i < orbit.poses.size(); ++i) {
    FrameResult r = session.add_frame(orbit.frame(i));
    ASSERT_NE(r.outcome, FrameOutcome::thinned) << "10 Hz frames are all due";
    if (r.outcome == FrameOutcome::integrated) {
      if (!origin) origin = bearing_of(box, orbit.poses[i]);
      const int k = oracle_sector(box, orbit.poses[i], *origin, 12);
      EXPECT_EQ(r.sector, k) << "frame " << i;
      counts[std::size_t(k)]++;
      ++frames;
      EXPECT_GT(r.voxels_updated, 0u);
    }
    bool all = std::all_of(counts.begin(), counts.end(), [](int c) { return c > 0; });
    const bool expect_open = all && frames >= 60;
    GateStatus g = session.gate();
    ASSERT_EQ(g.open, expect_open) << "frame " << i << ": " << g.message;
    if (!g.open) {
      EXPECT_EQ(g.message, expected_message(counts, frames, 60));
    }
    if (g.open) {
      opened = true;
      break;
    }
  }
  ASSERT_TRUE(opened);
  EXPECT_EQ(session.stats().frames_integrated, std::size_t(frames));
  // All around at one height: a one-height note.
  EXPECT_NE(session.gate().note.find("one height"), std::string::npos);

  const auto out = tmp / "scan.stl";
  EXPECT_EQ(session.finish(out), out);
  ScanState st = session.state();
  EXPECT_EQ(st.phase, ScanPhase::complete);
  EXPECT_EQ(st.output, out);
  EXPECT_EQ(st.progress, 1.0);
  MeshCheckReport chk = check_mesh(read_mesh(out));
  EXPECT_TRUE(chk.printable);
  ASSERT_TRUE(session.finish_report());
  EXPECT_GT(session.finish_report()->extraction.area_base_m2, 0) << "a flat base on the box's bottom face";
  // The mesh (printer frame, mm, resting on z = 0) is about the object's size.
  Mesh m = read_mesh(out);
  double zmax = 0;
  for (const Vec3f& p : m.positions) zmax = std::max(zmax, double(p.z));
  EXPECT_NEAR(zmax, 1000 * orbit.scene.height, 8.0);

  // The event stream: the paper's phase order, progress monotone from 0 to 1, sequence dense.
  std::vector<ScanPhase> phases;
  double last_progress = -1;
  for (std::size_t k = 0; k < seen.size(); ++k) {
    EXPECT_EQ(seen[k].sequence, k);
    if (k) {
      EXPECT_GE(seen[k].time_s, seen[k - 1].time_s);
    }
    if (phases.empty() || phases.back() != seen[k].state.phase) phases.push_back(seen[k].state.phase);
    if (seen[k].state.phase == ScanPhase::processing || seen[k].state.phase == ScanPhase::complete) {
      EXPECT_GE(seen[k].state.progress, last_progress);
      last_progress = seen[k].state.progress;
    }
  }
  EXPECT_EQ(phases, (std::vector<ScanPhase>{ScanPhase::placing_box, ScanPhase::scanning, ScanPhase::processing,
                                            ScanPhase::complete}));
  EXPECT_EQ(last_progress, 1.0);
  EXPECT_EQ(session.events().size(), seen.size());

  // The report holds what the issue asks for.
  auto j = nlohmann::json::parse(session.report_json());
  EXPECT_EQ(j["phase"], "complete");
  EXPECT_EQ(j["frames"]["integrated"], frames);
  EXPECT_EQ(j["coverage"]["per_sector"].size(), 12u);
  EXPECT_EQ(j["coverage"]["per_band"].size(), 3u);
  EXPECT_EQ(j["gate"]["opened_at_frame_index"], i);
  EXPECT_EQ(j["gate"]["opened_at_frames"], frames);
  EXPECT_EQ(j["box"]["source"], "fitted");
  EXPECT_EQ(j["timeline"].size(), 4u);
  EXPECT_EQ(j["timeline"][3]["phase"], "complete");
  EXPECT_TRUE(j["mesh"]["triangles"].get<int>() > 0);
}

TEST(Session, PartialOrbitReportsTheMissingSectorsExactly) {
  Orbit orbit;
  ScanSession session(fast_options());
  session.start();
  std::size_t i = 0;
  for (; i < 5; ++i) session.add_frame(orbit.frame(i));
  session.confirm_box();
  const ScanBox box = *session.state().box;
  std::vector<int> counts(12, 0);
  int frames = 0;
  std::optional<double> origin;
  for (; i < 75; ++i) {  // half of the orbit only
    FrameResult r = session.add_frame(orbit.frame(i));
    if (r.outcome != FrameOutcome::integrated) continue;
    if (!origin) origin = bearing_of(box, orbit.poses[i]);
    counts[std::size_t(oracle_sector(box, orbit.poses[i], *origin, 12))]++;
    ++frames;
  }
  GateStatus g = session.gate();
  EXPECT_FALSE(g.open);
  EXPECT_EQ(g.message, expected_message(counts, frames, 60));
  // Half a turn seen (about 170 degrees from the first scanning frame): 5 or 6 sectors missing,
  // one contiguous run on the far side.
  EXPECT_GE(g.missing_sectors.size(), 5u);
  EXPECT_LE(g.missing_sectors.size(), 6u);
  for (std::size_t k = 1; k < g.missing_sectors.size(); ++k)
    EXPECT_EQ(g.missing_sectors[k], g.missing_sectors[k - 1] + 1);
  // finish refuses with that message and leaves the session scanning.
  try {
    session.finish("/nonexistent/x.stl");
    ADD_FAILURE() << "finish should refuse";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_state);
    EXPECT_EQ(std::string(e.what()), "cannot finish yet: " + g.message);
  }
  EXPECT_EQ(session.state().phase, ScanPhase::scanning);
  // Forcing meshes what was seen.
  sftest::TempDir tmp("sf-session");
  session.finish(tmp / "half.ply", true);
  EXPECT_EQ(session.state().phase, ScanPhase::complete);
  EXPECT_TRUE(check_mesh(read_mesh(tmp / "half.ply")).printable);
}

TEST(Session, FramesThatSeeTooLittleOfTheBoxDoNotCount) {
  Orbit orbit;
  ScanSession session(fast_options());
  session.start();
  session.confirm_box(given_box(orbit.scene));
  // Aimed at the far end of the table: the box is out of view.
  Frame away = sftest::render(orbit.scene, sftest::look_at({0, 1.0, 0.3}, {1.0, 0.75, 0.3}),
                              sftest::iphone_depth_K(), 0, 1.0);
  FrameResult r = session.add_frame(away);
  EXPECT_EQ(r.outcome, FrameOutcome::too_little_of_box);
  EXPECT_LT(r.seen_fraction, 0.05);
  // No depth at all.
  Frame blank = orbit.frame(10);
  blank.timestamp_s = 2.0;
  std::fill(blank.depth_m.begin(), blank.depth_m.end(), 0.0f);
  EXPECT_EQ(session.add_frame(blank).outcome, FrameOutcome::too_little_of_box);
  // A good frame counts.
  Frame good = orbit.frame(20);
  good.timestamp_s = 3.0;
  r = session.add_frame(good);
  EXPECT_EQ(r.outcome, FrameOutcome::integrated);
  EXPECT_GT(r.seen_fraction, 0.1);
  SessionStats s = session.stats();
  EXPECT_EQ(s.frames_too_little_of_box, 2u);
  EXPECT_EQ(s.frames_integrated, 1u);
  Coverage c = session.coverage();
  EXPECT_EQ(std::accumulate(c.sector_frames.begin(), c.sector_frames.end(), 0), 1);
  EXPECT_EQ(c.sector_frames[0], 1);  // sector 1 is centred on the first counted frame
}

TEST(Session, CadenceThinsFasterFramesByTimestamp) {
  Orbit orbit;
  ScanSession session(fast_options());
  session.start();
  session.confirm_box(given_box(orbit.scene));
  Frame f = orbit.frame(0);
  int integrated = 0, thinned = 0;
  for (int k = 0; k < 120; ++k) {  // 60 Hz for 2 s, with +-1 ms jitter
    f.timestamp_s = 50.0 + k / 60.0 + ((k % 3) - 1) * 0.001;
    FrameResult r = session.add_frame(f);
    integrated += r.outcome == FrameOutcome::integrated;
    thinned += r.outcome == FrameOutcome::thinned;
  }
  EXPECT_EQ(integrated, 20);  // every 6th: 10 Hz
  EXPECT_EQ(thinned, 100);
  EXPECT_EQ(session.stats().frames_thinned, 100u);
  EXPECT_EQ(session.stats().frames_received, 120u);

  // Without timestamps the wall clock decides: a burst is thinned to one frame.
  ScanSession wall(fast_options());
  wall.start();
  wall.confirm_box(given_box(orbit.scene));
  f.timestamp_s = std::numeric_limits<double>::quiet_NaN();
  int accepted = 0;
  auto t0 = std::chrono::steady_clock::now();
  for (int k = 0; k < 5; ++k) accepted += wall.add_frame(f).outcome != FrameOutcome::thinned;
  if (std::chrono::steady_clock::now() - t0 < std::chrono::milliseconds(90)) {
    EXPECT_EQ(accepted, 1);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(110));
  EXPECT_NE(wall.add_frame(f).outcome, FrameOutcome::thinned);

  // Interval 0: every frame is due.
  SessionOptions o = fast_options();
  o.min_interval_s = 0;
  ScanSession all(o);
  all.start();
  all.confirm_box(given_box(orbit.scene));
  f.timestamp_s = 7.0;
  for (int k = 0; k < 3; ++k) EXPECT_NE(all.add_frame(f).outcome, FrameOutcome::thinned);
}

// ---- Transitions -----------------------------------------------------------------------------

enum class Op { start, confirm_proposal, confirm_given, finish, cancel, abort, reset };
const char* op_name(Op o) {
  switch (o) {
    case Op::start: return "start";
    case Op::confirm_proposal: return "confirm_box()";
    case Op::confirm_given: return "confirm_box(box)";
    case Op::finish: return "finish";
    case Op::cancel: return "cancel";
    case Op::abort: return "abort";
    case Op::reset: return "reset";
  }
  return "?";
}

struct Harness {
  Orbit orbit{40};
  sftest::TempDir tmp{"sf-trans"};
  std::unique_ptr<ScanSession> make(ScanPhase phase) {
    auto s = std::make_unique<ScanSession>(fast_options());
    if (phase == ScanPhase::idle) return s;
    s->start();
    if (phase == ScanPhase::placing_box) return s;
    if (phase == ScanPhase::failed) {
      s->abort("test failure");
      return s;
    }
    s->confirm_box(given_box(orbit.scene));
    if (phase == ScanPhase::scanning) return s;
    for (std::size_t i = 0; i < orbit.poses.size(); ++i) s->add_frame(orbit.frame(i));
    s->finish(tmp / "t.stl", true);
    EXPECT_EQ(s->state().phase, ScanPhase::complete);
    return s;
  }
  void apply(ScanSession& s, Op op) {
    switch (op) {
      case Op::start: s.start(); break;
      case Op::confirm_proposal: s.confirm_box(); break;
      case Op::confirm_given: s.confirm_box(given_box(orbit.scene)); break;
      case Op::finish: s.finish(tmp / "f.stl", true); break;
      case Op::cancel: s.cancel(); break;
      case Op::abort: s.abort("why"); break;
      case Op::reset: s.reset(); break;
    }
  }
};

TEST(SessionTransitions, EveryLegalAndIllegalTransition) {
  Harness h;
  const ScanPhase phases[] = {ScanPhase::idle, ScanPhase::placing_box, ScanPhase::scanning, ScanPhase::complete,
                              ScanPhase::failed};
  const Op ops[] = {Op::start, Op::confirm_proposal, Op::confirm_given, Op::finish, Op::cancel, Op::abort, Op::reset};
  // Expected phase after a legal op; nullopt = must be rejected with invalid_state.
  auto expect = [](ScanPhase p, Op op) -> std::optional<ScanPhase> {
    switch (p) {
      case ScanPhase::idle: return op == Op::start ? std::optional(ScanPhase::placing_box) : std::nullopt;
      case ScanPhase::placing_box:
        if (op == Op::confirm_given) return ScanPhase::scanning;
        if (op == Op::cancel) return ScanPhase::idle;
        if (op == Op::abort) return ScanPhase::failed;
        return std::nullopt;  // confirm_box() too: no proposal without frames
      case ScanPhase::scanning:
        if (op == Op::finish) return ScanPhase::failed;  // forced with nothing integrated: no surface
        if (op == Op::cancel) return ScanPhase::idle;
        if (op == Op::abort) return ScanPhase::failed;
        return std::nullopt;
      case ScanPhase::complete:
      case ScanPhase::failed: return op == Op::reset ? std::optional(ScanPhase::idle) : std::nullopt;
      default: return std::nullopt;
    }
  };
  std::unique_ptr<ScanSession> complete = h.make(ScanPhase::complete);  // built once: it integrates
  for (ScanPhase p : phases)
    for (Op op : ops) {
      SCOPED_TRACE(std::string(to_string(p)) + " + " + op_name(op));
      std::unique_ptr<ScanSession> s = p == ScanPhase::complete && expect(p, op) ? h.make(p)
                                       : p == ScanPhase::complete              ? nullptr
                                                                               : h.make(p);
      ScanSession& ref = s ? *s : *complete;
      ASSERT_EQ(ref.state().phase, p);
      const std::size_t events_before = ref.events().size();
      const auto want = expect(p, op);
      if (want) {
        try {
          h.apply(ref, op);
        } catch (const Error& e) {
          // The forced finish of an empty volume fails in processing: reported and rethrown.
          EXPECT_TRUE(p == ScanPhase::scanning && op == Op::finish) << e.what();
          EXPECT_EQ(e.kind(), ErrorKind::no_surface) << e.what();
        }
        EXPECT_EQ(ref.state().phase, *want);
        EXPECT_GT(ref.events().size(), events_before);
        EXPECT_EQ(ref.events().back().state.phase, *want);
      } else {
        try {
          h.apply(ref, op);
          ADD_FAILURE() << "accepted";
        } catch (const Error& e) {
          EXPECT_EQ(e.kind(), ErrorKind::invalid_state) << e.what();
        }
        EXPECT_EQ(ref.state().phase, p) << "a rejected call changes nothing";
        EXPECT_EQ(ref.events().size(), events_before) << "and emits nothing";
      }
    }
  // Frames outside placing/scanning are ignored, not errors.
  EXPECT_EQ(complete->add_frame(h.orbit.frame(0)).outcome, FrameOutcome::ignored);
  ScanSession idle(fast_options());
  EXPECT_EQ(idle.add_frame(h.orbit.frame(0)).outcome, FrameOutcome::ignored);
  EXPECT_EQ(idle.stats().frames_ignored, 1u);
}

TEST(SessionTransitions, ProcessingRejectsEverythingFromOtherThreads) {
  Harness h;
  std::vector<std::string> results;
  std::unique_ptr<ScanSession> s;
  bool probed = false;
  auto probe = [&](const SessionEvent& e) {
    if (e.state.phase != ScanPhase::processing || e.from != ScanPhase::processing || probed) return;
    probed = true;  // the progress update, delivered outside the operation lock
    std::thread other([&] {
      for (Op op : {Op::start, Op::confirm_given, Op::finish, Op::cancel, Op::abort, Op::reset}) {
        try {
          h.apply(*s, op);
          results.push_back(std::string(op_name(op)) + ": accepted");
        } catch (const Error& err) {
          results.push_back(err.kind() == ErrorKind::invalid_state ? "rejected" : err.what());
        }
      }
      results.push_back(to_string(s->add_frame(h.orbit.frame(1)).outcome));
      results.push_back(to_string(s->state().phase));
    });
    other.join();
  };
  s = std::make_unique<ScanSession>(fast_options(), probe);
  s->start();
  s->confirm_box(given_box(h.orbit.scene));
  for (std::size_t i = 0; i < 20; ++i) s->add_frame(h.orbit.frame(i));
  s->finish(h.tmp / "p.stl", true);
  EXPECT_TRUE(probed);
  EXPECT_EQ(results, (std::vector<std::string>{"rejected", "rejected", "rejected", "rejected", "rejected", "rejected",
                                               "ignored", "processing"}));
  EXPECT_EQ(s->state().phase, ScanPhase::complete);
}

TEST(SessionTransitions, CallbackCannotReenterMutatingCalls) {
  Orbit orbit(10);
  std::string msg;
  ScanSession* self = nullptr;
  ScanSession s(fast_options(), [&](const SessionEvent& e) {
    if (e.state.phase != ScanPhase::placing_box || !msg.empty()) return;
    EXPECT_EQ(self->state().phase, ScanPhase::placing_box);  // reading is fine
    try {
      self->cancel();
    } catch (const Error& err) {
      msg = err.what();
    }
  });
  self = &s;
  s.start();
  EXPECT_NE(msg.find("called from inside the session's event callback"), std::string::npos) << msg;
  EXPECT_EQ(s.state().phase, ScanPhase::placing_box);
}

TEST(SessionTransitions, CancelAndRestart) {
  Orbit orbit;
  ScanSession s(fast_options());
  s.start();
  s.confirm_box(given_box(orbit.scene));
  for (std::size_t i = 0; i < 10; ++i) s.add_frame(orbit.frame(i));
  EXPECT_GT(s.stats().frames_integrated, 0u);
  s.cancel();
  EXPECT_EQ(s.state().phase, ScanPhase::idle);
  EXPECT_EQ(s.state().message, "cancelled");
  s.start();
  EXPECT_EQ(s.stats().frames_integrated, 0u);
  Coverage c = s.coverage();
  EXPECT_EQ(std::accumulate(c.sector_frames.begin(), c.sector_frames.end(), 0), 0);
  EXPECT_FALSE(c.origin_deg);
}

TEST(SessionTransitions, ConfirmWithoutProposalSaysWhy) {
  Orbit orbit;
  ScanSession s(fast_options());
  s.start();
  s.add_frame(orbit.frame(0));
  try {
    s.confirm_box();
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_state);
    EXPECT_EQ(std::string(e.what()), "scan session: no box to confirm yet: fitting the box: 1 of 5 frames");
  }
  // A scene with nothing to fit: the proposal's absence carries the fit's message.
  Frame blank = orbit.frame(1);
  std::fill(blank.depth_m.begin(), blank.depth_m.end(), 0.0f);
  for (int k = 0; k < 5; ++k) {
    blank.timestamp_s = 200 + k;
    s.add_frame(blank);
  }
  EXPECT_FALSE(s.state().box);
  EXPECT_NE(s.state().message.find("no support plane found in the last 5 frames"), std::string::npos)
      << s.state().message;
}

TEST(Session, InvalidFramesAreRejectedNamingTheFrame) {
  Orbit orbit;
  ScanSession s(fast_options());
  s.start();
  Frame f = orbit.frame(3);
  f.name = "000003";
  f.depth_m.resize(10);
  try {
    s.add_frame(f);
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
    EXPECT_NE(std::string(e.what()).find("frame 000003"), std::string::npos) << e.what();
  }
  EXPECT_EQ(s.stats().frames_rejected, 1u);
  EXPECT_EQ(s.state().phase, ScanPhase::placing_box);
  // The rejected frame did not consume the cadence slot.
  EXPECT_EQ(s.add_frame(orbit.frame(3)).outcome, FrameOutcome::fit);
}

TEST(Session, VolumeIsAlignedWithTheBox) {
  Orbit orbit;
  SessionOptions o = fast_options();
  ScanSession s(o);
  s.start();
  const ScanBox b = given_box(orbit.scene);
  s.confirm_box(b);
  auto g = s.volume_geometry();
  ASSERT_TRUE(g);
  EXPECT_EQ(g->voxel_size_m, o.voxel_size_m);
  EXPECT_DOUBLE_EQ(g->origin_m.z, o.base_clearance_m);
  EXPECT_GE((g->nz - 1) * g->voxel_size_m + g->origin_m.z, b.size_m.z - 1e-9);
  EXPECT_LE(g->origin_m.x, -0.5 * b.size_m.x + 1e-9);
  // An oversized box against a small memory limit is refused and the session stays placing.
  SessionOptions small = fast_options();
  small.limits.max_volume_bytes = 1 << 20;
  ScanSession t(small);
  t.start();
  EXPECT_THROW(t.confirm_box(b), Error);
  EXPECT_EQ(t.state().phase, ScanPhase::placing_box);
}

TEST(Session, RefinePosesRecoversAJumpInTheReportedTrajectory) {
  // The reported poses are exact for the first 20 frames, then 10 mm off along x (a tracking
  // glitch). Aligned to the model fused so far, the frames after the jump are fused where they
  // belong; without refinement they are fused 10 mm off.
  Orbit orbit(60, 27, /*cylinder=*/false);  // a yawed box: every direction constrained
  const Vec3d jump{0.01, 0, 0};
  auto run = [&](bool refine, std::map<std::size_t, Rigid3d>& fused, SessionStats& stats) {
    SessionOptions o = fast_options();
    o.refine_poses = refine;
    ScanSession s(o);
    s.start();
    s.confirm_box(given_box(orbit.scene));
    for (std::size_t i = 0; i < orbit.poses.size(); ++i) {
      Frame f = orbit.frame(i);
      if (i >= 20) f.T_world_camera.t = f.T_world_camera.t + jump;
      s.add_frame(f);
    }
    fused = s.fused_poses();
    stats = s.stats();
  };
  std::map<std::size_t, Rigid3d> fused, fused_plain;
  SessionStats st, st_plain;
  run(false, fused_plain, st_plain);
  EXPECT_TRUE(fused_plain.empty()) << "no refinement, no poses of its own";
  EXPECT_EQ(st_plain.frames_pose_refined, 0u);
  run(true, fused, st);
  ASSERT_EQ(fused.size(), st.frames_integrated);
  EXPECT_GT(st.frames_pose_refined, st.frames_integrated / 2);
  // How far a pose puts the frame's own object points from where the true pose puts them (a
  // rotation about the object moves the camera more than what it sees).
  const ScanBox box = given_box(orbit.scene);
  auto point_error = [&](std::size_t index, const Rigid3d& T) {
    const Rigid3d to_box = box.T_world_box.inverse();
    return sftest::point_rms_between(orbit.frame(index), T, orbit.poses[index], [&](const Vec3d& w) {
      return contains(box, w) && (to_box * w).z >= 0.01;  // the object only, not the table
    });
  };
  double before = 0, after = 0, plain_after = 0;
  int n_before = 0, n_after = 0;
  for (const auto& [index, T] : fused) {
    const double e = point_error(index, T);
    if (index >= 20) {
      after += e;
      Rigid3d reported = orbit.poses[index];
      reported.t = reported.t + jump;
      plain_after += point_error(index, reported);
      ++n_after;
    } else {
      before += e;
      ++n_before;
    }
  }
  ASSERT_GT(n_after, 20);
  ASSERT_GT(n_before, 10);
  before /= n_before;
  after /= n_after;
  plain_after /= n_after;
  std::printf("object points off by (rms, mm): %.2f before the jump, after it %.2f refined and %.2f as reported\n",
              1e3 * before, 1e3 * after, 1e3 * plain_after);
  EXPECT_LT(before, 0.0015);
  EXPECT_LT(after, 0.5 * plain_after);
  EXPECT_GT(st.mean_pose_correction_m, 0.002);
}

TEST(Session, EventJsonIsOneLine) {
  SessionEvent e;
  e.sequence = 3;
  e.time_s = 1.5;
  e.from = ScanPhase::processing;
  e.state.phase = ScanPhase::complete;
  e.state.progress = 1;
  e.state.output = "out/a \"b\".stl";
  const std::string line = to_json(e);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  auto j = nlohmann::json::parse(line);
  EXPECT_EQ(j["phase"], "complete");
  EXPECT_EQ(j["from"], "processing");
  EXPECT_EQ(j["output"], "out/a \"b\".stl");
  EXPECT_EQ(j["seq"], 3);
}

TEST(Session, OptionsAreValidated) {
  SessionOptions o;
  o.coverage.sectors = 0;
  EXPECT_THROW(ScanSession{o}, Error);
  o = {};
  o.coverage.band_edges_deg = {50, 20};
  EXPECT_THROW(ScanSession{o}, Error);
  o = {};
  o.box_fit.margin_m = -1;
  EXPECT_THROW(ScanSession{o}, Error);
}

}  // namespace
