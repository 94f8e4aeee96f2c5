#pragma once
// A known scene rendered into the capture formats whose conventions are easy to get wrong
// (Polycam, 3D Scanner App, ARKitScenes): a tilted plane seen by cameras with known poses and
// intrinsics. The tests back-project what the reader returns and require every valid pixel to
// land on the plane, so a wrong matrix order, GL/CV axes, an un-inverted world-to-camera pose or
// un-rescaled intrinsics moves the points off it by centimetres to metres (the depth is rounded
// to 1 mm, so a correct reader stays within 1.5 mm).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "capture/capture_fixtures.hpp"
#include "scanforge/capture.hpp"

namespace sftest::scene {
using scanforge::Frame;
using scanforge::Mat3d;
using scanforge::Rigid3d;
using scanforge::Vec3d;

/// The plane n . p = c (world coordinates, metres): tilted against every camera below.
struct Plane {
  Vec3d n;
  double c;
};
inline Plane plane() {
  const Vec3d n = scanforge::normalized({0.25, 1.0, 0.4});
  return {n, scanforge::dot(n, Vec3d{0.05, -0.4, -1.2})};
}

/// Pinhole intrinsics (pixels) and the image size they refer to.
struct Pinhole {
  double fx, fy, cx, cy;
  int w, h;
  Pinhole scaled_to(int W, int H) const {
    const double sx = double(W) / w, sy = double(H) / h;
    return {fx * sx, fy * sy, cx * sx, cy * sy, W, H};
  }
};

/// Camera-to-world with CV axes (x right, y down, z forward) at `eye` looking at `target`, rolled
/// by `roll` radians about the view axis; world +Y is up.
inline Rigid3d look_at(Vec3d eye, Vec3d target, double roll) {
  using scanforge::cross;
  using scanforge::normalized;
  const Vec3d z = normalized(target - eye);
  const Vec3d x0 = normalized(cross(z, Vec3d{0, 1, 0}));
  const Vec3d y0 = cross(z, x0);
  const Vec3d x = x0 * std::cos(roll) + y0 * std::sin(roll), y = cross(z, x);
  const Mat3d R{{{x.x, y.x, z.x}, {x.y, y.y, z.y}, {x.z, y.z, z.z}}};  // columns x, y, z
  return {R, eye};
}

/// Three views of the plane from different places, heights and rolls.
inline std::vector<Rigid3d> poses() {
  return {look_at({0.3, 0.9, 0.4}, {0.05, -0.4, -1.2}, 0.2), look_at({-0.6, 0.7, 0.1}, {0.2, -0.45, -1.1}, -0.35),
          look_at({0.1, 1.2, -0.2}, {-0.1, -0.35, -1.4}, 0.5)};
}

/// The same camera with GL axes (x right, y up, z backward): T_gl = T_cv * diag(1, -1, -1, 1).
inline Rigid3d to_gl(const Rigid3d& T) {
  Rigid3d out = T;
  for (int r = 0; r < 3; ++r) {
    out.R.m[r][1] = -T.R.m[r][1];
    out.R.m[r][2] = -T.R.m[r][2];
  }
  return out;
}

/// Axis-angle vector (radians) of a rotation, through its quaternion (stable near 180 degrees).
inline Vec3d axis_angle(const Mat3d& R) {
  const auto& m = R.m;
  double w, x, y, z;
  const double tr = m[0][0] + m[1][1] + m[2][2];
  if (tr > 0) {
    const double s = 2 * std::sqrt(1 + tr);
    w = s / 4, x = (m[2][1] - m[1][2]) / s, y = (m[0][2] - m[2][0]) / s, z = (m[1][0] - m[0][1]) / s;
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    const double s = 2 * std::sqrt(1 + m[0][0] - m[1][1] - m[2][2]);
    w = (m[2][1] - m[1][2]) / s, x = s / 4, y = (m[0][1] + m[1][0]) / s, z = (m[0][2] + m[2][0]) / s;
  } else if (m[1][1] > m[2][2]) {
    const double s = 2 * std::sqrt(1 + m[1][1] - m[0][0] - m[2][2]);
    w = (m[0][2] - m[2][0]) / s, x = (m[0][1] + m[1][0]) / s, y = s / 4, z = (m[1][2] + m[2][1]) / s;
  } else {
    const double s = 2 * std::sqrt(1 + m[2][2] - m[0][0] - m[1][1]);
    w = (m[1][0] - m[0][1]) / s, x = (m[0][2] + m[2][0]) / s, y = (m[1][2] + m[2][1]) / s, z = s / 4;
  }
  const double v = std::sqrt(x * x + y * y + z * z);
  if (v == 0) return {0, 0, 0};
  const double angle = 2 * std::atan2(v, w);
  return {x / v * angle, y / v * angle, z / v * angle};
}

/// Depth in millimetres of the plane seen through K (at the depth size) from T (CV c2w); pixel
/// 0 and pixels seeing the plane outside 0.1 .. 8 m are 0 (no reading).
inline std::vector<std::uint16_t> render_mm(const Rigid3d& T, const Pinhole& K) {
  const Plane P = plane();
  std::vector<std::uint16_t> mm(std::size_t(K.w) * K.h, 0);
  for (int v = 0; v < K.h; ++v)
    for (int u = 0; u < K.w; ++u) {
      const Vec3d d = T.R * Vec3d{(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0};  // ray with camera z = 1
      const double z = (P.c - scanforge::dot(P.n, T.t)) / scanforge::dot(P.n, d);
      if (z > 0.1 && z < 8.0) mm[std::size_t(v) * K.w + u] = std::uint16_t(std::lround(z * 1000));
    }
  mm[0] = 0;
  return mm;
}

/// Back-projects every valid pixel of `f` with its K and pose: the largest distance to the plane
/// (metres) and the number of valid pixels.
struct PlaneFit {
  double max_error_m = 0;
  std::size_t valid = 0;
};
inline PlaneFit fit(const Frame& f) {
  const Plane P = plane();
  PlaneFit out;
  for (int v = 0; v < f.height; ++v)
    for (int u = 0; u < f.width; ++u) {
      const double z = f.depth_m[std::size_t(v) * f.width + u];
      if (z <= 0) continue;
      const Vec3d p = f.T_world_camera * Vec3d{(u - f.K.cx) / f.K.fx * z, (v - f.K.cy) / f.K.fy * z, z};
      out.max_error_m = std::max(out.max_error_m, std::abs(scanforge::dot(P.n, p) - P.c));
      ++out.valid;
    }
  return out;
}

/// Expects every frame of `src` (all `expected` of them) to back-project onto the plane, with
/// the rendered number of valid pixels.
inline void expect_frames_on_plane(scanforge::CaptureSource& src, const std::vector<Rigid3d>& truth,
                                   const Pinhole& depth_K) {
  Frame f;
  std::size_t i = 0;
  while (src.next(f)) {
    SCOPED_TRACE("frame " + f.name);
    ASSERT_LT(i, truth.size());
    ASSERT_EQ(f.width, depth_K.w);
    ASSERT_EQ(f.height, depth_K.h);
    const auto mm = render_mm(truth[i], depth_K);
    std::size_t rendered = 0;
    for (auto v : mm) rendered += v != 0;
    const PlaneFit r = fit(f);
    EXPECT_EQ(r.valid, rendered);
    EXPECT_GT(r.valid, mm.size() * 3 / 4);
    EXPECT_LT(r.max_error_m, 1.5e-3) << "back-projected depth is off the plane";
    EXPECT_EQ(f.depth_m[0], 0.0f);
    ++i;
  }
  EXPECT_EQ(i, truth.size());
}

/// A fixture's capture, written into a fresh temporary folder (`auto& [dir, fx] = written;`).
template <class Fixture>
struct Written {
  sftest::TempDir dir;
  Fixture fx;
  explicit Written(const std::string& tag) : dir(tag) { fx.write(dir.path()); }
};

/// Opens the capture at `root` and checks what every synthetic capture here has: its layout,
/// usable frames with confidence, whether the world is gravity aligned (+Y up), and every frame
/// on the plane. Returns the source rewound.
inline std::unique_ptr<scanforge::CaptureSource> open_scene(const std::filesystem::path& root, const char* layout,
                                                            bool gravity_up, const std::vector<Rigid3d>& truth,
                                                            const Pinhole& depth_K) {
  auto src = scanforge::open_capture(root);
  const scanforge::CaptureInfo& info = src->info();
  EXPECT_EQ(info.layout, layout);
  EXPECT_EQ(info.frames_usable, truth.size());
  EXPECT_TRUE(info.has_confidence);
  EXPECT_EQ(info.world_up.has_value(), gravity_up);
  if (gravity_up && info.world_up) {
    EXPECT_EQ(info.world_up->y, 1.0);
  }
  expect_frames_on_plane(*src, truth, depth_K);
  src->rewind();
  return src;
}

/// One limit lowered from the defaults, and the error open_capture must then give (its kind and
/// two pieces of its message: the file and the limit).
struct LimitCase {
  void (*lower)(scanforge::Limits&);
  scanforge::ErrorKind kind;
  std::string file, limit;
};
inline void expect_limits(const std::filesystem::path& root, const std::vector<LimitCase>& cases) {
  for (const LimitCase& c : cases) {
    SCOPED_TRACE(c.file + " " + c.limit);
    scanforge::CaptureOptions o;
    c.lower(o.limits);
    sftest::expect_error([&] { scanforge::open_capture(root, o); }, c.kind, {c.file, c.limit});
  }
}

/// Calls fn(frame, i) for each of the first n frames of `src` (which must have them).
template <class F>
void each_frame(scanforge::CaptureSource& src, std::size_t n, F&& fn) {
  Frame f;
  for (std::size_t i = 0; i < n; ++i) {
    ASSERT_TRUE(src.next(f));
    SCOPED_TRACE("frame " + f.name);
    fn(f, i);
  }
}

/// `text` with its one occurrence of `from` replaced by `to`.
inline std::string edit(std::string text, const std::string& from, const std::string& to) {
  const auto at = text.find(from);
  EXPECT_NE(at, std::string::npos) << from;
  EXPECT_EQ(text.find(from, at + 1), std::string::npos) << from;
  return at == std::string::npos ? text : text.replace(at, from.size(), to);
}

/// A content for one file of a capture and two pieces of the invalid_input error that
/// open_capture must then give (besides the file's name, which it must always give).
struct BadFile {
  std::string content, a, b;
};
inline void expect_bad_files(const std::filesystem::path& root, const std::filesystem::path& file,
                             const std::vector<BadFile>& cases) {
  const std::string good = sftest::read_bytes(file);
  for (const BadFile& c : cases) {
    std::string shown;  // the content as printable text, for the failure message
    for (char ch : c.content.substr(0, 80)) shown += (ch >= 0x20 && ch < 0x7f) ? std::string(1, ch) : "?";
    SCOPED_TRACE(shown);
    write_text(file, c.content);
    sftest::expect_error([&] { scanforge::open_capture(root); }, scanforge::ErrorKind::invalid_input,
                         {file.string(), c.a, c.b});
  }
  write_text(file, good);
}

/// Confidence map whose pixel k holds levels[(k + frame) % 3] (low, medium, high on the file's scale).
inline std::vector<std::uint8_t> confidence(const Pinhole& K, std::size_t frame, const std::uint8_t (&levels)[3]) {
  std::vector<std::uint8_t> c(std::size_t(K.w) * K.h);
  for (std::size_t k = 0; k < c.size(); ++k) c[k] = levels[(k + frame) % 3];
  return c;
}
inline void expect_confidence(const Frame& f, std::size_t frame) {
  ASSERT_EQ(f.confidence.size(), std::size_t(f.width) * f.height);
  for (std::size_t k = 0; k < f.confidence.size(); ++k)
    ASSERT_EQ(int(f.confidence[k]), int((k + frame) % 3)) << "pixel " << k;
}

/// The headers of a baseline JPEG of w x h (APP0, a comment, the SOF0 frame header), then EOI:
/// enough for a reader that only wants the size.
inline std::string jpeg_header(int w, int h) {
  std::string j = "\xFF\xD8";
  j += std::string("\xFF\xE0\x00\x10JFIF\x00\x01\x01\x00\x00\x01\x00\x01\x00\x00", 18);
  j += std::string("\xFF\xFE\x00\x07hello", 9);
  const char sof[] = {'\xFF', '\xC0', 0, 17, 8, char(h >> 8), char(h & 0xFF), char(w >> 8), char(w & 0xFF), 3,
                      1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1};
  j += std::string(sof, sizeof sof);
  j += "\xFF\xD9";
  return j;
}

inline std::string num(double v) { return sftest::fmt_num(v); }

/// Polycam raw data: keyframes/{depth,confidence,cameras}/<us>.*, images at img_w x img_h.
struct PolycamFixture {
  static constexpr const char* kLayout = "polycam";
  static constexpr bool kGravityUp = true;
  Pinhole K{60.0, 58.0, 31.0, 24.8, 64, 48};  // at the image size
  int depth_w = 16, depth_h = 12;
  std::vector<Rigid3d> T = poses();           // CV c2w, one per frame
  std::vector<long long> ids = {1700000000100000, 1700000000200000, 1700000000300000};
  std::string cameras = "cameras";            // or "corrected_cameras"

  Pinhole depth_K() const { return K.scaled_to(depth_w, depth_h); }
  std::string frame_name(std::size_t i) const { return std::to_string(ids[i]); }
  double frame_time(std::size_t i) const { return double(ids[i]) * 1e-6; }  // names are microseconds
  std::string camera_json(std::size_t i) const {
    const Rigid3d G = to_gl(T[i]);
    std::string j = "{\"blur_score\": 31.5, \"cx\": " + num(K.cx) + ", \"cy\": " + num(K.cy) + ", \"fx\": " + num(K.fx) +
                    ", \"fy\": " + num(K.fy) + ", \"width\": " + std::to_string(K.w) +
                    ", \"height\": " + std::to_string(K.h);
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 4; ++c)
        j += ", \"t_" + std::to_string(r) + std::to_string(c) + "\": " + num(c < 3 ? G.R.m[r][c] : G.t[r]);
    return j + ", \"timestamp\": " + std::to_string(ids[i]) + "}";
  }
  void write(const std::filesystem::path& root) const {
    const std::uint8_t levels[3] = {0, 127, 255};
    for (std::size_t i = 0; i < ids.size(); ++i) {
      const std::string stem = std::to_string(ids[i]);
      const std::filesystem::path kf = root / "keyframes";
      write_bytes(kf / "depth" / (stem + ".png"), png_u16(depth_w, depth_h, render_mm(T[i], depth_K())));
      write_bytes(kf / "confidence" / (stem + ".png"), png_u8(depth_w, depth_h, confidence(depth_K(), i, levels)));
      write_text(kf / cameras / (stem + ".json"), camera_json(i));
      write_text(kf / "images" / (stem + ".jpg"), jpeg_header(K.w, K.h));
    }
  }
};

/// 3D Scanner App "All Data": depth_NNNNN.png, conf_NNNNN.png, frame_NNNNN.{json,jpg}.
struct Scanner3dFixture {
  static constexpr const char* kLayout = "scanner3d";
  static constexpr bool kGravityUp = true;
  Pinhole K{45.0, 44.0, 23.2, 17.9, 48, 36};  // at the JPG size
  int depth_w = 16, depth_h = 12;
  std::vector<Rigid3d> T = poses();

