// The simulator's building blocks: PNG encoding (checked with libpng itself), the orbit
// trajectory (an ARKit-like hand-held circle), and the noise/confidence model.
#include <gtest/gtest.h>
#include <tbb/global_control.h>
#include <tbb/task_arena.h>

#include <cmath>

#include "image/image_io.hpp"
#include "scanforge/error.hpp"
#include "sim/noise_model.hpp"
#include "sim/rng.hpp"
#include "sim/trajectory.hpp"
#include "sim/sim_test_util.hpp"

namespace {
using namespace scanforge;
constexpr double kPi = 3.14159265358979323846;

// ---------------------------------------------------------------------------------------
// PNG encoding

TEST(PngEncode, U16RoundTripsThroughLibpngAsBigEndianGray16) {
  image::ImageU16 img;
  img.width = 37;
  img.height = 11;
  for (int i = 0; i < img.width * img.height; ++i) img.pixels.push_back(std::uint16_t(i * 977 + (i % 3) * 65000));
  img.pixels[0] = 0x1234;
  const std::string png = image::encode_png_u16(img);
  ASSERT_GT(png.size(), 8u);
  EXPECT_EQ(png.substr(1, 3), "PNG");
  const auto dec = simtest::decode_gray_png(png);  // assembles samples big-endian
  EXPECT_EQ(dec.width, 37);
  EXPECT_EQ(dec.height, 11);
  EXPECT_EQ(dec.bit_depth, 16);
  EXPECT_EQ(dec.color_type, PNG_COLOR_TYPE_GRAY);
  EXPECT_EQ(dec.pixels, std::vector<std::uint16_t>(img.pixels.begin(), img.pixels.end()));
}

TEST(PngEncode, U8RoundTripsThroughLibpngAsGray8) {
  image::ImageU8 img;
  img.width = 5;
  img.height = 300;
  for (int i = 0; i < img.width * img.height; ++i) img.pixels.push_back(std::uint8_t(i % 3));
  const auto dec = simtest::decode_gray_png(image::encode_png_u8(img));
  EXPECT_EQ(dec.bit_depth, 8);
  EXPECT_EQ(dec.color_type, PNG_COLOR_TYPE_GRAY);
  ASSERT_EQ(dec.pixels.size(), img.pixels.size());
  for (std::size_t i = 0; i < img.pixels.size(); ++i) ASSERT_EQ(dec.pixels[i], img.pixels[i]);
}

TEST(PngEncode, RoundTripsThroughTheProjectDecoder) {
  image::ImageU16 d;
  d.width = 256;
  d.height = 192;
  for (int i = 0; i < d.width * d.height; ++i) d.pixels.push_back(std::uint16_t((i * 31) % 5001));
  const std::string bytes = image::encode_png_u16(d);
  const auto back = image::decode_png_u16(
      std::span(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size()), "depth.png", default_limits());
  EXPECT_EQ(back.width, d.width);
  EXPECT_EQ(back.height, d.height);
  EXPECT_EQ(back.pixels, d.pixels);

  image::ImageU8 c;
  c.width = 256;
  c.height = 192;
  for (int i = 0; i < c.width * c.height; ++i) c.pixels.push_back(std::uint8_t(i % 3));
  const std::string cb = image::encode_png_u8(c);
  const auto cback = image::decode_png_u8(
      std::span(reinterpret_cast<const std::uint8_t*>(cb.data()), cb.size()), "conf.png", default_limits());
  EXPECT_EQ(cback.pixels, c.pixels);
}

TEST(PngEncode, RejectsInconsistentImages) {
  image::ImageU16 img;
  img.width = 4;
  img.height = 4;
  img.pixels.resize(15);
  EXPECT_THROW(image::encode_png_u16(img), Error);
  image::ImageU8 empty;
  EXPECT_THROW(image::encode_png_u8(empty), Error);
}

// ---------------------------------------------------------------------------------------
// Trajectory

TEST(Trajectory, QuaternionRoundTripsWithGeometryHpp) {
  sim::SplitMix64 rng(42);
  for (int i = 0; i < 500; ++i) {
    const Vec3d r{rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-1, 1)};
    const Mat3d R = sim::rotation_from_vector(r * (kPi * rng.uniform() / std::max(1e-9, norm(r))));
    const auto q = sim::quaternion_xyzw(R);
    EXPECT_NEAR(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3], 1.0, 1e-12);
    EXPECT_GE(q[3], 0.0);
    const Mat3d B = quat_to_matrix(q[0], q[1], q[2], q[3]);
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) ASSERT_NEAR(B.m[a][b], R.m[a][b], 1e-12);
  }
}

