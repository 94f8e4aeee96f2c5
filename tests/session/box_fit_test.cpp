// Box fitting against analytic object-on-table scenes with known answers.
#include <gtest/gtest.h>

#include <cmath>

#include "scanforge/error.hpp"
#include "scanforge/session.hpp"
#include "session/scene_fixture.hpp"
#include "session/session_internal.hpp"

namespace {
using namespace scanforge;
using sftest::Scene;

std::vector<Frame> orbit_frames(const Scene& s, int n, double start_deg, double turn_deg, double radius = 0.45,
                                double elev = 27) {
  std::vector<Frame> out;
  const Vec3d target = s.base + Vec3d{0, 0.5 * s.height, 0};
  auto poses = sftest::orbit(target, radius, elev, n, start_deg, turn_deg);
  for (std::size_t i = 0; i < poses.size(); ++i)
    out.push_back(sftest::render(s, poses[i], sftest::iphone_depth_K(), i, 0.1 * double(i)));
  return out;
}

/// Truth samples expressed in the box frame.
std::vector<Vec3d> in_box_frame(const ScanBox& b, const std::vector<Vec3d>& world) {
  std::vector<Vec3d> out;
  const Rigid3d T = b.T_world_box.inverse();
  for (const Vec3d& p : world) out.push_back(T * p);
  return out;
}

double angle_deg(const Vec3d& a, const Vec3d& b) {
  return std::acos(std::clamp(dot(normalized(a), normalized(b)), -1.0, 1.0)) * 180 / sftest::kPi;
}

void expect_box_on_table(const BoxFit& fit, const Scene& s) {
  EXPECT_LT(angle_deg(fit.plane.normal_world, {0, 1, 0}), 0.5);
  EXPECT_NEAR(fit.plane.offset_m / fit.plane.normal_world.y, s.table_y, 0.002);
  // Bottom corners on the table plane, within 2 mm: the box excludes the table.
  for (const ScanBox* b : {&fit.box, &fit.object_box})
    for (int k = 0; k < 4; ++k) {
      const Vec3d c = b->T_world_box * Vec3d{(k & 1 ? 0.5 : -0.5) * b->size_m.x, (k & 2 ? 0.5 : -0.5) * b->size_m.y, 0};
      EXPECT_NEAR(c.y, s.table_y, 0.002) << "bottom corner " << k;
    }
  // The box's +Z is up.
  EXPECT_LT(angle_deg(fit.box.T_world_box.R * Vec3d{0, 0, 1}, {0, 1, 0}), 0.5);
}

/// Every truth point inside the box; `tol` absorbs the plane estimate at the bottom face.
void expect_encloses(const ScanBox& b, const std::vector<Vec3d>& truth_world, double tol = 0.002) {
  int outside = 0;
  for (const Vec3d& p : truth_world) {
    if (contains(b, p, tol)) continue;
    if (++outside <= 3) {
      const Vec3d q = b.T_world_box.inverse() * p;
      ADD_FAILURE() << "truth point outside the box: box-frame (" << q.x << ", " << q.y << ", " << q.z
                    << "), box size (" << b.size_m.x << ", " << b.size_m.y << ", " << b.size_m.z << ")";
    }
  }
  EXPECT_EQ(outside, 0);
}

/// The tight box equals the truth's bounds in the same frame, within `tol` on every face.
void expect_tight(const BoxFit& fit, const Scene& s, double tol) {
  auto pts = in_box_frame(fit.object_box, sftest::object_samples(s));
  Vec3d lo{1e9, 1e9, 1e9}, hi{-1e9, -1e9, -1e9};
  for (const Vec3d& p : pts)
    for (int a = 0; a < 3; ++a) lo[a] = std::min(lo[a], p[a]), hi[a] = std::max(hi[a], p[a]);
  const Vec3d& sz = fit.object_box.size_m;
  EXPECT_NEAR(lo.x, -0.5 * sz.x, tol);
  EXPECT_NEAR(hi.x, 0.5 * sz.x, tol);
  EXPECT_NEAR(lo.y, -0.5 * sz.y, tol);
  EXPECT_NEAR(hi.y, 0.5 * sz.y, tol);
  EXPECT_NEAR(lo.z, 0.0, tol);
  EXPECT_NEAR(hi.z, sz.z, tol);
}

TEST(BoxFit, FullOrbitYawedBoxWithinMillimetres) {
  Scene s;  // 16 x 10 x 15 cm box, yaw 0.3 rad
  auto frames = orbit_frames(s, 24, 0, 360);
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
  EXPECT_TRUE(fit.gravity_known);
  EXPECT_FALSE(fit.hidden_side_completed);
  expect_box_on_table(fit, s);
  expect_tight(fit, s, 0.004);
  // Yaw of the footprint rectangle equals the object's (mod 90 degrees).
  const Vec3d x = fit.object_box.T_world_box.R * Vec3d{1, 0, 0};
  double yaw = std::atan2(-x.z, x.x);  // the object's own +x is (cos yaw, 0, -sin yaw)
  double diff = std::fmod(std::fabs(yaw - s.yaw_rad), sftest::kPi / 2);
  diff = std::min(diff, sftest::kPi / 2 - diff);
  EXPECT_LT(diff * 180 / sftest::kPi, 1.5);
  expect_encloses(fit.box, sftest::object_samples(s));
  // The margin is the default 2 cm on the sides and top.
  EXPECT_NEAR(fit.box.size_m.x - fit.object_box.size_m.x, 0.04, 1e-9);
  EXPECT_NEAR(fit.box.size_m.z - fit.object_box.size_m.z, 0.02, 1e-9);
}

TEST(BoxFit, FullOrbitCylinderWithinMillimetres) {
  Scene s;
  s.cylinder = true;
  auto frames = orbit_frames(s, 24, 0, 360);
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
  expect_box_on_table(fit, s);
  expect_tight(fit, s, 0.004);
}

TEST(BoxFit, FirstFramesEncloseTheObjectIncludingItsHiddenBack) {
  for (bool cyl : {false, true}) {
    Scene s;
    s.cylinder = cyl;
    s.yaw_rad = 0.2;
    auto frames = orbit_frames(s, 5, 30, 12);  // 5 frames over 12 degrees, as at 10 Hz
    BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
    SCOPED_TRACE(cyl ? "cylinder" : "box");
    EXPECT_LT(fit.view_span_deg, 20);
    expect_box_on_table(fit, s);
    expect_encloses(fit.box, sftest::object_samples(s));
    // Not absurdly large either: the hidden back reaches at most to the table seen behind it.
    const Box3d wb = world_bounds(fit.box);
    EXPECT_LT(wb.size().x, 0.8);
    EXPECT_LT(wb.size().z, 0.8);
  }
}

TEST(BoxFit, HiddenBackIsCompletedWhenOnlyTheFrontIsSeen) {
  // Seen from nearly level, a cylinder shows its front half only (the top cap is edge-on):
  // the visible depth is about one radius, the width two.
  Scene s;
  s.cylinder = true;
  s.height = 0.10;
  auto frames = orbit_frames(s, 5, 0, 12, 0.45, 10);
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
  EXPECT_TRUE(fit.hidden_side_completed);
  expect_box_on_table(fit, s);
  expect_encloses(fit.box, sftest::object_samples(s));
  BoxFitOptions o;
  o.complete_hidden_side = false;
  BoxFit plain = fit_box(frames, Vec3d{0, 1, 0}, o);
  EXPECT_FALSE(plain.hidden_side_completed);
  EXPECT_LT(plain.box.size_m.x * plain.box.size_m.y, 0.9 * fit.box.size_m.x * fit.box.size_m.y);
  // The object box stays what was seen; only the volume box reaches behind.
  EXPECT_LT(fit.object_box.size_m.x, fit.box.size_m.x - 0.04);
}

std::vector<Frame> orbit_frames_artefacts(const Scene& s, int n, double start_deg, double turn_deg,
                                          const sftest::Artefacts& art, double radius = 0.45, double elev = 27) {
  std::vector<Frame> out;
  const Vec3d target = s.base + Vec3d{0, 0.5 * s.height, 0};
  auto poses = sftest::orbit(target, radius, elev, n, start_deg, turn_deg);
  for (std::size_t i = 0; i < poses.size(); ++i)
    out.push_back(sftest::render(s, poses[i], sftest::iphone_depth_K(), i, 0.1 * double(i), 1.0, art));
  return out;
}

/// The seen extent across the view and the height match the truth within `tol` (the first
/// frames see the front, so the depth along the view is bounded, not measured).
void expect_front_tight(const BoxFit& fit, const Scene& s, double tol) {
  auto pts = in_box_frame(fit.object_box, sftest::object_samples(s));
  double lo = 1e9, hi = -1e9, top = -1e9;
  for (const Vec3d& p : pts) lo = std::min(lo, p.y), hi = std::max(hi, p.y), top = std::max(top, p.z);
  EXPECT_NEAR(lo, -0.5 * fit.object_box.size_m.y, tol);
  EXPECT_NEAR(hi, 0.5 * fit.object_box.size_m.y, tol);
  EXPECT_NEAR(top, fit.object_box.size_m.z, tol);
}

TEST(BoxFit, HeavyTailedDepthAndFlyingPixels) {
  // A fifth of every frame with 14x the noise (as measured on iPhone LiDAR: up to 3 cm here)
  // and half the pixels beside every depth jump flying between the two surfaces, without
  // confidence maps to flag them: the multi-view consistency test removes what the other
  // frames see through, and the box stays tight on the seen sides and on the table.
  sftest::Artefacts art;
  art.tail_fraction = 0.2;
  art.flying = 0.5;
  for (bool cyl : {false, true}) {
    SCOPED_TRACE(cyl ? "cylinder" : "box");
    Scene s;
    s.cylinder = cyl;
    s.yaw_rad = 0.2;
    const auto first = orbit_frames_artefacts(s, 5, 30, 12, art);
    const BoxFit fit = fit_box(first, Vec3d{0, 1, 0});
    expect_box_on_table(fit, s);
    expect_encloses(fit.box, sftest::object_samples(s));
    // What survives the test lies within its tolerance (4 mm + 0.5 % of the depth, about
    // 6.5 mm here) of where the other frames see a surface.
    expect_front_tight(fit, s, 0.007);
    EXPECT_GT(fit.points_inconsistent, 0u);
    const auto all = orbit_frames_artefacts(s, 24, 0, 360, art);
    const BoxFit full = fit_box(all, Vec3d{0, 1, 0});
    expect_box_on_table(full, s);
    expect_tight(full, s, 0.007);
  }
}

TEST(BoxFit, ConsistencyTestDropsWhatOtherViewsSeeThrough) {
  // Three views of the bare table; view 0 gets a floating patch 3 cm above it. The other views
  // see the table through the patch: its points are dropped, the table's are kept.
  Scene s;
  s.height = 0.0001, s.half_x = s.half_z = 0.0001;
  std::vector<Frame> frames;
  auto poses = sftest::orbit({0, 0.75, 0}, 0.45, 35, 3, 0, 10);
  for (std::size_t i = 0; i < poses.size(); ++i)
    frames.push_back(sftest::render(s, poses[i], sftest::iphone_depth_K(), i, 0, 0.0));
  Frame& f0 = frames[0];
  for (int v = 80; v < 110; ++v)
    for (int u = 110; u < 150; ++u) f0.depth_m[std::size_t(v) * f0.width + u] -= 0.05f;
  BoxFitOptions o;
  std::vector<session_detail::FitView> views;
  for (const Frame& f : frames) views.push_back(session_detail::make_fit_view(f, o));
  const auto keep = session_detail::consistent_points(views, 0, o.consistency_tolerance_m, o.consistency_tolerance_rel);
  std::size_t patch = 0, patch_kept = 0, table = 0, table_kept = 0;
  for (std::size_t k = 0; k < views[0].points_world.size(); ++k) {
    const bool above = views[0].points_world[k].y > 0.75 + 0.01;
    (above ? patch : table)++;
    (above ? patch_kept : table_kept) += keep[k];
  }
  ASSERT_GT(patch, 100u);
  EXPECT_EQ(patch_kept, 0u);
  EXPECT_GT(double(table_kept), 0.95 * double(table));
  // A single view has nothing to compare with: it keeps everything.
  const auto alone = session_detail::consistent_points(std::span(views).first(1), 0, 0.006, 0.01);
  EXPECT_EQ(std::count(alone.begin(), alone.end(), 1), std::ptrdiff_t(alone.size()));
}

TEST(BoxFit, MarginOptionIsApplied) {
  Scene s;
  auto frames = orbit_frames(s, 12, 0, 360);
  BoxFitOptions o;
  o.margin_m = 0.05;
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0}, o);
  EXPECT_NEAR(fit.box.size_m.y - fit.object_box.size_m.y, 0.10, 1e-9);
  o.margin_m = 0.0;
  o.margin_fraction = 0.1;
  fit = fit_box(frames, Vec3d{0, 1, 0}, o);
  const double largest = std::max({fit.object_box.size_m.x, fit.object_box.size_m.y, fit.object_box.size_m.z});
  EXPECT_NEAR(fit.box.size_m.x - fit.object_box.size_m.x, 0.2 * largest, 1e-9);
}

