// Box fitting from the first frames of a scan: the desktop counterpart of the paper's fit from
// ARKit's live mesh, which a desktop replay does not have.
//
// 0. The points. Medium and high confidence pixels, every 2nd in x and y, then a multi-view
//    consistency test: LiDAR depth is heavy-tailed (a fifth of a frame can be off by 14 sigma,
//    half the pixels beside a depth jump fly between the surfaces: docs/NOISE_MODEL.md), and
//    these errors are independent from frame to frame while the object is not. Each point is
//    projected into the other fit frames (full-resolution depth, 3x3 pixels, or bilinear on a
//    continuous slope); a frame that sees a surface there within 4 mm + 0.5 % supports it, one
//    that sees farther everywhere around it sees through it. Kept: supported at least once and
//    at least as often as contradicted. Without it, table noise joins the object and the box is
//    tens of centimetres too wide on the default simulated scene.
// 1. The support plane. Points back-projected from a few frames are dominated by the table (or
//    floor) the object stands on, so RANSAC finds it; hypotheses whose normal is not within
//    max_tilt of "up" are discarded (gravity from the capture when it is an ARKit world, else
//    the mean image-up of the cameras, with a wider tolerance), then the winner is refined by
//    least squares on its inliers. Up to three such planes are kept (a table above a floor),
//    each only if the cameras are above it.
// 2. The object. Points above a plane (beyond min_height, clear of the plane's noise) are
//    clustered by connected occupied grid cells, counting only cells that two or more frames
//    put points in (what survives of per-frame noise lands in different cells in each frame); the object is the cluster closest to the ray
//    through the image centre (the user aims at it) that reaches down to the plane. Across
//    planes the nearest cluster wins, and at equal distance the higher plane: on the floor the
//    table and the object form one oversized cluster, on the table the object stands alone.
//    "Standing on" is checked: the cluster reaches down to the plane, and the plane is seen in
//    front of its base (the near side of a table is always in view when one looks at what
//    stands on it; a level patch of the object itself, a back or a lid, has nothing in front of
//    what rises from it). With gravity known planes must also be level within 10 degrees.
// 3. The box. Aligned with the plane normal (+Z), its bottom face on the plane so that the
//    extracted mesh gets a flat base. Seen from all around, its yaw is the footprint's
//    minimum-area rectangle and it is tight around the points (plus the margin). The first
//    frames of a scan, though, see the object from one side only, and its back is hidden: a
//    guess (symmetry, "as deep as wide") cuts off a long object seen end-on. What is known
//    for certain is where the table is visible behind the object: the footprint cannot reach
//    past those table points (it would hide them). So when the fit cameras span less than half
//    a turn the box faces the camera and its back face goes to the first visible table point
//    behind the object, per strip across the view (the object's "shadow"), or, where no table
//    is seen behind it, to twice the seen extent. Such a box encloses the object but is deeper
//    than it; the extra space costs memory, not mesh quality (it is seen empty during the orbit).
// Everything is deterministic: a fixed-seed generator and no dependence on thread count.
#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <numeric>
#include <optional>
#include <unordered_map>

#include "scanforge/error.hpp"
#include "scanforge/session.hpp"
#include "session/session_internal.hpp"

