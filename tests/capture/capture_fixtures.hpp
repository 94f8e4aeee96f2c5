#pragma once
// Small synthetic capture folders for the reader tests, written with libpng/OpenEXR directly.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "common/test_util.hpp"
#include "image/test_writers.hpp"
#include "scanforge/capture.hpp"
#include "scanforge/error.hpp"

namespace sftest {

inline void write_text(const std::filesystem::path& p, const std::string& text) { write_bytes(p, text); }

inline std::string pad6(long long id) {
  std::string s = std::to_string(id);
  return std::string(s.size() < 6 ? 6 - s.size() : 0, '0') + s;
}

/// Expects open_capture / next to throw Error(kind) whose message contains every needle.
template <class F>
std::string expect_error(F&& f, scanforge::ErrorKind kind, std::initializer_list<std::string> needles) {
  try {
    f();
    ADD_FAILURE() << "no error thrown";
  } catch (const scanforge::Error& e) {
    EXPECT_EQ(int(e.kind()), int(kind)) << e.what();
    for (const auto& n : needles)
      EXPECT_NE(std::string(e.what()).find(n), std::string::npos) << "message \"" << e.what() << "\" lacks \"" << n << "\"";
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "message must be one line";
    return e.what();
  }
  return {};
}

/// Depth pattern in millimetres for frame `id`: distinct per pixel and frame, with zeros.
inline std::vector<std::uint16_t> depth_mm(int w, int h, long long id) {
  std::vector<std::uint16_t> v(std::size_t(w) * h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) v[std::size_t(y) * w + x] = std::uint16_t(500 + 100 * id + 10 * y + x);
  v[0] = 0;  // invalid
  return v;
}

struct QuatPose {
  double x, y, z, qx, qy, qz, qw;
};

/// A Stray Scanner folder: depth/NNNNNN.png (w x h), confidence (optional), odometry.csv with
/// a header, camera_matrix.csv at 1920x1440.
struct StrayFixture {
  int w = 8, h = 6;
  std::vector<long long> ids = {0, 1, 2, 3};
  std::vector<QuatPose> poses;  // one per id; default: a small walk
  bool confidence = true;
  bool header = true;           // false: old 7-column layout without header
  double fx = 1352.0, cx = 962.0, cy = 723.0;

  StrayFixture() {
    for (int i = 0; i < 4; ++i) poses.push_back({0.1 * i, 0.0, -0.05 * i, 0.0, 0.0, 0.0, 1.0});
  }

  void write(const std::filesystem::path& root) const {
    std::string odo = header ? "timestamp, frame, x, y, z, qx, qy, qz, qw\n" : "";
    for (std::size_t i = 0; i < ids.size(); ++i) {
      const auto& p = poses[i];
      write_bytes(root / "depth" / (pad6(ids[i]) + ".png"), png_u16(w, h, depth_mm(w, h, ids[i])));
      if (confidence) {
        std::vector<std::uint8_t> c(std::size_t(w) * h);
        for (std::size_t k = 0; k < c.size(); ++k) c[k] = std::uint8_t((k + ids[i]) % 3);
        write_bytes(root / "confidence" / (pad6(ids[i]) + ".png"), png_u8(w, h, c));
      }
      char line[512];
      if (header)
        std::snprintf(line, sizeof line, "%.6f, %s, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g\n", 1000.0 + ids[i] / 60.0,
                      pad6(ids[i]).c_str(), p.x, p.y, p.z, p.qx, p.qy, p.qz, p.qw);
      else
        std::snprintf(line, sizeof line, "%.9g, %.9g, %.9g, %.9g, %.9g, %.9g, %.9g\n", p.x, p.y, p.z, p.qx, p.qy, p.qz,
                      p.qw);
      odo += line;
    }
    write_text(root / "odometry.csv", odo);
    char k[256];
    std::snprintf(k, sizeof k, "%.7g, 0.0, %.7g\n0.0, %.7g, %.7g\n0.0, 0.0, 1.0\n", fx, cx, fx, cy);
    write_text(root / "camera_matrix.csv", k);
  }
};

inline std::string fmt_num(double v) {
  if (std::isnan(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

}  // namespace sftest