TEST(BoxFit, PicksTheObjectAtTheImageCentre) {
  Scene s;
  s.second_object_dx = 0.22;  // a 6 cm box 22 cm to the side
  auto frames = orbit_frames(s, 5, 0, 12);
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
  expect_encloses(fit.box, sftest::object_samples(s));
  // The second object's centre is not in the box.
  EXPECT_FALSE(contains(fit.box, s.base + Vec3d{s.second_object_dx, 0.03, 0}));
}

TEST(BoxFit, PrefersTheTableOverTheFloor) {
  Scene s;
  s.table_half_x = 0.25;
  s.table_half_z = 0.25;
  auto frames = orbit_frames(s, 5, 0, 12, 1.2, 35);  // far enough to see lots of floor
  BoxFit fit = fit_box(frames, Vec3d{0, 1, 0});
  EXPECT_NEAR(fit.plane.offset_m, s.table_y, 0.003);
  expect_encloses(fit.box, sftest::object_samples(s));
}

TEST(BoxFit, UnknownGravityInARotatedWorld) {
  Scene s;
  auto frames = orbit_frames(s, 12, 0, 360);
  // Express everything in a world rotated 40 degrees about x and shifted (a 7-Scenes-like
  // world: the first camera's frame, not gravity aligned).
  Rigid3d W;
  const double a = 40 * sftest::kPi / 180;
  W.R.m[1][1] = std::cos(a), W.R.m[1][2] = -std::sin(a), W.R.m[2][1] = std::sin(a), W.R.m[2][2] = std::cos(a);
  W.t = {0.3, -1.0, 2.0};
  for (Frame& f : frames) f.T_world_camera = W * f.T_world_camera;
  BoxFit fit = fit_box(frames, std::nullopt);
  EXPECT_FALSE(fit.gravity_known);
  EXPECT_LT(angle_deg(fit.plane.normal_world, W.R * Vec3d{0, 1, 0}), 0.5);
  std::vector<Vec3d> truth;
  for (const Vec3d& p : sftest::object_samples(s)) truth.push_back(W * p);
  expect_encloses(fit.box, truth);
  for (const Vec3d& p : truth) EXPECT_TRUE(contains(fit.object_box, p, 0.004));
}