namespace scanforge {
namespace session_detail {
namespace {
constexpr double kPi = 3.14159265358979323846;

std::string cm(double m) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.1f cm", m * 100);
  return buf;
}

double quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0;
  std::size_t k = std::size_t(std::clamp(q, 0.0, 1.0) * double(v.size() - 1) + 0.5);
  std::nth_element(v.begin(), v.begin() + std::ptrdiff_t(k), v.end());
  return v[k];
}

struct Plane {
  Vec3d n;
  double d = 0;
  std::size_t inliers = 0;
  double rms = 0;
  double height = 0;  // along up, for "higher plane"
};

struct Cluster {
  std::vector<std::size_t> points;  // indices into the fit's point list
  double min_h = 1e300, max_h = -1e300;
  double ray_distance = 1e300;
  double extent = 0;  // horizontal bounding-box diagonal
};

/// Connected components of occupied grid cells (26-neighbourhood).
std::vector<Cluster> cluster_points(const std::vector<Vec3d>& P, const std::vector<std::size_t>& idx, double cell) {
  auto key_of = [&](const Vec3d& p, int dx, int dy, int dz) {
    auto q = [&](double v, int o) { return std::uint64_t(std::int64_t(std::floor(v / cell)) + o + (1 << 20)) & 0x1FFFFF; };
    return (q(p.x, dx) << 42) | (q(p.y, dy) << 21) | q(p.z, dz);
  };
  std::unordered_map<std::uint64_t, int> cells;
  cells.reserve(idx.size());
  std::vector<int> cell_of(idx.size());
  for (std::size_t i = 0; i < idx.size(); ++i) {
    auto [it, fresh] = cells.emplace(key_of(P[idx[i]], 0, 0, 0), int(cells.size()));
    cell_of[i] = it->second;
  }
  std::vector<int> parent(cells.size());
  std::iota(parent.begin(), parent.end(), 0);
  auto find = [&](int a) {
    while (parent[std::size_t(a)] != a) a = parent[std::size_t(a)] = parent[std::size_t(parent[std::size_t(a)])];
    return a;
  };
  // One representative point per cell is enough to find the cell's neighbours.
  std::vector<std::size_t> rep(cells.size(), std::size_t(-1));
  for (std::size_t i = 0; i < idx.size(); ++i)
    if (rep[std::size_t(cell_of[i])] == std::size_t(-1)) rep[std::size_t(cell_of[i])] = idx[i];
  for (std::size_t c = 0; c < rep.size(); ++c)
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (!dx && !dy && !dz) continue;
          auto it = cells.find(key_of(P[rep[c]], dx, dy, dz));
          if (it == cells.end()) continue;
          int a = find(int(c)), b = find(it->second);
          if (a != b) parent[std::size_t(std::max(a, b))] = std::min(a, b);
        }
  std::unordered_map<int, std::size_t> root_to_cluster;
  std::vector<Cluster> out;
  for (std::size_t i = 0; i < idx.size(); ++i) {
    int r = find(cell_of[i]);
    auto [it, fresh] = root_to_cluster.emplace(r, out.size());
    if (fresh) out.emplace_back();
    out[it->second].points.push_back(idx[i]);
  }
  return out;
}

/// Circular spread of angles (radians): 2 pi minus the largest gap.
double angular_span(std::vector<double> a) {
  if (a.size() < 2) return 0;
  for (double& x : a) {
    x = std::fmod(x, 2 * kPi);
    if (x < 0) x += 2 * kPi;
  }
  std::sort(a.begin(), a.end());
  double gap = a.front() + 2 * kPi - a.back();
  for (std::size_t i = 1; i < a.size(); ++i) gap = std::max(gap, a[i] - a[i - 1]);
  return 2 * kPi - gap;
}
}  // namespace

std::string frame_label(const Frame& f) {
  return "frame " + (f.name.empty() ? std::to_string(f.index) : f.name);
}

void check_frame(const Frame& f) {
  const std::string who = frame_label(f);
  if (f.width <= 0 || f.height <= 0)
    throw Error(ErrorKind::invalid_input, who + ": depth image has no pixels");
  const std::size_t n = std::size_t(f.width) * std::size_t(f.height);
  if (f.depth_m.size() != n)
    throw Error(ErrorKind::invalid_input, who + ": depth has " + std::to_string(f.depth_m.size()) +
                                              " values for a " + std::to_string(f.width) + "x" +
                                              std::to_string(f.height) + " image");
  if (!f.confidence.empty() && f.confidence.size() != n)
    throw Error(ErrorKind::invalid_input, who + ": confidence map size differs from the depth map");
  const auto& K = f.K;
  if (!(K.fx > 0) || !(K.fy > 0) || !std::isfinite(K.fx) || !std::isfinite(K.fy) || !std::isfinite(K.cx) ||
      !std::isfinite(K.cy))
    throw Error(ErrorKind::invalid_input, who + ": invalid intrinsics (fx, fy must be positive and finite)");
  for (int r = 0; r < 3; ++r) {
    if (!std::isfinite(f.T_world_camera.t[r]))
      throw Error(ErrorKind::invalid_input, who + ": pose translation is not finite");
    for (int c = 0; c < 3; ++c)
      if (!std::isfinite(f.T_world_camera.R.m[r][c]))
        throw Error(ErrorKind::invalid_input, who + ": pose rotation is not finite");
  }
}

