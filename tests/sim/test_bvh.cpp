// BVH queries against brute force over every triangle, on a jittered icosphere (a closed
// surface like the meshes it will serve) and on a random triangle soup (overlapping boxes,
// slivers), plus the point-triangle distance against a dense sampling of the triangle.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "scanforge/error.hpp"
#include "sim/bvh.hpp"
#include "sim/sim_test_util.hpp"

namespace {
using namespace scanforge;
using sim::TriangleBvh;

Vec3d vtx(const Mesh& m, std::uint32_t i) { return to_d(m.positions[i]); }

std::optional<sim::RayHit> brute_ray(const Mesh& m, Vec3d o, Vec3d d, double tmin, double tmax) {
  std::optional<sim::RayHit> best;
  for (std::size_t i = 0; i < m.triangles.size(); ++i) {
    const auto& t = m.triangles[i];
    auto h = sim::intersect_triangle(o, d, vtx(m, t[0]), vtx(m, t[1]), vtx(m, t[2]), tmin, tmax);
    if (h && (!best || h->t < best->t)) {
      best = h;
      best->triangle = std::uint32_t(i);
    }
  }
  return best;
}

double brute_distance(const Mesh& m, Vec3d q) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& t : m.triangles)
    best = std::min(best, norm(q - sim::closest_point_on_triangle(q, vtx(m, t[0]), vtx(m, t[1]), vtx(m, t[2]))));
  return best;
}

Mesh triangle_soup(int n, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1, 1), S(0.01, 0.4);
  Mesh m;
  for (int i = 0; i < n; ++i) {
    Vec3d c{U(rng), U(rng), U(rng)};
    double s = S(rng);
    for (int k = 0; k < 3; ++k) m.positions.push_back(to_f(c + Vec3d{U(rng), U(rng), U(rng)} * s));
    m.triangles.push_back({std::uint32_t(3 * i), std::uint32_t(3 * i + 1), std::uint32_t(3 * i + 2)});
  }
  return m;
}

void check_rays(const Mesh& m, int n_rays, std::uint32_t seed) {
  TriangleBvh bvh(m);
  ASSERT_EQ(bvh.triangle_count(), m.triangles.size());
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1, 1);
  int hits = 0;
  for (int i = 0; i < n_rays; ++i) {
    // Half the rays start outside aiming near the centre, half start anywhere in any direction.
    Vec3d o{U(rng) * 3, U(rng) * 3, U(rng) * 3};
    Vec3d d = (i % 2 == 0) ? (Vec3d{U(rng) * 0.7, U(rng) * 0.7, U(rng) * 0.7} - o) * (0.5 + U(rng) * 0.4 + 0.4)
                           : Vec3d{U(rng), U(rng), U(rng)};
    if (i % 7 == 0) d.y = 0;  // axis-parallel components exercise the zero-direction path
    const double tmax = (i % 5 == 0) ? 0.7 : std::numeric_limits<double>::infinity();
    auto a = bvh.intersect(o, d, 0, tmax);
    auto b = brute_ray(m, o, d, 0, tmax);
    ASSERT_EQ(a.has_value(), b.has_value()) << "ray " << i;
    if (!a) continue;
    ++hits;
    EXPECT_NEAR(a->t, b->t, 1e-12 * (1 + b->t)) << "ray " << i;
    if (a->triangle != b->triangle) {  // only allowed for a tie (shared edge/vertex)
      EXPECT_NEAR(a->t, b->t, 1e-12) << "ray " << i;
    } else {
      EXPECT_NEAR(a->u, b->u, 1e-12);
      EXPECT_NEAR(a->v, b->v, 1e-12);
    }
  }
  EXPECT_GT(hits, n_rays / 4);  // the test exercised hits, not just misses
}