  Pinhole depth_K() const { return K.scaled_to(depth_w, depth_h); }
  std::string frame_name(std::size_t i) const { return "frame_" + pad5(i); }
  double frame_time(std::size_t i) const { return 100.0 + 0.5 * double(i); }  // the JSON's "time"
  static std::string pad5(std::size_t i) {
    char b[32];
    std::snprintf(b, sizeof b, "%05zu", i);
    return b;
  }
  std::string frame_json(std::size_t i) const {
    const Rigid3d G = to_gl(T[i]);
    std::string pose, k;
    for (int r = 0; r < 4; ++r)
      for (int c = 0; c < 4; ++c) {
        const double v = r == 3 ? (c == 3 ? 1.0 : 0.0) : (c < 3 ? G.R.m[r][c] : G.t[r]);
        pose += (pose.empty() ? "" : ", ") + num(v);
      }
    const double km[9] = {K.fx, 0, K.cx, 0, K.fy, K.cy, 0, 0, 1};
    for (double v : km) k += (k.empty() ? "" : ", ") + num(v);
    return "{\"averageAngularVelocity\": 0.1, \"cameraPoseARFrame\": [" + pose + "], \"frame_index\": " +
           std::to_string(i) + ", \"intrinsics\": [" + k + "], \"motionQuality\": 1, \"time\": " +
           num(100.0 + 0.5 * double(i)) + "}";
  }
  void write(const std::filesystem::path& root) const {
    const std::uint8_t levels[3] = {0, 1, 2};
    for (std::size_t i = 0; i < T.size(); ++i) {
      const std::string n = pad5(i);
      write_bytes(root / ("depth_" + n + ".png"), png_u16(depth_w, depth_h, render_mm(T[i], depth_K())));
      write_bytes(root / ("conf_" + n + ".png"), png_u8(depth_w, depth_h, confidence(depth_K(), i, levels)));
      write_text(root / ("frame_" + n + ".json"), frame_json(i));
      write_text(root / ("frame_" + n + ".jpg"), jpeg_header(K.w, K.h));
    }
    write_text(root / "info.json", "{\"device\": \"iPhone 15 Pro\"}");
  }
};

/// ARKitScenes video folder: lowres_depth/, confidence/, lowres_wide_intrinsics/, lowres_wide.traj.
struct ArkitScenesFixture {
  static constexpr const char* kLayout = "arkitscenes";
  static constexpr bool kGravityUp = false;  // the dataset's world
  Pinhole K{14.0, 13.5, 7.6, 5.9, 16, 12};  // the .pincam size (= the depth size in the dataset)
  int depth_w = 16, depth_h = 12;
  std::vector<Rigid3d> T = poses();
  std::string vid = "41069025";
  std::vector<std::string> ts = {"6845.759", "6845.859", "6845.959"};  // file-name timestamps
  /// Offset of each frame's trajectory line from its name's timestamp (the names round to 1 ms).
  std::vector<double> traj_offset_s = {0.0004, -0.0003, 0.0};
  std::string extra_traj;  // lines appended to lowres_wide.traj

