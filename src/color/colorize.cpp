// Vertex colours from a capture's colour images (scanforge/color.hpp for the method).
//
// One pass over the capture's frames after the mesh exists: per frame with a colour image, the
// depth map decides which vertices the frame sees (the vertex must lie on the measured surface
// at its pixel, so an occluded vertex is not painted with its occluder's colour), and the
// colour image, decoded at about twice the depth map's width (libjpeg's DCT scaling makes the
// 1920x1440 JPEGs of a phone cheap), gives each seen vertex a bilinear sample. The vertices are
// split among threads within a frame and the frames are taken in capture order, so the sums,
// and the colours, are the same for any thread count.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <string>
#include <vector>

#include <oneapi/tbb/parallel_for.h>

#include "image/image_io.hpp"
#include "scanforge/color.hpp"
#include "scanforge/error.hpp"

namespace scanforge {
namespace {

constexpr std::array<std::uint8_t, 3> kUnseenGrey{190, 190, 190};

/// Area-weighted vertex normals (the mesh's own when it has them).
std::vector<Vec3f> vertex_normals(const Mesh& m) {
  if (m.normals.size() == m.positions.size()) return m.normals;
  std::vector<Vec3d> acc(m.positions.size());
  for (const auto& t : m.triangles) {
    const Vec3d a = to_d(m.positions[t[0]]), b = to_d(m.positions[t[1]]), c = to_d(m.positions[t[2]]);
    const Vec3d n = cross(b - a, c - a);  // twice the area, outward for counter-clockwise triangles
    for (int k = 0; k < 3; ++k) acc[t[k]] = acc[t[k]] + n;
  }
  std::vector<Vec3f> out(acc.size());
  for (std::size_t i = 0; i < acc.size(); ++i) out[i] = to_f(normalized(acc[i]));
  return out;
}

/// Bilinear sample of an RGB image at (x, y) in pixels (pixel centres at integers), clamped.
void sample(const image::ImageRgb8& img, float x, float y, float out[3]) {
  x = std::clamp(x, 0.0f, float(img.width - 1));
  y = std::clamp(y, 0.0f, float(img.height - 1));
  const int x0 = std::min(int(x), img.width - 1), y0 = std::min(int(y), img.height - 1);
  const int x1 = std::min(x0 + 1, img.width - 1), y1 = std::min(y0 + 1, img.height - 1);
  const float fx = x - float(x0), fy = y - float(y0);
  const auto& p00 = img.pixels[std::size_t(y0) * img.width + x0];
  const auto& p10 = img.pixels[std::size_t(y0) * img.width + x1];
  const auto& p01 = img.pixels[std::size_t(y1) * img.width + x0];
  const auto& p11 = img.pixels[std::size_t(y1) * img.width + x1];
  for (int c = 0; c < 3; ++c) {
    const float top = float(p00[c]) + fx * (float(p10[c]) - float(p00[c]));
    const float bottom = float(p01[c]) + fx * (float(p11[c]) - float(p01[c]));
    out[c] = top + fy * (bottom - top);
  }
}

/// Colours for the vertices no frame saw: ring by ring outwards from the seen ones, each new
/// vertex the mean of its neighbours coloured in earlier rings (so the order of the vertices
/// within a ring does not matter). Returns how many were filled.
std::size_t fill_unseen(const Mesh& m, std::vector<std::array<float, 3>>& rgb, std::vector<std::uint8_t>& known) {
  const std::size_t n = m.positions.size();
  std::vector<std::uint32_t> start(n + 1, 0), adj;
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) start[t[k] + 1] += 2;
  for (std::size_t i = 0; i < n; ++i) start[i + 1] += start[i];
  adj.resize(start[n]);
  std::vector<std::uint32_t> pos(start.begin(), start.end() - 1);
  for (const auto& t : m.triangles)
    for (int k = 0; k < 3; ++k) {
      adj[pos[t[k]]++] = t[(k + 1) % 3];
      adj[pos[t[k]]++] = t[(k + 2) % 3];
    }
  // The first ring: unseen vertices with a seen neighbour; each next ring: the unseen
  // neighbours of the ring just coloured (a breadth-first front, so the work is linear in the
  // mesh however deep the unseen parts are).
  std::size_t filled = 0;
  std::vector<std::uint8_t> queued(n, 0);
  std::vector<std::uint32_t> ring, next;
  for (std::uint32_t v = 0; v < n; ++v) {
    if (known[v]) continue;
    for (std::uint32_t e = start[v]; e < start[v + 1]; ++e)
      if (known[adj[e]]) {
        ring.push_back(v);
        queued[v] = 1;
        break;
      }
  }
  std::vector<std::array<float, 3>> value;
  while (!ring.empty()) {
    value.assign(ring.size(), {0, 0, 0});
    for (std::size_t i = 0; i < ring.size(); ++i) {
      const std::uint32_t v = ring[i];
      float count = 0;
      for (std::uint32_t e = start[v]; e < start[v + 1]; ++e)
        if (known[adj[e]]) {
          for (int c = 0; c < 3; ++c) value[i][c] += rgb[adj[e]][c];
          count += 1;
        }
      for (int c = 0; c < 3; ++c) value[i][c] /= count;
    }
    next.clear();
    for (std::size_t i = 0; i < ring.size(); ++i) {
      rgb[ring[i]] = value[i];
      known[ring[i]] = 1;
    }
    for (const std::uint32_t v : ring)
      for (std::uint32_t e = start[v]; e < start[v + 1]; ++e) {
        const std::uint32_t w = adj[e];
        if (!known[w] && !queued[w]) {
          queued[w] = 1;
          next.push_back(w);
        }
      }
    filled += ring.size();
    ring.swap(next);
  }
  return filled;
}

}  // namespace