TEST(BoxFit, Deterministic) {
  Scene s;
  auto frames = orbit_frames(s, 5, 0, 12);
  BoxFit a = fit_box(frames, Vec3d{0, 1, 0}), b = fit_box(frames, Vec3d{0, 1, 0});
  for (int r = 0; r < 3; ++r) {
    EXPECT_EQ(a.box.T_world_box.t[r], b.box.T_world_box.t[r]);
    EXPECT_EQ(a.box.size_m[r], b.box.size_m[r]);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(a.box.T_world_box.R.m[r][c], b.box.T_world_box.R.m[r][c]);
  }
}

std::string fit_error(const std::vector<Frame>& frames, std::optional<Vec3d> up = Vec3d{0, 1, 0}) {
  try {
    fit_box(frames, up);
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
    return e.what();
  }
  return "";
}

TEST(BoxFit, NoPlaneMessage) {
  Scene s;
  auto frames = orbit_frames(s, 5, 0, 12);
  for (Frame& f : frames) std::fill(f.depth_m.begin(), f.depth_m.end(), 0.0f);  // sees nothing
  EXPECT_NE(fit_error(frames).find("no support plane found in the first 5 frames: point the camera at the object "
                                   "on its table"),
            std::string::npos)
      << fit_error(frames);
  // A wall only (no horizontal surface): looking horizontally at a plane z = -1.
  for (Frame& f : frames) {
    f.T_world_camera = sftest::look_at({0, 1, 0}, {0, 1, -1});
    for (int v = 0; v < f.height; ++v)
      for (int u = 0; u < f.width; ++u) f.depth_m[std::size_t(v) * f.width + u] = 1.0f;
  }
  EXPECT_NE(fit_error(frames).find("no support plane found"), std::string::npos) << fit_error(frames);
}