  Pinhole depth_K() const { return K.scaled_to(depth_w, depth_h); }
  std::string frame_name(std::size_t i) const { return vid + "_" + ts[i]; }
  double frame_time(std::size_t i) const { return std::stod(ts[i]); }
  static std::string traj_line(double t, const Rigid3d& T_world_camera) {
    const Rigid3d W = T_world_camera.inverse();  // the file stores world-to-camera
    const Vec3d r = axis_angle(W.R);
    char b[256];
    std::snprintf(b, sizeof b, "%.6f %.17g %.17g %.17g %.17g %.17g %.17g\n", t, r.x, r.y, r.z, W.t.x, W.t.y, W.t.z);
    return b;
  }
  std::string pincam() const {
    return std::to_string(K.w) + " " + std::to_string(K.h) + " " + num(K.fx) + " " + num(K.fy) + " " + num(K.cx) +
           " " + num(K.cy) + "\n";
  }
  void write(const std::filesystem::path& root) const {
    const std::uint8_t levels[3] = {0, 1, 2};
    std::string traj;
    for (std::size_t i = 0; i < T.size(); ++i) {
      const std::string stem = vid + "_" + ts[i];
      write_bytes(root / "lowres_depth" / (stem + ".png"), png_u16(depth_w, depth_h, render_mm(T[i], depth_K())));
      write_bytes(root / "confidence" / (stem + ".png"), png_u8(depth_w, depth_h, confidence(depth_K(), i, levels)));
      write_text(root / "lowres_wide_intrinsics" / (stem + ".pincam"), pincam());
      traj += traj_line(std::stod(ts[i]) + traj_offset_s[i], T[i]);
    }
    write_text(root / "lowres_wide.traj", traj + extra_traj);
  }
};

}  // namespace sftest::scene