TEST(Trajectory, LookAtUsesCvAxes) {
  // Camera at +Z looking at the origin: forward = -Z world, right = +X world, down = -Y world.
  const Rigid3d T = sim::look_at_cv({0, 0, 2}, {0, 0, 0});
  const Vec3d x = T.R * Vec3d{1, 0, 0}, y = T.R * Vec3d{0, 1, 0}, z = T.R * Vec3d{0, 0, 1};
  EXPECT_NEAR(x.x, 1, 1e-12);
  EXPECT_NEAR(y.y, -1, 1e-12);
  EXPECT_NEAR(z.z, -1, 1e-12);
  // The target projects to the image centre direction.
  const Vec3d p_cam = T.inverse() * Vec3d{0, 0, 0};
  EXPECT_NEAR(p_cam.x, 0, 1e-12);
  EXPECT_NEAR(p_cam.y, 0, 1e-12);
  EXPECT_NEAR(p_cam.z, 2, 1e-12);
}

TEST(Trajectory, HandHeldOrbitAroundTheTarget) {
  sim::OrbitParams p;
  p.target_world = {0.01, 0.85, -0.02};
  p.radius_m = 0.5;
  p.frames = 150;
  p.seed = 9;
  const auto poses = sim::orbit_trajectory(p);
  ASSERT_EQ(poses.size(), 150u);
  double total_turn = 0;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Rigid3d& T = poses[i].T_world_camera;
    if (i > 0) { EXPECT_NEAR(poses[i].timestamp_s - poses[i - 1].timestamp_s, 0.1, 1e-9); }  // 10 Hz
    EXPECT_GT(norm(T.t), 0.1);  // no zero "tracking not ready" poses
    // Rotation is orthonormal with det +1.
    const Mat3d RtR = transpose(T.R) * T.R;
    for (int a = 0; a < 3; ++a)
      for (int b = 0; b < 3; ++b) EXPECT_NEAR(RtR.m[a][b], a == b ? 1.0 : 0.0, 1e-12);
    const Vec3d rel = p.target_world - T.t;
    const double horiz = std::hypot(rel.x, rel.z);
    EXPECT_NEAR(norm(rel), 0.5, 0.5 * 0.04);  // the radius is the camera's distance
    const double pitch_deg = std::atan2(-rel.y, horiz) * 180 / kPi;  // looking down
    EXPECT_GE(pitch_deg, 20);
    EXPECT_LE(pitch_deg, 35);
    // Aimed at the target within the tremor (about a degree, plus the position tremor).
    const Vec3d fwd = T.R * Vec3d{0, 0, 1};
    const double off_deg = std::acos(std::min(1.0, dot(fwd, normalized(rel)))) * 180 / kPi;
    EXPECT_LT(off_deg, 1.6);
    // Camera roughly upright: image "down" (+y) points to world -Y.
    EXPECT_LT((T.R * Vec3d{0, 1, 0}).y, -0.7);
    if (i > 0) {
      const Vec3d a = poses[i - 1].T_world_camera.t - p.target_world, b = T.t - p.target_world;
      total_turn += std::atan2(a.z * b.x - a.x * b.z, a.x * b.x + a.z * b.z);
    }
  }
  EXPECT_NEAR(std::abs(total_turn), 2 * kPi * 149 / 150, 0.02);  // one full orbit
  // Smooth: consecutive positions differ by about the orbit step (2 pi r / 150 ~ 2.1 cm).
  for (std::size_t i = 1; i < poses.size(); ++i)
    EXPECT_LT(norm(poses[i].T_world_camera.t - poses[i - 1].T_world_camera.t), 0.03);
}

