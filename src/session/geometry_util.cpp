// Small geometry the session needs and nothing else in the project provides: a symmetric 3x3
// eigen-solver (Jacobi; exact enough for plane normals and fast for 3x3), a least-squares plane,
// a 2-D convex hull (Andrew's monotone chain) and the minimum-area enclosing rectangle (one
// side of it is collinear with a hull edge, so trying every edge is exact).
#include <algorithm>
#include <cmath>
#include <limits>

#include "session/session_internal.hpp"

namespace scanforge::session_detail {

void symmetric_eigen(const double A_in[3][3], double values[3], Vec3d vectors[3]) {
  double A[3][3], V[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) A[r][c] = A_in[r][c];
  for (int sweep = 0; sweep < 50; ++sweep) {
    double off = std::fabs(A[0][1]) + std::fabs(A[0][2]) + std::fabs(A[1][2]);
    double scale = std::fabs(A[0][0]) + std::fabs(A[1][1]) + std::fabs(A[2][2]);
    if (off <= 1e-15 * (scale + 1e-300)) break;
    for (int p = 0; p < 2; ++p)
      for (int q = p + 1; q < 3; ++q) {
        if (std::fabs(A[p][q]) < 1e-300) continue;
        const double theta = (A[q][q] - A[p][p]) / (2 * A[p][q]);
        const double t = (theta >= 0 ? 1.0 : -1.0) / (std::fabs(theta) + std::sqrt(theta * theta + 1));
        const double c = 1 / std::sqrt(t * t + 1), s = t * c;
        for (int k = 0; k < 3; ++k) {  // A <- A J
          const double akp = A[k][p], akq = A[k][q];
          A[k][p] = c * akp - s * akq;
          A[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < 3; ++k) {  // A <- J^T A
          const double apk = A[p][k], aqk = A[q][k];
          A[p][k] = c * apk - s * aqk;
          A[q][k] = s * apk + c * aqk;
        }
        for (int k = 0; k < 3; ++k) {
          const double vkp = V[k][p], vkq = V[k][q];
          V[k][p] = c * vkp - s * vkq;
          V[k][q] = s * vkp + c * vkq;
        }
      }
  }
  int order[3] = {0, 1, 2};
  std::sort(order, order + 3, [&](int a, int b) { return A[a][a] < A[b][b]; });
  for (int i = 0; i < 3; ++i) {
    values[i] = A[order[i]][order[i]];
    vectors[i] = {V[0][order[i]], V[1][order[i]], V[2][order[i]]};
  }
}

bool fit_plane_lsq(std::span<const Vec3d> pts, Vec3d& normal, Vec3d& centroid) {
  if (pts.size() < 3) return false;
  Vec3d c{0, 0, 0};
  for (const Vec3d& p : pts) c = c + p;
  c = c * (1.0 / double(pts.size()));
  double C[3][3] = {};
  for (const Vec3d& p : pts) {
    const Vec3d d = p - c;
    for (int r = 0; r < 3; ++r)
      for (int k = 0; k < 3; ++k) C[r][k] += d[r] * d[k];
  }
  double vals[3];
  Vec3d vecs[3];
  symmetric_eigen(C, vals, vecs);
  normal = normalized(vecs[0]);
  centroid = c;
  return norm(normal) > 0.5;
}

std::vector<Vec2d> convex_hull(std::vector<Vec2d> p) {
  std::sort(p.begin(), p.end(), [](const Vec2d& a, const Vec2d& b) { return a.x < b.x || (a.x == b.x && a.y < b.y); });
  p.erase(std::unique(p.begin(), p.end(), [](const Vec2d& a, const Vec2d& b) { return a.x == b.x && a.y == b.y; }),
          p.end());
  if (p.size() < 3) return p;
  auto cross2 = [](const Vec2d& o, const Vec2d& a, const Vec2d& b) {
    return (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
  };
  std::vector<Vec2d> h(2 * p.size());
  std::size_t k = 0;
  for (std::size_t i = 0; i < p.size(); ++i) {
    while (k >= 2 && cross2(h[k - 2], h[k - 1], p[i]) <= 0) --k;
    h[k++] = p[i];
  }
  for (std::size_t i = p.size() - 1, t = k + 1; i > 0; --i) {
    while (k >= t && cross2(h[k - 2], h[k - 1], p[i - 1]) <= 0) --k;
    h[k++] = p[i - 1];
  }
  h.resize(k - 1);
  return h;
}

double polygon_area(std::span<const Vec2d> poly) {
  double a = 0;
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Vec2d& p = poly[i];
    const Vec2d& q = poly[(i + 1) % poly.size()];
    a += p.x * q.y - q.x * p.y;
  }
  return std::fabs(0.5 * a);
}

Vec2d min_area_rectangle_axis(std::span<const Vec2d> hull) {
  Vec2d best{1, 0};
  double best_area = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < hull.size(); ++i) {
    const Vec2d& a = hull[i];
    const Vec2d& b = hull[(i + 1) % hull.size()];
    double dx = b.x - a.x, dy = b.y - a.y, n = std::hypot(dx, dy);
    if (!(n > 1e-12)) continue;
    dx /= n;
    dy /= n;
    double lo_u = 1e300, hi_u = -1e300, lo_v = 1e300, hi_v = -1e300;
    for (const Vec2d& p : hull) {
      const double u = p.x * dx + p.y * dy, v = -p.x * dy + p.y * dx;
      lo_u = std::min(lo_u, u), hi_u = std::max(hi_u, u);
      lo_v = std::min(lo_v, v), hi_v = std::max(hi_v, v);
    }
    const double area = (hi_u - lo_u) * (hi_v - lo_v);
    if (area < best_area * (1 - 1e-9)) {
      best_area = area;
      best = {dx, dy};
    }
  }
  return best;
}

Mat3d from_columns(const Vec3d& x, const Vec3d& y, const Vec3d& z) {
  Mat3d R;
  for (int r = 0; r < 3; ++r) {
    R.m[r][0] = x[r];
    R.m[r][1] = y[r];
    R.m[r][2] = z[r];
  }
  return R;
}

}  // namespace scanforge::session_detail
