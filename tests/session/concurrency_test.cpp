// The session API fed from a capture thread while a UI thread drives the phases and reader
// threads poll the state: the scenario of a live capture app. Meant to run under
// ThreadSanitizer too (-DSCANFORGE_SANITIZE=thread): it must report nothing.
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <mutex>
#include <thread>

#include "common/test_util.hpp"
#include "scanforge/device.hpp"
#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/session.hpp"
#include "session/scene_fixture.hpp"

namespace {
using namespace scanforge;

struct Capture {
  sftest::Scene scene;
  std::vector<Frame> frames;  // one orbit, rendered once
  Capture() {
    scene.cylinder = true;
    auto poses = sftest::orbit(scene.base + Vec3d{0, 0.5 * scene.height, 0}, 0.45, 27, 72, 0, 360);
    for (std::size_t i = 0; i < poses.size(); ++i)
      frames.push_back(sftest::render(scene, poses[i], sftest::iphone_depth_K(128, 96), i, 0));
  }
};

#if defined(__SANITIZE_THREAD__)
// Debian's oneTBB is not instrumented: the hand-off between its worker threads and the thread
// that called parallel_for goes through atomics ThreadSanitizer cannot see, so every parallel
// integration would be reported as a race. What is under test is the session's own
// synchronisation between the capture, UI and reader threads, so under TSan the CPU kernels
// run on the calling thread.
[[maybe_unused]] const int kSingleThreadedKernels = (scanforge::set_cpu_threads(1), 1);
#endif

SessionOptions options() {
  SessionOptions o;
  o.world_up = Vec3d{0, 1, 0};
  o.device = Device::cpu;
  o.voxel_size_m = 0.005;
  o.gate.min_frames = 40;
  return o;
}

/// Feeds the orbit over and over with a 10 Hz capture clock (accelerated), like a phone does,
/// until `stop`. Returns the number of add_frame calls.
std::size_t feed(ScanSession& s, const Capture& c, const std::atomic<bool>& stop, std::atomic<int>& errors) {
  std::size_t calls = 0;
  double t = 0;
  for (int lap = 0; lap < 20 && !stop; ++lap)
    for (const Frame& src : c.frames) {
      if (stop) break;
      Frame f = src;
      f.timestamp_s = t;
      // Every other frame comes 50 ms after the previous one: half of them are thinned.
      t += (calls % 2) ? 0.05 : 0.06;
      try {
        s.add_frame(f);
      } catch (const Error&) {
        ++errors;
      }
      ++calls;
      std::this_thread::sleep_for(std::chrono::microseconds(200));
    }
  return calls;
}

TEST(SessionConcurrency, CaptureThreadUiThreadAndReaders) {
  sftest::TempDir tmp("sf-conc");
  Capture cap;
  std::mutex ev_mx;
  std::vector<SessionEvent> events;
  ScanSession session(options(), [&](const SessionEvent& e) {
    std::lock_guard<std::mutex> lk(ev_mx);
    events.push_back(e);
  });
  std::atomic<bool> stop{false};
  std::atomic<int> feed_errors{0}, ui_errors{0};
  std::atomic<std::size_t> reads{0};

  session.start();
  std::thread capture([&] { feed(session, cap, stop, feed_errors); });
  std::vector<std::thread> readers;
  for (int r = 0; r < 2; ++r)
    readers.emplace_back([&] {
      while (!stop) {
        ScanState st = session.state();
        Coverage c = session.coverage();
        GateStatus g = session.gate();
        SessionStats s = session.stats();
        if (st.phase == ScanPhase::scanning) {
          EXPECT_EQ(int(c.sector_frames.size()), c.sectors);
          EXPECT_LE(s.frames_integrated, s.frames_received);
          (void)g;
        }
        if (reads % 50 == 0) (void)session.report_json();
        (void)session.events();
        ++reads;
      }
    });

  // The UI: a pure function of the state, confirming and finishing when it may.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(240);
  std::filesystem::path written;
  while (std::chrono::steady_clock::now() < deadline) {
    ScanState st = session.state();
    try {
      if (st.phase == ScanPhase::placing_box && st.box) session.confirm_box();
      if (st.phase == ScanPhase::scanning && session.gate().open) {
        written = session.finish(tmp / "conc.stl");
        break;
      }
    } catch (const Error& e) {
      // A race lost against the capture thread (the proposal vanished between reading the state
      // and confirming) is legitimate and reported as invalid_state; anything else is not.
      ++ui_errors;
      EXPECT_EQ(e.kind(), ErrorKind::invalid_state) << e.what();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  stop = true;
  capture.join();
  for (auto& t : readers) t.join();

  EXPECT_EQ(feed_errors.load(), 0);
  EXPECT_LE(ui_errors.load(), 3);
  EXPECT_GT(reads.load(), 0u);
  ASSERT_EQ(session.state().phase, ScanPhase::complete) << session.state().message;
  EXPECT_EQ(written, tmp / "conc.stl");
  EXPECT_TRUE(check_mesh(read_mesh(written)).printable);
  const SessionStats s = session.stats();
  EXPECT_GE(s.frames_integrated, 40u);
  EXPECT_GT(s.frames_thinned, 0u);
  EXPECT_EQ(s.frames_received, s.frames_ignored + s.frames_thinned + s.frames_fit + s.frames_integrated +
                                   s.frames_too_little_of_box + s.frames_rejected);
  // Events were delivered in order, each once, and match the stored stream.
  std::lock_guard<std::mutex> lk(ev_mx);
  for (std::size_t k = 0; k < events.size(); ++k) EXPECT_EQ(events[k].sequence, k);
  EXPECT_EQ(events.back().state.phase, ScanPhase::complete);
  EXPECT_EQ(session.events().size(), events.size());
}

TEST(SessionConcurrency, CancelRestartAndAbortWhileFeeding) {
  Capture cap;
  ScanSession session(options());
  std::atomic<bool> stop{false};
  std::atomic<int> feed_errors{0};
  session.start();
  std::thread capture([&] { feed(session, cap, stop, feed_errors); });
  ScanBox box;
  box.T_world_box.R.m[1][1] = 0, box.T_world_box.R.m[1][2] = 1, box.T_world_box.R.m[2][1] = -1,
  box.T_world_box.R.m[2][2] = 0;
  box.T_world_box.t = cap.scene.base;
  box.size_m = {0.2, 0.2, 0.2};
  auto wait_for = [&](auto pred) {
    for (int i = 0; i < 20000 && !pred(); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(1));
    return pred();
  };
  for (int round = 0; round < 3; ++round) {
    if (round > 0) session.start();
    session.confirm_box(box);
    EXPECT_TRUE(wait_for([&] { return session.stats().frames_integrated >= 5; }));
    if (round < 2) {
      session.cancel();
      EXPECT_EQ(session.state().phase, ScanPhase::idle);
      const std::size_t ignored = session.stats().frames_ignored;
      EXPECT_TRUE(wait_for([&] { return session.stats().frames_ignored > ignored; }));
    } else {
      session.abort("user closed the app");
    }
  }
  stop = true;
  capture.join();
  EXPECT_EQ(feed_errors.load(), 0);
  EXPECT_EQ(session.state().phase, ScanPhase::failed);
  EXPECT_EQ(session.state().message, "user closed the app");
}

}  // namespace