TEST(Trajectory, AnArcCoversOnlyThatPartOfTheWayRoundAndSweepsBackOnTheNextTurn) {
  sim::OrbitParams p;
  p.target_world = {0, 0.85, 0};
  p.radius_m = 0.45;
  p.frames = 200;
  p.seed = 4;
  p.tremor_position_m = 0;  // bearings from the path itself
  p.arc_deg = 120;
  p.ring_pitch_deg = {20, 40};
  const auto poses = sim::orbit_trajectory(p);
  ASSERT_EQ(poses.size(), 200u);
  // Bearing of the camera about the target's vertical axis, 0 on the +Z side, growing towards +X.
  auto bearing_deg = [&](std::size_t i) {
    const Vec3d r = poses[i].T_world_camera.t - p.target_world;
    return std::atan2(r.x, r.z) * 180 / kPi;
  };
  double lo = 1e9, hi = -1e9;
  for (std::size_t i = 0; i < poses.size(); ++i) {
    lo = std::min(lo, bearing_deg(i));
    hi = std::max(hi, bearing_deg(i));
    EXPECT_NEAR(norm(poses[i].T_world_camera.t - p.target_world), 0.45, 0.45 * 0.04);
  }
  EXPECT_NEAR(lo, 0, 1.0);
  EXPECT_NEAR(hi, 120, 2.0);
  // The first turn goes out to the end of the arc, the second comes back.
  EXPECT_NEAR(bearing_deg(0), 0, 1.0);
  EXPECT_GT(bearing_deg(95), 110);
  EXPECT_LT(bearing_deg(199), 5);
  // Smooth: no jump back to the start between the turns.
  for (std::size_t i = 1; i < poses.size(); ++i)
    EXPECT_LT(norm(poses[i].T_world_camera.t - poses[i - 1].T_world_camera.t), 0.03) << i;
  for (double bad : {0.0, -10.0, 361.0, std::nan("")}) {
    sim::OrbitParams q = p;
    q.arc_deg = bad;
    EXPECT_THROW(sim::orbit_trajectory(q), Error) << bad;
  }
}

TEST(Trajectory, SteeperTurnsKeepTheDistance) {
  // Two heights: the second turn looks down more steeply from the same arm's length, so the
  // camera is higher and nearer the axis, never farther from the target.
  sim::OrbitParams p;
  p.target_world = {0, 0.85, 0};
  p.radius_m = 0.45;
  p.frames = 200;
  p.ring_pitch_deg = {15, 50};
  const auto poses = sim::orbit_trajectory(p);
  double height[2] = {0, 0}, horiz[2] = {0, 0};
  int n[2] = {0, 0};
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const Vec3d rel = poses[i].T_world_camera.t - p.target_world;
    EXPECT_NEAR(norm(rel), 0.45, 0.45 * 0.04) << "pose " << i;
    const double q = double(i) / double(poses.size()) * 2;  // turns done
    const double frac = q - std::floor(q);
    if (frac > 0.1 && frac < 0.8) {  // away from the move between the turns
      const int ring = int(q);
      height[ring] += rel.y;
      horiz[ring] += std::hypot(rel.x, rel.z);
      ++n[ring];
    }
  }
  ASSERT_GT(n[0], 50);
  ASSERT_GT(n[1], 50);
  // Mean height and horizontal distance of each turn: 0.45 (sin, cos) of its angle, within the
  // swing of the angle (4 degrees) and of the distance (3 %).
  EXPECT_NEAR(height[0] / n[0], 0.45 * std::sin(15 * kPi / 180), 0.02);
  EXPECT_NEAR(height[1] / n[1], 0.45 * std::sin(50 * kPi / 180), 0.03);
  EXPECT_NEAR(horiz[0] / n[0], 0.45 * std::cos(15 * kPi / 180), 0.02);
  EXPECT_NEAR(horiz[1] / n[1], 0.45 * std::cos(50 * kPi / 180), 0.03);
}

TEST(Trajectory, ClearanceIsTheDistanceToTheObjectBoxInThreeDimensions) {
  sim::OrbitParams p;
  p.radius_m = 0.5;
  p.pitch_swing_deg = 0;
  const Vec3d half{0.06, 0.04, 0.08};
  // Level: the orbit's circle passes nearest the box's vertical edges, hypot(hx, hz) out.
  p.pitch_deg = 0;
  EXPECT_NEAR(sim::orbit_clearance_m(p, half), 0.5 - std::hypot(0.06, 0.08), 1e-4);
  // Straight down: above the top face.
  p.pitch_deg = 90;
  EXPECT_NEAR(sim::orbit_clearance_m(p, half), 0.5 - 0.04, 1e-9);
  // A steep turn is not nearer than a level one (the old horizontal rule made it so).
  p.pitch_deg = 80;
  EXPECT_GT(sim::orbit_clearance_m(p, half), 0.5 - std::hypot(0.06, 0.08));
  // Two turns with a swing, angles 1-64 degrees: they include the direction of the box's top
  // corner (22 degrees up), where the path comes nearest, |half| from the centre.
  p.ring_pitch_deg = {5, 60};
  p.pitch_swing_deg = 4;
  EXPECT_NEAR(sim::orbit_clearance_m(p, half), 0.5 - norm(half), 1e-3);
  // Only turns above that direction: nearest on the lowest angle (here 50 - 4 degrees).
  p.ring_pitch_deg = {50, 70};
  const double c = sim::orbit_clearance_m(p, half);
  p.ring_pitch_deg = {46};
  p.pitch_swing_deg = 0;
  EXPECT_NEAR(c, sim::orbit_clearance_m(p, half), 1e-9);
  // Every pose of the real path keeps the clearance, give or take its distance swing and tremor.
  p.ring_pitch_deg = {15, 45};
  p.pitch_swing_deg = 4;
  p.frames = 300;
  p.target_world = {0.1, 0.9, -0.2};
  const double need = sim::orbit_clearance_m(p, half);
  for (const auto& pose : sim::orbit_trajectory(p)) {
    const Vec3d e = pose.T_world_camera.t - p.target_world;
    const double dx = std::max(0.0, std::abs(e.x) - half.x), dy = std::max(0.0, std::abs(e.y) - half.y),
                 dz = std::max(0.0, std::abs(e.z) - half.z);
    EXPECT_GE(std::sqrt(dx * dx + dy * dy + dz * dz), need - p.radius_swing * p.radius_m - 0.006);
  }
}

