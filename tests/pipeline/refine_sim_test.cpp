// Pose refinement on simulated captures of a real object (Spot), against the model fused from
// the same frames.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <vector>

#include "common/pose_error.hpp"
#include "common/test_util.hpp"
#include "refine/refine.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/mesh.hpp"
#include "scanforge/simulate.hpp"
#include "scanforge/volume.hpp"

using namespace scanforge;

TEST(RefinePoseSim, ExactFramesAtTheirTruePosesStayThere) {
  sftest::TempDir tmp("refsim");
  SimulateOptions so;
  so.frames = 60;
  so.seed = 3;
  so.noise_scale = 0;
  const SimulateReport truth = simulate_capture(read_mesh(sftest::source_dir() / "data" / "spot.obj"), tmp / "cap", so);
  const Box3d b = truth.suggested_box;
  IntegrationParams ip;
  ip.truncation_m = 0.008;
  auto integ = make_integrator(geometry_for_box(b, 0.002, std::size_t(1) << 30), ip, Device::cpu);
  auto src = open_capture(tmp / "cap");
  std::vector<Frame> frames;
  Frame f;
  while (src->next(f)) {
    integ->integrate(f);
    frames.push_back(f);
  }
  const refine::TsdfSampler model(integ->volume(), ip.truncation_m, 3.0f, false);
  const Vec3d pivot = (b.min + b.max) * 0.5;
  // How far the alignment moves the frame's own surface points (the rotation is about the
  // object, so the camera itself moves more than what it sees).
  double sum = 0, worst = 0;
  int n = 0;
  for (const Frame& fr : frames) {
    const refine::PoseRefineResult r = refine::refine_pose(model, fr, fr.T_world_camera, pivot, ip);
    if (!r.refined) continue;
    std::size_t m = 0;
    const double rms = sftest::point_rms_between(
        fr, r.T_world_camera, fr.T_world_camera,
        [&](const Vec3d& w) {  // the object's box, not the table
          return w.x >= b.min.x && w.y >= b.min.y && w.z >= b.min.z && w.x <= b.max.x && w.y <= b.max.y &&
                 w.z <= b.max.z;
        },
        &m);
    ASSERT_GT(m, 100u);
    sum += rms;
    worst = std::max(worst, rms);
    ++n;
  }
  ASSERT_GT(n, 40) << "frames the alignment could use";
  std::printf("exact frames at their true poses: the alignment moves their object points by %.3f mm rms on "
              "average, %.3f mm at most (%d frames)\n", 1e3 * sum / n, 1e3 * worst, n);
  EXPECT_LT(sum / n, 0.0005);
  EXPECT_LT(worst, 0.001);
}