FitView make_fit_view(const Frame& f, const BoxFitOptions& o) {
  check_frame(f);
  FitView v;
  v.label = frame_label(f);
  const int s = std::max(1, o.sample_stride_px);
  const Rigid3d& T = f.T_world_camera;
  v.fx = f.K.fx, v.fy = f.K.fy, v.cx = f.K.cx, v.cy = f.K.cy;
  v.T_camera_world = T.inverse();
  // The consistency test samples the full-resolution depth: at a grazing silhouette the depth
  // changes by centimetres from one sample of a coarser grid to the next.
  v.grid_w = f.width;
  v.grid_h = f.height;
  v.depth_grid.assign(std::size_t(f.width) * std::size_t(f.height), 0.0f);
  for (std::size_t i = 0; i < v.depth_grid.size(); ++i) {
    const double d = f.depth_m[i];
    if (!(d >= o.min_depth_m) || !(d <= o.max_depth_m)) continue;
    if (!f.confidence.empty() && f.confidence[i] == 0) continue;
    v.depth_grid[i] = float(d);
  }
  // Which confidence levels the points come from (the grid keeps medium and high).
  int min_level = 1;
  if (!f.confidence.empty() && o.high_confidence_only) {
    std::size_t high = 0, usable = 0;
    for (int y = s / 2; y < f.height; y += s)
      for (int x = s / 2; x < f.width; x += s) {
        const std::size_t i = std::size_t(y) * std::size_t(f.width) + std::size_t(x);
        const double d = f.depth_m[i];
        if (!(d >= o.min_depth_m) || !(d <= o.max_depth_m) || f.confidence[i] == 0) continue;
        ++usable;
        high += f.confidence[i] >= 2;
      }
    if (usable > 0 && double(high) >= o.min_high_fraction * double(usable)) min_level = 2;
  }
  std::vector<double> depths;
  for (int y = s / 2; y < f.height; y += s)
    for (int x = s / 2; x < f.width; x += s) {
      const std::size_t i = std::size_t(y) * std::size_t(f.width) + std::size_t(x);
      const double d = f.depth_m[i];
      if (!(d >= o.min_depth_m) || !(d <= o.max_depth_m)) continue;
      const int level = f.confidence.empty() ? 2 : f.confidence[i];
      if (level < min_level) continue;
      const Vec3d pc{(x - f.K.cx) / f.K.fx * d, (y - f.K.cy) / f.K.fy * d, d};
      v.points_world.push_back(T * pc);
      depths.push_back(d);
    }
  v.camera_world = T.t;
  v.forward_world = T.R * Vec3d{0, 0, 1};
  v.up_world = T.R * Vec3d{0, -1, 0};
  v.center_ray_world =
      normalized(T.R * Vec3d{(0.5 * (f.width - 1) - f.K.cx) / f.K.fx, (0.5 * (f.height - 1) - f.K.cy) / f.K.fy, 1.0});
  const double median = depths.empty() ? 0.5 : quantile(depths, 0.5);
  v.point_spacing_m = median * s / f.K.fx;
  return v;
}

std::vector<char> consistent_points(std::span<const FitView> views, std::size_t i, double tol_abs, double tol_rel) {
  const FitView& vi = views[i];
  std::vector<char> keep(vi.points_world.size(), 1);
  if (views.size() < 2) return keep;
  for (std::size_t k = 0; k < vi.points_world.size(); ++k) {
    const Vec3d& p = vi.points_world[k];
    int support = 0, contradict = 0;
    for (std::size_t j = 0; j < views.size(); ++j) {
      if (j == i) continue;
      const FitView& vj = views[j];
      const Vec3d pc = vj.T_camera_world * p;
      if (!(pc.z > 1e-3)) continue;
      const double u = vj.fx * pc.x / pc.z + vj.cx, w = vj.fy * pc.y / pc.z + vj.cy;
      if (!(u > -0.5 && w > -0.5 && u < vj.grid_w - 0.5 && w < vj.grid_h - 0.5)) continue;
      const int gx = int(std::lround(u)), gy = int(std::lround(w));
      const double tol = tol_abs + tol_rel * pc.z;
      auto at = [&](int x, int y) -> double {
        if (x < 0 || y < 0 || x >= vj.grid_w || y >= vj.grid_h) return 0;
        return vj.depth_grid[std::size_t(y) * std::size_t(vj.grid_w) + std::size_t(x)];
      };
      bool valid = false, near = false, all_beyond = true;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          const double d = at(gx + dx, gy + dy);
          if (!(d > 0)) continue;
          valid = true;
          if (std::fabs(d - pc.z) <= tol) near = true;
          if (d <= pc.z + tol) all_beyond = false;
        }
      if (!near) {
        // Bilinear between the four pixels around the projection where they form one surface
        // (a steep but continuous slope, which no single pixel matches within tolerance).
        const int x0 = int(std::floor(u)), y0 = int(std::floor(w));
        const double a = u - x0, b = w - y0;
        const double d00 = at(x0, y0), d10 = at(x0 + 1, y0), d01 = at(x0, y0 + 1), d11 = at(x0 + 1, y0 + 1);
        if (d00 > 0 && d10 > 0 && d01 > 0 && d11 > 0 &&
            std::max({d00, d10, d01, d11}) - std::min({d00, d10, d01, d11}) < 0.02 + 0.02 * pc.z) {
          const double d = (1 - b) * ((1 - a) * d00 + a * d10) + b * ((1 - a) * d01 + a * d11);
          near = std::fabs(d - pc.z) <= tol;
        }
      }
      if (near) ++support;
      else if (valid && all_beyond) ++contradict;
    }
    keep[k] = support >= 1 && support >= contradict;
  }
  return keep;
}

