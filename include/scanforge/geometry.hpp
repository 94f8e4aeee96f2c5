#pragma once
/// \file geometry.hpp
/// Plain geometric value types used at the public boundary. No third-party types.
/// Conventions: right-handed, metres unless a name says otherwise; a transform named
/// T_A_B maps coordinates in frame B to frame A (p_A = T_A_B * p_B).
#include <array>
#include <cmath>
#include <cstdint>

namespace scanforge {

struct Vec3d {
  double x = 0, y = 0, z = 0;
  constexpr double& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
  constexpr double operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};
struct Vec3f {
  float x = 0, y = 0, z = 0;
  constexpr float& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
  constexpr float operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
};

constexpr Vec3d operator+(Vec3d a, Vec3d b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
constexpr Vec3d operator-(Vec3d a, Vec3d b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
constexpr Vec3d operator*(Vec3d a, double s) { return {a.x * s, a.y * s, a.z * s}; }
constexpr Vec3d operator*(double s, Vec3d a) { return a * s; }
constexpr double dot(Vec3d a, Vec3d b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
constexpr Vec3d cross(Vec3d a, Vec3d b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3d a) { return std::sqrt(dot(a, a)); }
inline Vec3d normalized(Vec3d a) {
  double n = norm(a);
  return n > 0 ? a * (1.0 / n) : a;
}
constexpr Vec3d to_d(Vec3f a) { return {a.x, a.y, a.z}; }
constexpr Vec3f to_f(Vec3d a) { return {float(a.x), float(a.y), float(a.z)}; }

/// Row-major 3x3 matrix: m[r][c].
struct Mat3d {
  double m[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  static constexpr Mat3d identity() { return {}; }
};
constexpr Vec3d operator*(const Mat3d& A, Vec3d v) {
  return {A.m[0][0] * v.x + A.m[0][1] * v.y + A.m[0][2] * v.z,
          A.m[1][0] * v.x + A.m[1][1] * v.y + A.m[1][2] * v.z,
          A.m[2][0] * v.x + A.m[2][1] * v.y + A.m[2][2] * v.z};
}
constexpr Mat3d operator*(const Mat3d& A, const Mat3d& B) {
  Mat3d C;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c)
      C.m[r][c] = A.m[r][0] * B.m[0][c] + A.m[r][1] * B.m[1][c] + A.m[r][2] * B.m[2][c];
  return C;
}
constexpr Mat3d transpose(const Mat3d& A) {
  Mat3d T;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) T.m[r][c] = A.m[c][r];
  return T;
}

/// Rigid transform p_A = R * p_B + t (named T_A_B by its users).
struct Rigid3d {
  Mat3d R;
  Vec3d t;
  static constexpr Rigid3d identity() { return {}; }
  constexpr Vec3d operator*(Vec3d p) const { return R * p + t; }
  constexpr Rigid3d operator*(const Rigid3d& o) const { return {R * o.R, R * o.t + t}; }
  constexpr Rigid3d inverse() const {
    Mat3d Rt = transpose(R);
    Vec3d ti = Rt * t;
    return {Rt, {-ti.x, -ti.y, -ti.z}};
  }
};

/// Rotation from a unit quaternion (x, y, z, w = scalar). Not normalised here.
inline Mat3d quat_to_matrix(double qx, double qy, double qz, double qw) {
  Mat3d R;
  R.m[0][0] = 1 - 2 * (qy * qy + qz * qz);
  R.m[0][1] = 2 * (qx * qy - qz * qw);
  R.m[0][2] = 2 * (qx * qz + qy * qw);
  R.m[1][0] = 2 * (qx * qy + qz * qw);
  R.m[1][1] = 1 - 2 * (qx * qx + qz * qz);
  R.m[1][2] = 2 * (qy * qz - qx * qw);
  R.m[2][0] = 2 * (qx * qz - qy * qw);
  R.m[2][1] = 2 * (qy * qz + qx * qw);
  R.m[2][2] = 1 - 2 * (qx * qx + qy * qy);
  return R;
}

/// Rotation about an axis-angle vector (radians; its length is the angle), Rodrigues' formula.
inline Mat3d rotation_from_vector(Vec3d r) {
  const double angle = norm(r);
  Mat3d R;
  if (!(angle > 0)) return R;
  const Vec3d a = r * (1.0 / angle);
  const double c = std::cos(angle), s = std::sin(angle), C = 1 - c;
  R.m[0][0] = c + a.x * a.x * C;
  R.m[0][1] = a.x * a.y * C - a.z * s;
  R.m[0][2] = a.x * a.z * C + a.y * s;
  R.m[1][0] = a.y * a.x * C + a.z * s;
  R.m[1][1] = c + a.y * a.y * C;
  R.m[1][2] = a.y * a.z * C - a.x * s;
  R.m[2][0] = a.z * a.x * C - a.y * s;
  R.m[2][1] = a.z * a.y * C + a.x * s;
  R.m[2][2] = c + a.z * a.z * C;
  return R;
}

/// Axis-aligned box in world coordinates (metres).
struct Box3d {
  Vec3d min, max;
  constexpr Vec3d size() const { return max - min; }
  constexpr bool valid() const { return max.x > min.x && max.y > min.y && max.z > min.z; }
};

}  // namespace scanforge