void check_points(const Mesh& m, int n_points, std::uint32_t seed) {
  TriangleBvh bvh(m);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1, 1);
  for (int i = 0; i < n_points; ++i) {
    const double spread = (i % 3 == 0) ? 4.0 : 1.3;  // far points and points near the surface
    const Vec3d q{U(rng) * spread, U(rng) * spread, U(rng) * spread};
    auto cp = bvh.closest_point(q);
    ASSERT_TRUE(cp.has_value());
    const double expected = brute_distance(m, q);
    EXPECT_NEAR(cp->distance, expected, 1e-12) << "point " << i;
    EXPECT_NEAR(norm(cp->point - q), cp->distance, 1e-12);
    // The reported point lies on the reported triangle.
    const auto& t = m.triangles[cp->triangle];
    const Vec3d on = sim::closest_point_on_triangle(cp->point, vtx(m, t[0]), vtx(m, t[1]), vtx(m, t[2]));
    EXPECT_LT(norm(on - cp->point), 1e-9);
  }
}

TEST(Bvh, RayHitsMatchBruteForceOnJitteredIcosphere) {
  Mesh m = simtest::icosphere(3, 1.0, {0.1, -0.05, 0.02}, 0.08);
  check_rays(m, 3000, 11);
}

TEST(Bvh, RayHitsMatchBruteForceOnTriangleSoup) { check_rays(triangle_soup(600, 5), 3000, 12); }

TEST(Bvh, ClosestPointsMatchBruteForceOnJitteredIcosphere) {
  Mesh m = simtest::icosphere(3, 1.0, {0.1, -0.05, 0.02}, 0.08);
  check_points(m, 2000, 13);
}

TEST(Bvh, ClosestPointsMatchBruteForceOnTriangleSoup) { check_points(triangle_soup(600, 6), 2000, 14); }

TEST(Bvh, RayThroughSharedEdgesAndVerticesNeverFallsThrough) {
  // A closed icosphere seen from outside: every ray aimed at the centre must hit, including
  // rays aimed exactly at vertices (where 5-6 triangles meet).
  Mesh m = simtest::icosphere(2, 1.0);
  TriangleBvh bvh(m);
  for (const auto& p : m.positions) {
    const Vec3d target = to_d(p);
    const Vec3d o = target * 3.0;
    auto h = bvh.intersect(o, target - o);
    ASSERT_TRUE(h.has_value());
    EXPECT_NEAR(h->t, 1.0, 1e-6);
  }
}

TEST(Bvh, ClosestPointOnTriangleMatchesDenseSampling) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(-1, 1);
  for (int trial = 0; trial < 200; ++trial) {
    const Vec3d a{U(rng), U(rng), U(rng)}, b{U(rng), U(rng), U(rng)}, c{U(rng), U(rng), U(rng)};
    const Vec3d p{U(rng) * 2, U(rng) * 2, U(rng) * 2};
    const Vec3d cp = sim::closest_point_on_triangle(p, a, b, c);
    const double d = norm(cp - p);
    // cp lies in the triangle: barycentric coordinates in [0, 1] and on the plane.
    const Vec3d n = cross(b - a, c - a);
    EXPECT_NEAR(dot(cp - a, n) / norm(n), 0.0, 1e-12);
    const double area2 = dot(n, n);
    const double l1 = dot(cross(c - b, cp - b), n) / area2, l2 = dot(cross(a - c, cp - c), n) / area2;
    EXPECT_GE(l1, -1e-9);
    EXPECT_GE(l2, -1e-9);
    EXPECT_GE(1 - l1 - l2, -1e-9);
    // No sample of the triangle is closer.
    const int N = 60;
    double best = std::numeric_limits<double>::infinity();
    for (int i = 0; i <= N; ++i)
      for (int j = 0; i + j <= N; ++j) {
        const Vec3d s = a + (b - a) * (double(i) / N) + (c - a) * (double(j) / N);
        best = std::min(best, norm(s - p));
      }
    EXPECT_LE(d, best + 1e-12);
    EXPECT_GE(d, best - norm(b - a) / N - norm(c - a) / N);  // and the sampling agrees closely
  }
}

