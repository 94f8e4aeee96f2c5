#pragma once
// Helpers for the simulator tests: test meshes built in code, and an independent PNG reader
// (libpng directly, not the project's decoder) so the encoder is checked against libpng itself.
#include <png.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <map>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "scanforge/mesh.hpp"

namespace simtest {

using scanforge::Mesh;
using scanforge::Vec3f;

/// Icosphere of radius `radius` centred at `centre`, `subdiv` subdivisions (20 * 4^subdiv
/// triangles, outward CCW); `jitter` perturbs each vertex radius by up to that fraction.
inline Mesh icosphere(int subdiv, double radius = 1.0, scanforge::Vec3d centre = {}, double jitter = 0,
                      std::uint32_t seed = 7) {
  const double t = (1.0 + std::sqrt(5.0)) / 2.0;
  std::vector<scanforge::Vec3d> v = {{-1, t, 0}, {1, t, 0},  {-1, -t, 0}, {1, -t, 0},
                                     {0, -1, t}, {0, 1, t},  {0, -1, -t}, {0, 1, -t},
                                     {t, 0, -1}, {t, 0, 1},  {-t, 0, -1}, {-t, 0, 1}};
  for (auto& p : v) p = scanforge::normalized(p);
  std::vector<std::array<std::uint32_t, 3>> f = {
      {0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
      {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
      {3, 8, 9},  {4, 9, 5},  {2, 4, 11},  {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (int s = 0; s < subdiv; ++s) {
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::uint32_t> mid;
    auto midpoint = [&](std::uint32_t a, std::uint32_t b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back(scanforge::normalized((v[a] + v[b]) * 0.5));
      return mid[key] = std::uint32_t(v.size() - 1);
    };
    std::vector<std::array<std::uint32_t, 3>> g;
    for (auto& tri : f) {
      std::uint32_t a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, c});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], c, b});
      g.push_back({a, b, c});
    }
    f = std::move(g);
  }
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> U(-1, 1);
  Mesh m;
  for (auto& p : v) m.positions.push_back(scanforge::to_f(centre + p * (radius * (1 + jitter * U(rng)))));
  m.triangles = f;
  return m;
}

/// Axis-aligned box mesh (12 triangles, outward CCW).
inline Mesh box_mesh(scanforge::Vec3d lo, scanforge::Vec3d hi) {
  Mesh m;
  for (int i = 0; i < 8; ++i)
    m.positions.push_back(scanforge::to_f({(i & 1) ? hi.x : lo.x, (i & 2) ? hi.y : lo.y, (i & 4) ? hi.z : lo.z}));
  m.triangles = {{0, 2, 3}, {0, 3, 1}, {4, 5, 7}, {4, 7, 6}, {0, 1, 5}, {0, 5, 4},
                 {2, 6, 7}, {2, 7, 3}, {0, 4, 6}, {0, 6, 2}, {1, 3, 7}, {1, 7, 5}};
  return m;
}

struct GrayPng {
  int width = 0, height = 0, bit_depth = 0, color_type = -1;
  std::vector<std::uint16_t> pixels;
};

/// Decodes a grayscale PNG with libpng's simplified-free classic API (throws std::runtime_error).
inline GrayPng decode_gray_png(const std::string& bytes) {
  struct Reader {
    const std::string* s;
    std::size_t pos;
  } reader{&bytes, 0};
  GrayPng out;
  png_structp png = png_create_read_struct(PNG_LIBPNG_VER_STRING, nullptr, nullptr, nullptr);
  png_infop info = png_create_info_struct(png);
  std::vector<png_byte> data;
  std::vector<png_bytep> rows;
  if (setjmp(png_jmpbuf(png))) {
    png_destroy_read_struct(&png, &info, nullptr);
    throw std::runtime_error("libpng could not decode the PNG");
  }
  png_set_read_fn(png, &reader, [](png_structp p, png_bytep dst, png_size_t n) {
    auto* r = static_cast<Reader*>(png_get_io_ptr(p));
    if (r->pos + n > r->s->size()) png_error(p, "truncated");
    std::memcpy(dst, r->s->data() + r->pos, n);
    r->pos += n;
  });
  png_read_info(png, info);
  out.width = int(png_get_image_width(png, info));
  out.height = int(png_get_image_height(png, info));
  out.bit_depth = png_get_bit_depth(png, info);
  out.color_type = png_get_color_type(png, info);
  const std::size_t rowbytes = png_get_rowbytes(png, info);
  data.resize(rowbytes * std::size_t(out.height));
  rows.resize(std::size_t(out.height));
  for (int y = 0; y < out.height; ++y) rows[std::size_t(y)] = data.data() + rowbytes * std::size_t(y);
  png_read_image(png, rows.data());
  png_read_end(png, nullptr);
  png_destroy_read_struct(&png, &info, nullptr);
  out.pixels.resize(std::size_t(out.width) * std::size_t(out.height));
  for (std::size_t i = 0; i < out.pixels.size(); ++i)
    out.pixels[i] = out.bit_depth == 16 ? std::uint16_t((data[2 * i] << 8) | data[2 * i + 1]) : data[i];
  return out;
}

}  // namespace simtest