TEST(BoxFit, NoObjectMessage) {
  Scene s;
  s.height = 0.0001;  // nothing stands on the table
  s.half_x = s.half_z = 0.0001;
  auto frames = orbit_frames(s, 5, 0, 12);
  const std::string msg = fit_error(frames);
  EXPECT_NE(msg.find("no object found standing on the plane near the image centre"), std::string::npos) << msg;
  // An object far from the centre ray is not taken either.
  Scene s2;
  s2.base = {0.3, 0.75, -0.3};
  std::vector<Frame> off;
  auto poses = sftest::orbit({-0.1, 0.8, 0.1}, 0.45, 27, 5, 0, 12);
  for (std::size_t i = 0; i < poses.size(); ++i) off.push_back(sftest::render(s2, poses[i], sftest::iphone_depth_K(), i, 0));
  const std::string msg2 = fit_error(off);
  EXPECT_NE(msg2.find("no object found standing on the plane near the image centre"), std::string::npos) << msg2;
}

TEST(BoxFit, WorldAabbConversion) {
  Box3d b{{-0.1, 0.7, -0.2}, {0.3, 0.9, 0.1}};
  ScanBox sb = scan_box_from_world_aabb(b, {0, 1, 0});
  const Box3d back = world_bounds(sb);
  for (int a = 0; a < 3; ++a) {
    EXPECT_NEAR(back.min[a], b.min[a], 1e-12);
    EXPECT_NEAR(back.max[a], b.max[a], 1e-12);
  }
  EXPECT_NEAR((sb.T_world_box * Vec3d{0, 0, 0}).y, 0.7, 1e-12);   // bottom face at ymin
  EXPECT_NEAR((sb.T_world_box.R * Vec3d{0, 0, 1}).y, 1.0, 1e-12);  // +Z up
  // Down-pointing up (a camera-frame world with y down): bottom face at ymax.
  ScanBox sd = scan_box_from_world_aabb(b, {0.1, -1, 0});
  EXPECT_NEAR(sd.T_world_box.t.y, 0.9, 1e-12);
  EXPECT_NEAR((sd.T_world_box.R * Vec3d{0, 0, 1}).y, -1.0, 1e-12);
  const Box3d back2 = world_bounds(sd);
  for (int a = 0; a < 3; ++a) EXPECT_NEAR(back2.max[a] - back2.min[a], b.max[a] - b.min[a], 1e-12);
  EXPECT_THROW(scan_box_from_world_aabb(Box3d{{0, 0, 0}, {0, 1, 1}}, {0, 1, 0}), Error);
}