TEST(Trajectory, RadiusForClearanceIsTheSmallestThatKeepsIt) {
  sim::OrbitParams p;
  const Vec3d half{0.1, 0.07, 0.05};
  for (double pitch : {0.0, 27.0, 60.0, 85.0}) {
    p.pitch_deg = pitch;
    const double r = sim::radius_for_clearance(p, half, 0.25);
    p.radius_m = r;
    EXPECT_GE(sim::orbit_clearance_m(p, half), 0.25) << pitch;
    p.radius_m = r - 0.002;
    EXPECT_LT(sim::orbit_clearance_m(p, half), 0.25) << pitch;
    EXPECT_LT(r, 0.25 + norm(half) + 0.002) << pitch;  // never beyond the box's corner plus the clearance
  }
}

TEST(Trajectory, DeterministicPerSeed) {
  sim::OrbitParams p;
  p.frames = 20;
  p.seed = 3;
  const auto a = sim::orbit_trajectory(p), b = sim::orbit_trajectory(p);
  p.seed = 4;
  const auto c = sim::orbit_trajectory(p);
  double diff = 0;
  for (int i = 0; i < 20; ++i) {
    EXPECT_EQ(a[i].T_world_camera.t.x, b[i].T_world_camera.t.x);
    EXPECT_EQ(a[i].T_world_camera.R.m[0][1], b[i].T_world_camera.R.m[0][1]);
    diff += norm(a[i].T_world_camera.t - c[i].T_world_camera.t);
  }
  EXPECT_GT(diff, 1e-4);
}

// ---------------------------------------------------------------------------------------
// Noise and confidence

sim::ExactDepth flat(int w, int h, double z, float cos_inc = 1.0f) {
  sim::ExactDepth e;
  e.width = w;
  e.height = h;
  e.depth_m.assign(std::size_t(w) * h, z);
  e.cos_incidence.assign(std::size_t(w) * h, cos_inc);
  return e;
}

TEST(NoiseModel, SigmaGrowsQuadratically) {
  sim::NoiseModelParams p;
  EXPECT_DOUBLE_EQ(sim::depth_sigma_m(p, 0), p.sigma0_m);
  EXPECT_DOUBLE_EQ(sim::depth_sigma_m(p, 2.0), p.sigma0_m + 4 * p.sigma_k_per_m);
}

TEST(NoiseModel, ZeroNoiseIsExactMillimetres) {
  sim::NoiseModelParams p;
  auto e = flat(16, 8, 0.6174);
  e.depth_m[3] = 0;    // no surface
  e.depth_m[4] = 5.2;  // beyond range
  image::ImageU16 d;
  image::ImageU8 c;
  sim::apply_noise_model(p, e, 0.0, 1, 0, d, c);
  EXPECT_EQ(d.pixels[0], 617);
  EXPECT_EQ(d.pixels[3], 0);
  EXPECT_EQ(d.pixels[4], 0);
  EXPECT_EQ(c.pixels[3], 0);
  EXPECT_EQ(c.pixels[4], 0);
}