BoxFit fit_box_views(std::span<const FitView> views, const std::optional<Vec3d>& world_up, const BoxFitOptions& o,
                     bool first_frames) {
  const std::size_t nv = views.size();
  const std::string first_n = std::string(first_frames ? "in the first " : "in the last ") + std::to_string(nv) +
                              (nv == 1 ? " frame" : " frames");
  const std::string no_plane = "no support plane found " + first_n + ": point the camera at the object on its table";
  if (nv == 0) throw Error(ErrorKind::invalid_input, "no frames to fit a box from");

  BoxFit fit;
  fit.frames_used = int(nv);
  Vec3d up{0, 0, 0};
  if (world_up && norm(*world_up) > 0) {
    up = normalized(*world_up);
    fit.gravity_known = true;
  } else {
    for (const FitView& v : views) up = up + v.up_world;
    up = norm(up) > 1e-9 ? normalized(up) : Vec3d{0, 1, 0};
  }
  fit.up_world = up;
  const double tilt_deg = fit.gravity_known ? o.max_tilt_deg : o.max_tilt_estimated_deg;
  const double cos_tilt = std::cos(tilt_deg * kPi / 180);

  // All sampled points the other views agree with, decimated deterministically past a cap.
  std::vector<std::vector<char>> keep(nv);
  std::size_t total = 0, seen = 0;
  for (std::size_t i = 0; i < nv; ++i) {
    keep[i] = o.multi_view_consistency
                  ? consistent_points(views, i, o.consistency_tolerance_m, o.consistency_tolerance_rel)
                  : std::vector<char>(views[i].points_world.size(), 1);
    total += std::size_t(std::count(keep[i].begin(), keep[i].end(), 1));
    seen += keep[i].size();
  }
  std::vector<Vec3d> P;
  std::vector<std::uint32_t> view_of;  // which view each point came from
  const std::size_t cap = 250'000, step = std::max<std::size_t>(1, (total + cap - 1) / cap);
  std::size_t counter = 0;
  for (std::size_t i = 0; i < nv; ++i)
    for (std::size_t k = 0; k < views[i].points_world.size(); ++k)
      if (keep[i][k] && counter++ % step == 0) {
        P.push_back(views[i].points_world[k]);
        view_of.push_back(std::uint32_t(i));
      }
  fit.points = P.size();
  fit.points_inconsistent = seen - total;
  if (P.size() < 200)
    throw Error(ErrorKind::invalid_input, no_plane + " (only " + std::to_string(P.size()) +
                                              " depth points within " + std::to_string(o.min_depth_m).substr(0, 4) +
                                              "-" + std::to_string(o.max_depth_m).substr(0, 4) + " m)");
  Vec3d cam_mean{0, 0, 0};
  std::vector<double> spacings;
  for (const FitView& v : views) {
    cam_mean = cam_mean + v.camera_world;
    spacings.push_back(v.point_spacing_m);
  }
  cam_mean = cam_mean * (1.0 / double(nv));
  const double spacing = quantile(spacings, 0.5) * double(step > 1 ? std::sqrt(double(step)) : 1.0);

  // 1. Support plane candidates by RANSAC (up to three, each on the points left by the others).
  Rng rng(o.seed);
  std::vector<char> used(P.size(), 0);
  std::vector<Plane> planes;
  const double thr = o.plane_inlier_m;
  const std::size_t min_inliers = std::max<std::size_t>(50, std::size_t(o.min_plane_fraction * double(P.size())));
  for (int k = 0; k < 3; ++k) {
    std::vector<std::size_t> rem;
    const std::size_t sample_step = std::max<std::size_t>(1, P.size() / 6000);
    for (std::size_t i = 0; i < P.size(); i += sample_step)
      if (!used[i]) rem.push_back(i);
    if (rem.size() < 50) break;
    std::size_t best = 0;
    Vec3d best_n;
    double best_d = 0;
    for (int it = 0; it < o.ransac_iterations; ++it) {
      const Vec3d& a = P[rem[rng.below(rem.size())]];
      const Vec3d& b = P[rem[rng.below(rem.size())]];
      const Vec3d& c = P[rem[rng.below(rem.size())]];
      Vec3d n = cross(b - a, c - a);
      if (!(norm(n) > 1e-9)) continue;
      n = normalized(n);
      if (dot(n, up) < 0) n = n * -1.0;
      if (dot(n, up) < cos_tilt) continue;
      const double d = dot(n, a);
      std::size_t count = 0;
      for (std::size_t i : rem) count += std::fabs(dot(n, P[i]) - d) < thr;
      if (count > best) best = count, best_n = n, best_d = d;
    }
    if (best < 3) break;
    // Least-squares refinement on every remaining inlier, twice.
    Vec3d n = best_n;
    double d = best_d;
    std::vector<Vec3d> inl;
    for (int pass = 0; pass < 3; ++pass) {
      inl.clear();
      for (std::size_t i = 0; i < P.size(); ++i)
        if (!used[i] && std::fabs(dot(n, P[i]) - d) < thr) inl.push_back(P[i]);
      if (pass == 2) break;
      Vec3d n2, c2;
      if (!fit_plane_lsq(inl, n2, c2)) break;
      if (dot(n2, up) < 0) n2 = n2 * -1.0;
      if (dot(n2, up) < cos_tilt) break;
      n = n2;
      d = dot(n2, c2);
    }
    if (inl.size() < min_inliers) break;
    double ss = 0;
    for (const Vec3d& p : inl) ss += (dot(n, p) - d) * (dot(n, p) - d);
    for (std::size_t i = 0; i < P.size(); ++i)
      if (!used[i] && std::fabs(dot(n, P[i]) - d) < thr) used[i] = 1;
    if (dot(n, cam_mean) - d < 0.05) continue;  // cameras are not above it: not a support
    Plane pl;
    pl.n = n;
    pl.d = d;
    pl.inliers = inl.size();
    pl.rms = std::sqrt(ss / double(inl.size()));
    pl.height = d / std::max(1e-6, dot(n, up));
    planes.push_back(pl);
  }
  if (planes.empty())
    throw Error(ErrorKind::invalid_input, no_plane + " (no surface within " + std::to_string(int(tilt_deg)) +
                                              " deg of horizontal among " + std::to_string(P.size()) +
                                              " depth points)");

  // 2. The object on each plane: the cluster nearest the centre ray of the latest view.
  const FitView& aim = views.back();
  const double cell = std::max(o.cluster_cell_m, 2.5 * spacing);
  const double tie = std::max(2 * cell, 0.02);
  struct Candidate {
    int plane = -1;
    Cluster cluster;
    std::string problem;  // empty = valid
  };
  std::vector<Candidate> cands;
  for (std::size_t pi = 0; pi < planes.size(); ++pi) {
    const Plane& pl = planes[pi];
    // Clear of the plane's own noise (3 sigma; far tables are noisier than min_height).
    const double min_h = std::max(o.min_height_m, 3 * pl.rms);
    const double reach = min_h + std::max(2 * cell, 0.02);
    std::vector<std::size_t> above;
    for (std::size_t i = 0; i < P.size(); ++i) {
      const double h = dot(pl.n, P[i]) - pl.d;
      if (h >= min_h && h <= o.max_height_m) above.push_back(i);
    }
    // Only cells that at least two frames put points in: the object is where every frame sees
    // it, while what survives of the per-frame noise lands in different places in each frame
    // (a trail of such cells would otherwise join the table's noise to the object).
    if (nv >= 2) {
      std::unordered_map<std::uint64_t, std::uint64_t> views_in_cell;
      auto key = [&](const Vec3d& p) {
        auto q = [&](double v) { return std::uint64_t(std::int64_t(std::floor(v / cell)) + (1 << 20)) & 0x1FFFFF; };
        return (q(p.x) << 42) | (q(p.y) << 21) | q(p.z);
      };
      for (std::size_t i : above) views_in_cell[key(P[i])] |= std::uint64_t(1) << (view_of[i] % 64);
      std::vector<std::size_t> kept;
      for (std::size_t i : above)
        if (std::popcount(views_in_cell[key(P[i])]) >= 2) kept.push_back(i);
      above.swap(kept);
    }
    std::vector<Cluster> clusters = cluster_points(P, above, cell);
    Candidate cand;
    cand.plane = int(pi);
    for (Cluster& c : clusters) {
      if (c.points.size() < o.min_object_points) continue;
      for (std::size_t i : c.points) {
        const Vec3d rel = P[i] - aim.camera_world;
        const double t = dot(rel, aim.center_ray_world);
        if (t <= 0) continue;
        c.ray_distance = std::min(c.ray_distance, norm(rel - aim.center_ray_world * t));
      }
      if (cand.cluster.points.empty() || c.ray_distance < cand.cluster.ray_distance) cand.cluster = std::move(c);
    }
    if (cand.cluster.points.empty()) {
      cand.problem = "nothing stands above the plane";
      cands.push_back(std::move(cand));
      continue;
    }
    Cluster& c = cand.cluster;
    Vec3d e1 = std::fabs(pl.n.x) < 0.9 ? normalized(cross(pl.n, Vec3d{1, 0, 0})) : normalized(cross(pl.n, Vec3d{0, 1, 0}));
    Vec3d e2 = cross(pl.n, e1);
    double lo1 = 1e300, hi1 = -1e300, lo2 = 1e300, hi2 = -1e300;
    for (std::size_t i : c.points) {
      const double h = dot(pl.n, P[i]) - pl.d;
      c.min_h = std::min(c.min_h, h);
      c.max_h = std::max(c.max_h, h);
      lo1 = std::min(lo1, dot(P[i], e1)), hi1 = std::max(hi1, dot(P[i], e1));
      lo2 = std::min(lo2, dot(P[i], e2)), hi2 = std::max(hi2, dot(P[i], e2));
    }
    c.extent = std::hypot(hi1 - lo1, hi2 - lo2);
    if (c.ray_distance > o.max_center_distance_m)
      cand.problem = "the nearest thing above the plane is " + cm(c.ray_distance) + " from the centre of the view";
    else if (c.min_h > reach)
      cand.problem = "the thing at the centre of the view does not reach down to the plane (its lowest point is " +
                     cm(c.min_h) + " above it)";
    else if (c.extent > o.max_object_size_m || c.max_h > o.max_object_size_m)
      cand.problem = "the thing at the centre of the view is " + cm(std::max(c.extent, c.max_h)) +
                     " across, more than the " + cm(o.max_object_size_m) + " an object may be";
    else if (std::max(c.extent, c.max_h) < o.min_object_size_m)
      cand.problem = "the thing at the centre of the view is only " + cm(std::max(c.extent, c.max_h)) + " across";
    if (cand.problem.empty()) {
      // Standing on a support means the support is seen in front of the object's base: the
      // near side of a table is always in view when one looks at what stands on it. A level
      // patch of the object itself (a back, a lid) has nothing in front of what rises from it.
      Vec3d f{0, 0, 0};
      for (const FitView& v : views) f = f + v.forward_world;
      Vec3d x1 = f - pl.n * dot(f, pl.n);
      x1 = norm(x1) > 1e-6 ? normalized(x1) : e1;
      const Vec3d y1 = cross(pl.n, x1);
      // The base is the object's lowest points (within `reach` of the plane): an overhang (a
      // head, a spout) reaches nearer the camera than the base and hides the table under it,
      // so the band runs from in front of the nearest point back to the base.
      std::vector<double> xs, ys, xb, yb;
      for (std::size_t i : c.points) {
        const double x = dot(P[i], x1), y = dot(P[i], y1);
        xs.push_back(x), ys.push_back(y);
        if (dot(pl.n, P[i]) - pl.d <= reach) xb.push_back(x), yb.push_back(y);
      }
      const bool base_seen = xb.size() >= 20;
      const double near_all = quantile(xs, 0.001), near_base = base_seen ? quantile(xb, 0.001) : near_all;
      const double ylo = quantile(base_seen ? yb : ys, 0.001), yhi = quantile(base_seen ? yb : ys, 0.999);
      const double band = 0.06, bin = 0.02;
      const double near = std::min(near_all, near_base), x_hi = near_base - 0.005;
      const int nbins = std::max(1, int(std::ceil((yhi - ylo) / bin)));
      std::vector<char> seen(std::size_t(nbins), 0);
      for (const Vec3d& p : P) {
        if (std::fabs(dot(pl.n, p) - pl.d) >= o.plane_inlier_m) continue;
        const double x = dot(p, x1), y = dot(p, y1);
        if (x < near - band || x > x_hi || y < ylo || y > yhi) continue;
        seen[std::size_t(std::clamp(int((y - ylo) / bin), 0, nbins - 1))] = 1;
      }
      const int occupied = int(std::count(seen.begin(), seen.end(), 1));
      if (2 * occupied < nbins)
        cand.problem = "the thing at the centre of the view does not stand on the plane (the plane is not seen in "
                       "front of its base; if it is a large object, step back so that the table in front of it is "
                       "in view)";
    }
    if (cand.problem.empty()) {
      // A support is not part of a bigger thing: just under a table top, around the object,
      // there is nothing (the floor seen under the table is far below). Points a few
      // centimetres under the "plane" mean it is a level patch of the object itself.
      Vec3d cc{0, 0, 0};
      for (std::size_t i : c.points) cc = cc + P[i];
      cc = cc * (1.0 / double(c.points.size()));
      const double r2 = std::pow(0.5 * c.extent + 0.03, 2);
      std::size_t under = 0, on = 0;
      for (const Vec3d& p : P) {
        const double h = dot(pl.n, p) - pl.d;
        const Vec3d dh = (p - cc) - pl.n * dot(pl.n, p - cc);
        if (dot(dh, dh) > r2) continue;
        under += h < -2 * o.plane_inlier_m && h > -0.3;
        on += std::fabs(h) < o.plane_inlier_m;
      }
      if (under > on / 4)
        cand.problem = "the level surface under the thing at the centre of the view is part of something bigger (" +
                       std::to_string(under) + " points just below it), not a support";
    }
    cands.push_back(std::move(cand));
  }
  const Candidate* best = nullptr;
  for (const Candidate& c : cands) {
    if (!c.problem.empty()) continue;
    if (!best || c.cluster.ray_distance < best->cluster.ray_distance - tie ||
        (std::fabs(c.cluster.ray_distance - best->cluster.ray_distance) <= tie &&
         planes[std::size_t(c.plane)].height > planes[std::size_t(best->plane)].height))
      best = &c;
  }
  if (!best)
    throw Error(ErrorKind::invalid_input,
                "no object found standing on the plane near the image centre: aim the centre of the view at "
                "the object (" + cands.front().problem + ")");

  // 3. The box, in plane coordinates: e1 along the mean viewing direction, e2 = n x e1.
  const Plane& pl = planes[std::size_t(best->plane)];
  const std::vector<std::size_t>& obj = best->cluster.points;
  fit.plane.normal_world = pl.n;
  fit.plane.offset_m = pl.d;
  fit.plane.inliers = pl.inliers;
  fit.plane.rms_m = pl.rms;
  fit.object_points = obj.size();
  Vec3d cen{0, 0, 0};
  for (std::size_t i : obj) cen = cen + P[i];
  cen = cen * (1.0 / double(obj.size()));
  const Vec3d o_plane = cen - pl.n * (dot(pl.n, cen) - pl.d);
  Vec3d fwd{0, 0, 0};
  for (const FitView& v : views) fwd = fwd + v.forward_world;
  Vec3d e1 = fwd - pl.n * dot(fwd, pl.n);
  if (norm(e1) < 0.1 * norm(fwd)) {  // looking straight down: take image-up as "away"
    Vec3d u{0, 0, 0};
    for (const FitView& v : views) u = u + v.up_world;
    e1 = u - pl.n * dot(u, pl.n);
  }
  if (!(norm(e1) > 1e-9)) e1 = std::fabs(pl.n.x) < 0.9 ? cross(pl.n, Vec3d{1, 0, 0}) : cross(pl.n, Vec3d{0, 1, 0});
  e1 = normalized(e1);
  const Vec3d e2 = cross(pl.n, e1);

  std::vector<Vec2d> q;
  std::vector<double> h;
  q.reserve(obj.size() * 2);
  for (std::size_t i : obj) {
    const Vec3d r = P[i] - o_plane;
    q.push_back({dot(r, e1), dot(r, e2)});
    h.push_back(dot(pl.n, P[i]) - pl.d);
  }
  std::vector<double> bearings;
  for (const FitView& v : views) {
    const Vec3d r = v.camera_world - o_plane;
    bearings.push_back(std::atan2(dot(r, e2), dot(r, e1)));
  }
  const double span = angular_span(bearings);
  fit.view_span_deg = span * 180 / kPi;
  const double lo_q = 0.001, hi_q = 0.999;
  Vec2d u{1, 0};
  std::optional<double> far_x;  // the hidden back's bound along e1, when completed
  if (o.complete_hidden_side && span < kPi) {
    std::vector<double> xs, ys;
    for (const Vec2d& p : q) xs.push_back(p.x), ys.push_back(p.y);
    const double a = quantile(xs, lo_q), b = quantile(xs, hi_q);
    const double ylo = quantile(ys, lo_q), yhi = quantile(ys, hi_q);
    const int nb = std::max(1, int(std::ceil((yhi - ylo) / cell)));
    std::vector<double> obj_far(std::size_t(nb), -1e300), table_first(std::size_t(nb), 1e300);
    auto bin_of = [&](double y) { return std::clamp(int((y - ylo) / cell), 0, nb - 1); };
    for (const Vec2d& p : q)
      if (p.y >= ylo && p.y <= yhi) obj_far[std::size_t(bin_of(p.y))] = std::max(obj_far[std::size_t(bin_of(p.y))], p.x);
    for (const Vec3d& p : P) {
      if (std::fabs(dot(pl.n, p) - pl.d) >= o.plane_inlier_m) continue;
      const Vec3d r = p - o_plane;
      const double x = dot(r, e1), y = dot(r, e2);
      if (y < ylo || y > yhi) continue;
      const std::size_t k = std::size_t(bin_of(y));
      if (x > obj_far[k]) table_first[k] = std::min(table_first[k], x);
    }
    const double unseen = 2 * std::max(b - a, yhi - ylo);  // where no table is seen behind
    double far = b;
    for (std::size_t k = 0; k < std::size_t(nb); ++k) {
      if (obj_far[k] < -1e299) continue;
      far = std::max(far, table_first[k] < 1e299 ? table_first[k] : a + unseen);
    }
    far = std::min(far, a + o.max_object_size_m);
    if (far > b + 1e-3) {
      far_x = far;
      fit.hidden_side_completed = true;
    }
  }
  if (o.align_to_object && !far_x) {
    const std::vector<Vec2d> hull = convex_hull(q);
    if (hull.size() >= 3) u = min_area_rectangle_axis(hull);
    // Of the four equivalent axes take the one nearest the viewing direction (+e1).
    const Vec2d cand4[4] = {u, {-u.y, u.x}, {-u.x, -u.y}, {u.y, -u.x}};
    u = *std::max_element(cand4, cand4 + 4, [](const Vec2d& a, const Vec2d& b) { return a.x < b.x; });
  }
  const Vec2d v{-u.y, u.x};
  std::vector<double> pu, pv;
  for (const Vec2d& p : q) pu.push_back(p.x * u.x + p.y * u.y), pv.push_back(p.x * v.x + p.y * v.y);
  const double umin = quantile(pu, lo_q), umax_seen = quantile(pu, hi_q);
  const double umax = far_x ? std::max(*far_x, umax_seen) : umax_seen;
  const double vmin = quantile(pv, lo_q), vmax = quantile(pv, hi_q);
  const double top = quantile(h, hi_q);
  const Vec3d X = e1 * u.x + e2 * u.y, Y = e1 * v.x + e2 * v.y;
  auto make_box = [&](double u0, double u1, double grow) {
    ScanBox b;
    b.T_world_box.R = from_columns(X, Y, pl.n);
    b.T_world_box.t = o_plane + X * (0.5 * (u0 + u1)) + Y * (0.5 * (vmin + vmax));
    b.size_m = {std::max(u1 - u0, 1e-3) + 2 * grow, std::max(vmax - vmin, 1e-3) + 2 * grow, std::max(top, 1e-3) + grow};
    return b;
  };
  // The object box is what was seen; the volume box adds the hidden back (if completed) and the margin.
  fit.object_box = make_box(umin, umax_seen, 0);
  const double largest = std::max({fit.object_box.size_m.x, fit.object_box.size_m.y, fit.object_box.size_m.z});
  const double m = std::max(o.margin_m, o.margin_fraction * largest);
  fit.box = make_box(umin, umax, m);
  return fit;
}

}  // namespace session_detail

BoxFit fit_box(std::span<const Frame> frames, const std::optional<Vec3d>& world_up, const BoxFitOptions& options) {
  std::vector<session_detail::FitView> views;
  views.reserve(frames.size());
  for (const Frame& f : frames) views.push_back(session_detail::make_fit_view(f, options));
  return session_detail::fit_box_views(views, world_up, options);
}

}  // namespace scanforge