TEST(Bvh, DegenerateTrianglesAreSegmentsForDistanceAndInvisibleToRays) {
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {5, 5, 5}};
  m.triangles = {{0, 1, 2}, {3, 3, 3}};  // collinear, and a point
  TriangleBvh bvh(m);
  auto cp = bvh.closest_point({1.5, 1.0, 0});
  ASSERT_TRUE(cp);
  EXPECT_NEAR(cp->distance, 1.0, 1e-12);
  EXPECT_EQ(cp->triangle, 0u);
  cp = bvh.closest_point({5, 5, 6});
  ASSERT_TRUE(cp);
  EXPECT_NEAR(cp->distance, 1.0, 1e-12);
  EXPECT_EQ(cp->triangle, 1u);
  EXPECT_FALSE(bvh.intersect({1, -1, 0}, {0, 1, 0}).has_value());
  EXPECT_EQ(bvh.triangle_normal(0).x, 0.0);
}

TEST(Bvh, ManyIdenticalCentroidsBuildAndAnswer) {
  // 300 copies of one triangle: no split separates them; the build must still terminate.
  Mesh m;
  m.positions = {{0, 0, 0}, {1, 0, 0}, {0, 1, 0}};
  for (int i = 0; i < 300; ++i) m.triangles.push_back({0, 1, 2});
  TriangleBvh bvh(m);
  auto h = bvh.intersect({0.2, 0.2, 1}, {0, 0, -1});
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 1.0, 1e-15);
  auto cp = bvh.closest_point({0.2, 0.2, -2});
  ASSERT_TRUE(cp);
  EXPECT_NEAR(cp->distance, 2.0, 1e-15);
}

TEST(Bvh, MaxDistanceEmptyMeshAndBadIndices) {
  Mesh m = simtest::icosphere(1, 1.0);
  TriangleBvh bvh(m);
  EXPECT_FALSE(bvh.closest_point({3, 0, 0}, 1.5).has_value());
  auto cp = bvh.closest_point({3, 0, 0}, 2.5);
  ASSERT_TRUE(cp);
  EXPECT_NEAR(cp->distance, 2.0, 0.2);
  const Box3d b = bvh.bounds();
  EXPECT_NEAR(b.max.x, 1.0, 1e-6);
  EXPECT_NEAR(b.min.y, -1.0, 1e-6);

  TriangleBvh empty(Mesh{});
  EXPECT_TRUE(empty.empty());
  EXPECT_FALSE(empty.intersect({0, 0, 0}, {1, 0, 0}).has_value());
  EXPECT_FALSE(empty.closest_point({0, 0, 0}).has_value());

  Mesh bad;
  bad.positions = {{0, 0, 0}, {1, 0, 0}};
  bad.triangles = {{0, 1, 2}};
  try {
    TriangleBvh x(bad);
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.kind(), ErrorKind::invalid_input);
    EXPECT_NE(std::string(e.what()).find("vertex 2"), std::string::npos) << e.what();
  }
}

TEST(Bvh, TminTmaxBoundTheHit) {
  Mesh m = simtest::icosphere(2, 1.0);
  TriangleBvh bvh(m);
  // From the centre outward: the only hit is at the sphere, t ~ 1.
  auto h = bvh.intersect({0, 0, 0}, {1, 0, 0});
  ASSERT_TRUE(h);
  EXPECT_NEAR(h->t, 1.0, 0.05);
  EXPECT_FALSE(bvh.intersect({0, 0, 0}, {1, 0, 0}, 0, 0.5).has_value());
  // From outside, skipping the near side with t_min gives the far side.
  auto far = bvh.intersect({-3, 0, 0}, {1, 0, 0}, 2.5);
  ASSERT_TRUE(far);
  EXPECT_NEAR(far->t, 4.0, 0.05);
}

}  // namespace