TEST(NoiseModel, NoiseStatisticsFollowSigma) {
  sim::NoiseModelParams p;
  const double z = 1.5;
  auto e = flat(256, 192, z);
  image::ImageU16 d;
  image::ImageU8 c;
  sim::apply_noise_model(p, e, 1.0, 77, 5, d, c);
  double sum = 0, sum2 = 0;
  for (auto v : d.pixels) {
    const double err = v * 1e-3 - z;
    sum += err;
    sum2 += err * err;
  }
  const double n = double(d.pixels.size());
  const double mean = sum / n, sd = std::sqrt(sum2 / n - mean * mean);
  const double sigma = sim::depth_sigma_m(p, z);
  const double expected_sd = std::sqrt(sigma * sigma + 1e-6 / 12);  // plus mm quantisation
  EXPECT_NEAR(sd, expected_sd, 0.02 * expected_sd);
  EXPECT_NEAR(mean, 0, 4 * sigma / std::sqrt(n));
  // Scaled noise scales the spread.
  sim::apply_noise_model(p, e, 2.0, 77, 5, d, c);
  sum = sum2 = 0;
  for (auto v : d.pixels) {
    const double err = v * 1e-3 - z;
    sum += err;
    sum2 += err * err;
  }
  const double sd2 = std::sqrt(sum2 / n - (sum / n) * (sum / n));
  EXPECT_NEAR(sd2, std::sqrt(4 * sigma * sigma + 1e-6 / 12), 0.02 * 2 * sigma);
}

TEST(NoiseModel, DeterministicForSeedFrameAndThreadCount) {
  sim::NoiseModelParams p;
  auto e = flat(64, 48, 0.8);
  image::ImageU16 a, b, c, d1;
  image::ImageU8 ca, cb, cc, cd;
  sim::apply_noise_model(p, e, 1.0, 5, 3, a, ca);
  {
    tbb::task_arena one(1);
    one.execute([&] { sim::apply_noise_model(p, e, 1.0, 5, 3, b, cb); });
  }
  sim::apply_noise_model(p, e, 1.0, 6, 3, c, cc);
  sim::apply_noise_model(p, e, 1.0, 5, 4, d1, cd);
  EXPECT_EQ(a.pixels, b.pixels);
  EXPECT_EQ(ca.pixels, cb.pixels);
  EXPECT_NE(a.pixels, c.pixels);   // another seed
  EXPECT_NE(a.pixels, d1.pixels);  // another frame
}

TEST(NoiseModel, ConfidenceFromIncidenceAndDiscontinuities) {
  sim::NoiseModelParams p;
  const int w = 40, h = 10;
  auto e = flat(w, h, 1.0);
  // Right half is 30 cm farther: a depth step between x = 19 and x = 20.
  for (int y = 0; y < h; ++y)
    for (int x = 20; x < w; ++x) e.depth_m[std::size_t(y) * w + x] = 1.3;
  // Grazing surfaces in the first columns.
  for (int y = 0; y < h; ++y) {
    e.cos_incidence[std::size_t(y) * w + 0] = float(std::cos(80 * kPi / 180));  // > 75 deg
    e.cos_incidence[std::size_t(y) * w + 1] = float(std::cos(65 * kPi / 180));  // 60-75 deg
    e.cos_incidence[std::size_t(y) * w + 2] = float(std::cos(50 * kPi / 180));  // fine
  }
  image::ImageU16 d;
  image::ImageU8 c;
  sim::apply_noise_model(p, e, 0.0, 1, 0, d, c);
  auto conf = [&](int x, int y) { return int(c.pixels[std::size_t(y) * w + x]); };
  for (int y = 0; y < h; ++y) {
    EXPECT_EQ(conf(0, y), 0);
    EXPECT_EQ(conf(1, y), 1);
    EXPECT_EQ(conf(2, y), 2);
    EXPECT_EQ(conf(10, y), 2);
    EXPECT_EQ(conf(19, y), 0);  // both sides of the step
    EXPECT_EQ(conf(20, y), 0);
    EXPECT_EQ(conf(18, y), 1);  // the band next to it
    EXPECT_EQ(conf(17, y), 1);
    EXPECT_EQ(conf(16, y), 2);
    EXPECT_EQ(conf(22, y), 1);
    EXPECT_EQ(conf(23, y), 2);
  }
}

TEST(Rng, UniformAndNormalMoments) {
  sim::SplitMix64 r = sim::SplitMix64::keyed(1, 2, 3, 4);
  double s = 0, s2 = 0, u = 0;
  const int n = 200000;
  for (int i = 0; i < n; ++i) {
    const double x = r.normal();
    s += x;
    s2 += x * x;
    u += r.uniform();
  }
  EXPECT_NEAR(s / n, 0, 0.01);
  EXPECT_NEAR(s2 / n, 1, 0.01);
  EXPECT_NEAR(u / n, 0.5, 0.005);
}

}  // namespace