TEST(GeometryUtil, HullAndMinAreaRectangle) {
  using session_detail::Vec2d;
  std::vector<Vec2d> pts;
  const double a = 0.4;
  for (int i = 0; i <= 20; ++i)
    for (int j = 0; j <= 10; ++j) {
      const double x = 0.2 * i / 20 - 0.1, y = 0.1 * j / 10 - 0.05;
      pts.push_back({std::cos(a) * x - std::sin(a) * y, std::sin(a) * x + std::cos(a) * y});
    }
  auto hull = session_detail::convex_hull(pts);
  EXPECT_NEAR(session_detail::polygon_area(hull), 0.02, 1e-12);
  Vec2d u = session_detail::min_area_rectangle_axis(hull);
  const double ang = std::fmod(std::atan2(u.y, u.x) - a + 4 * sftest::kPi, sftest::kPi / 2);
  EXPECT_LT(std::min(ang, sftest::kPi / 2 - ang), 1e-9);
}

TEST(GeometryUtil, SymmetricEigen) {
  const double A[3][3] = {{4, 1, 0.5}, {1, 3, 0.2}, {0.5, 0.2, 1}};
  double vals[3];
  Vec3d vecs[3];
  session_detail::symmetric_eigen(A, vals, vecs);
  EXPECT_LE(vals[0], vals[1]);
  EXPECT_LE(vals[1], vals[2]);
  for (int i = 0; i < 3; ++i) {
    const Vec3d& v = vecs[i];
    const Vec3d Av{A[0][0] * v.x + A[0][1] * v.y + A[0][2] * v.z, A[1][0] * v.x + A[1][1] * v.y + A[1][2] * v.z,
                   A[2][0] * v.x + A[2][1] * v.y + A[2][2] * v.z};
    EXPECT_NEAR(norm(Av - v * vals[i]), 0, 1e-10);
    EXPECT_NEAR(norm(v), 1, 1e-12);
  }
}

}  // namespace