double color_tolerance_for_voxel(double voxel_size_m) { return std::max(3 * voxel_size_m, 0.006); }

std::string no_color_images_message(const CaptureInfo& info) {
  return info.root.string() + ": this capture has no colour images to colour the mesh from" +
         (info.color_note.empty()
              ? std::string(" (ScanForge reads the still images beside the depth maps: Record3D rgb/N.jpg, 7-Scenes "
                            "and 3DMatch frame-N.color.jpg|png, Redwood color/, Polycam keyframes/images/, 3D "
                            "Scanner App frame_N.jpg, ARKitScenes lowres_wide/, Stray Scanner rgb/NNNNNN.jpg)")
              : "; " + info.color_note);
}

ColorStats color_mesh_from_capture(Mesh& mesh, const Rigid3d& T_world_mesh, CaptureSource& capture,
                                   const ColorOptions& opt) {
  const auto t0 = std::chrono::steady_clock::now();
  const CaptureInfo& info = capture.info();
  ColorStats st;
  st.frames_with_color = info.frames_with_color;
  st.vertices = mesh.positions.size();
  if (info.frames_with_color == 0) throw Error(ErrorKind::invalid_input, no_color_images_message(info));
  const std::size_t n = mesh.positions.size();
  // World positions and normals, in float: what the per-frame loop reads.
  std::vector<Vec3f> P(n), N = vertex_normals(mesh);
  for (std::size_t i = 0; i < n; ++i) {
    P[i] = to_f(T_world_mesh * to_d(mesh.positions[i]));
    N[i] = to_f(T_world_mesh.R * to_d(N[i]));
  }
  std::vector<std::array<float, 4>> acc(n, {0, 0, 0, 0});  // weighted r, g, b and the weight
  const double tol_min = opt.surface_tolerance_m > 0 ? opt.surface_tolerance_m : 0.006;
  const float min_cos = float(opt.min_cos);

  capture.rewind();
  Frame f;
  std::size_t read = 0;
  const std::size_t total = std::max<std::size_t>(1, info.frames_with_color);
  while (capture.next_with_color(f)) {
    ++read;
    if (opt.progress) opt.progress(std::min(1.0, double(read) / double(total)));
    double scale = 1;
    const image::ImageRgb8 img = image::read_color_image(f.color_path, opt.limits, 2 * f.width, &scale);
    const double sx = double(img.width) / f.width, sy = double(img.height) / f.height;
    if (std::abs(sx / sy - 1.0) > 0.02)
      throw Error(ErrorKind::invalid_input,
                  f.color_path.string() + ": wrong image size: the colour image is " + std::to_string(img.width) + "x" +
                      std::to_string(img.height) + (scale != 1 ? " (decoded at 1/" + std::to_string(int(std::lround(1 / scale))) + " size)" : std::string()) +
                      ", its depth map " + std::to_string(f.width) + "x" + std::to_string(f.height) +
                      ": another aspect ratio, so the depth camera's intrinsics cannot be scaled to it");
    if (const auto it = opt.poses.find(f.index); it != opt.poses.end()) f.T_world_camera = it->second;
    const Rigid3d Tcw = f.T_world_camera.inverse();
    const float R[3][3] = {{float(Tcw.R.m[0][0]), float(Tcw.R.m[0][1]), float(Tcw.R.m[0][2])},
                           {float(Tcw.R.m[1][0]), float(Tcw.R.m[1][1]), float(Tcw.R.m[1][2])},
                           {float(Tcw.R.m[2][0]), float(Tcw.R.m[2][1]), float(Tcw.R.m[2][2])}};
    const float t[3] = {float(Tcw.t.x), float(Tcw.t.y), float(Tcw.t.z)};
    const Vec3f eye = to_f(f.T_world_camera.t);
    const float fx = float(f.K.fx), fy = float(f.K.fy), cx = float(f.K.cx), cy = float(f.K.cy);
    const float csx = float(sx), csy = float(sy);
    const int W = f.width, H = f.height;
    const bool conf = !f.confidence.empty();
    std::atomic<bool> used{false};
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, n, 4096), [&](const tbb::blocked_range<std::size_t>& r) {
      bool seen_here = false;
      for (std::size_t i = r.begin(); i < r.end(); ++i) {
        const Vec3f p = P[i];
        const float xc = R[0][0] * p.x + R[0][1] * p.y + R[0][2] * p.z + t[0];
        const float yc = R[1][0] * p.x + R[1][1] * p.y + R[1][2] * p.z + t[1];
        const float zc = R[2][0] * p.x + R[2][1] * p.y + R[2][2] * p.z + t[2];
        if (!(zc > 0.02f)) continue;
        const float u = fx * xc / zc + cx, v = fy * yc / zc + cy;
        if (!(u > -0.5f && v > -0.5f && u < float(W) - 0.5f && v < float(H) - 0.5f)) continue;
        const int iu = std::min(int(u + 0.5f), W - 1), iv = std::min(int(v + 0.5f), H - 1);
        const std::size_t pix = std::size_t(iv) * W + iu;
        const float d = f.depth_m[pix];
        if (!(d > 0)) continue;
        const float tol = std::max(float(tol_min), 0.02f * zc);
        if (std::fabs(zc - d) > tol) continue;
        const float vx = eye.x - p.x, vy = eye.y - p.y, vz = eye.z - p.z;
        const float range2 = vx * vx + vy * vy + vz * vz;
        const float c = (N[i].x * vx + N[i].y * vy + N[i].z * vz) / std::sqrt(range2);
        if (!(c >= min_cos)) continue;
        float w = c * c / range2;
        if (conf) w *= f.confidence[pix] >= 2 ? 1.0f : (f.confidence[pix] == 1 ? 0.5f : 0.1f);
        float rgb[3];
        sample(img, u * csx, v * csy, rgb);
        auto& a = acc[i];
        for (int k = 0; k < 3; ++k) a[k] += w * rgb[k];
        a[3] += w;
        seen_here = true;
      }
      if (seen_here) used.store(true, std::memory_order_relaxed);
    });
    if (used.load()) ++st.frames_used;
  }

  std::vector<std::array<float, 3>> rgb(n, {0, 0, 0});
  std::vector<std::uint8_t> known(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (acc[i][3] > 0) {
      for (int k = 0; k < 3; ++k) rgb[i][k] = acc[i][k] / acc[i][3];
      known[i] = 1;
      ++st.vertices_seen;
    }
  st.vertex_seen = known;
  st.vertices_filled = st.vertices_seen ? fill_unseen(mesh, rgb, known) : 0;
  mesh.colors.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    if (!known[i]) {
      mesh.colors[i] = kUnseenGrey;
      ++st.vertices_default;
      continue;
    }
    for (int k = 0; k < 3; ++k) mesh.colors[i][k] = std::uint8_t(std::clamp(std::lround(rgb[i][k]), 0L, 255L));
  }
  st.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return st;
}

}  // namespace scanforge
