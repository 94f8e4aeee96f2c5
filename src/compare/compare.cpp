// Surface-to-surface distance by sampling. A mesh's vertices are a poor sample of its surface
// (a reconstruction's vertices sit on a voxel lattice, a CAD reference has a few huge
// triangles), so both surfaces are sampled uniformly by area instead: a triangle is chosen with
// probability proportional to its area and a point uniformly inside it. Each sample's distance
// to the other surface is exact (closest point on any triangle, sim::TriangleBvh). Every sample
// draws from its own random stream keyed by (seed, surface, index), and the statistics are
// summed in index order, so the report is identical for any thread count.
//
// The maximum is the largest *sampled* distance: a lower bound of the true Hausdorff distance,
// which it approaches as the sample count grows (the gap is at most the spacing of the samples
// on the surface that has the far point).
#include "scanforge/compare.hpp"

#include <fmt/format.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>

#include "scanforge/error.hpp"
#include "sim/bvh.hpp"
#include "sim/rng.hpp"

namespace scanforge {
namespace {

constexpr std::uint64_t kSampleStream = 0x73616D706C65ull;  // "sample"

bool inside(const Box3d& b, Vec3d p) {
  return p.x >= b.min.x && p.x <= b.max.x && p.y >= b.min.y && p.y <= b.max.y && p.z >= b.min.z &&
         p.z <= b.max.z;
}

double total_area(const Mesh& m, std::vector<double>* cumulative) {
  double acc = 0;
  if (cumulative) cumulative->resize(m.triangles.size());
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    const auto& tri = m.triangles[t];
    double a = 0;
    if (tri[0] < m.positions.size() && tri[1] < m.positions.size() && tri[2] < m.positions.size()) {
      const Vec3d p0 = to_d(m.positions[tri[0]]), p1 = to_d(m.positions[tri[1]]), p2 = to_d(m.positions[tri[2]]);
      a = 0.5 * norm(cross(p1 - p0, p2 - p0));
      if (!std::isfinite(a)) a = 0;
    }
    acc += a;
    if (cumulative) (*cumulative)[t] = acc;
  }
  return acc;
}

// Nearest-rank quantile of sorted values.
double quantile(const std::vector<double>& sorted, double q) {
  if (sorted.empty()) return 0;
  std::size_t rank = std::size_t(std::ceil(q * double(sorted.size())));
  rank = std::clamp<std::size_t>(rank, 1, sorted.size());
  return sorted[rank - 1];
}

struct Measured {
  std::vector<double> distance, signed_distance;
};

Measured measure(const std::vector<Vec3d>& pts, const sim::TriangleBvh& bvh) {
  Measured m;
  m.distance.resize(pts.size());
  m.signed_distance.resize(pts.size());
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pts.size(), 256), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      const auto cp = bvh.closest_point(pts[i]);
      if (!cp) throw Error(ErrorKind::internal, "compare: closest point query found nothing");
      m.distance[i] = cp->distance;
      const double side = dot(pts[i] - cp->point, bvh.triangle_normal(cp->triangle));
      m.signed_distance[i] = side < 0 ? -cp->distance : cp->distance;
    }
  });
  return m;
}

DistanceStats stats_of(const std::vector<Vec3d>& pts, double area_total, std::size_t drawn, const sim::TriangleBvh& other,
                       const std::vector<double>& thresholds) {
  DistanceStats s;
  const Measured m = measure(pts, other);
  s.samples = pts.size();
  s.area = drawn ? area_total * double(pts.size()) / double(drawn) : 0;
  s.within.assign(thresholds.size(), 0.0);
  if (pts.empty()) return s;
  double sum = 0, sum2 = 0, ssum = 0;
  std::vector<std::size_t> count(thresholds.size(), 0);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const double d = m.distance[i];
    sum += d;
    sum2 += d * d;
    ssum += m.signed_distance[i];
    for (std::size_t k = 0; k < thresholds.size(); ++k) count[k] += d <= thresholds[k];
  }
  const double n = double(pts.size());
  s.mean = sum / n;
  s.rms = std::sqrt(sum2 / n);
  s.signed_mean = ssum / n;
  std::vector<double> sorted = m.distance;
  std::sort(sorted.begin(), sorted.end());
  s.median = quantile(sorted, 0.5);
  s.p95 = quantile(sorted, 0.95);
  s.max = sorted.back();
  for (std::size_t k = 0; k < thresholds.size(); ++k) s.within[k] = double(count[k]) / n;
  return s;
}

// Samples of `mesh` inside the clip box (all of them without one); *drawn = samples drawn.
std::vector<Vec3d> clipped_samples(const Mesh& mesh, const CompareOptions& o, std::uint64_t stream,
                                   const char* which) {
  std::vector<Vec3d> pts = sample_surface(mesh, o.samples, o.seed, stream);
  if (o.clip_box) {
    const Box3d b = *o.clip_box;
    pts.erase(std::remove_if(pts.begin(), pts.end(), [&](const Vec3d& p) { return !inside(b, p); }), pts.end());
    if (pts.empty())
      throw Error(ErrorKind::invalid_input,
                  std::string("compare: no part of the ") + which +
                      " lies inside the clip box; check the box (same frame and units as the meshes)");
  }
  return pts;
}

void check_mesh_usable(const Mesh& m, const char* which) {
  if (m.triangles.empty())
    throw Error(ErrorKind::invalid_input, std::string("compare: the ") + which + " has no triangles");
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    for (std::uint32_t v : m.triangles[t])
      if (v >= m.positions.size())
        throw Error(ErrorKind::invalid_input, fmt::format("compare: the {}'s triangle {} references vertex {} of {}",
                                                          which, t, v, m.positions.size()));
  if (!(total_area(m, nullptr) > 0))
    throw Error(ErrorKind::invalid_input, std::string("compare: the ") + which + " has zero surface area");
}

}  // namespace

std::vector<Vec3d> sample_surface(const Mesh& mesh, std::size_t count, std::uint64_t seed, std::uint64_t stream,
                                  std::vector<std::uint32_t>* triangle_of) {
  std::vector<double> cum;
  const double area = total_area(mesh, &cum);
  if (!(area > 0)) throw Error(ErrorKind::invalid_input, "compare: cannot sample a surface of zero area");
  std::vector<Vec3d> pts(count);
  if (triangle_of) triangle_of->assign(count, 0);
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, count, 1024), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t i = r.begin(); i < r.end(); ++i) {
      sim::SplitMix64 rng = sim::SplitMix64::keyed(seed, kSampleStream, stream, i);
      const double target = rng.uniform() * area;
      // First triangle whose cumulative area exceeds the target (never a zero-area one).
      std::size_t t = std::size_t(std::upper_bound(cum.begin(), cum.end(), target) - cum.begin());
      if (t >= cum.size()) t = cum.size() - 1;
      while (t > 0 && cum[t] == cum[t - 1]) --t;  // only reachable through round-off at the end
      const auto& tri = mesh.triangles[t];
      const Vec3d a = to_d(mesh.positions[tri[0]]), b = to_d(mesh.positions[tri[1]]), c = to_d(mesh.positions[tri[2]]);
      const double r1 = std::sqrt(rng.uniform()), r2 = rng.uniform();
      pts[i] = a * (1 - r1) + b * (r1 * (1 - r2)) + c * (r1 * r2);
      if (triangle_of) (*triangle_of)[i] = std::uint32_t(t);
    }
  });
  return pts;
}

CompareReport compare_meshes(const Mesh& mesh, const Mesh& reference, const CompareOptions& o) {
  if (o.samples < 100 || o.samples > 100'000'000)
    throw Error(ErrorKind::invalid_input,
                fmt::format("compare: {} samples per surface; give 100 to 100000000", o.samples));
  for (double t : o.thresholds)
    if (!(t > 0) || !std::isfinite(t))
      throw Error(ErrorKind::invalid_input, "compare: thresholds must be positive distances");
  if (o.clip_box && !o.clip_box->valid())
    throw Error(ErrorKind::invalid_input, "compare: the clip box is empty (give xmin,ymin,zmin,xmax,ymax,zmax)");
  check_mesh_usable(mesh, "mesh");
  check_mesh_usable(reference, "reference");
  if (o.visible_reference) check_mesh_usable(*o.visible_reference, "visible reference");

  const sim::TriangleBvh bvh_mesh(mesh), bvh_ref(reference);
  CompareReport r;
  r.thresholds = o.thresholds;
  r.samples_requested = o.samples;
  r.seed = o.seed;
  const std::vector<Vec3d> pm = clipped_samples(mesh, o, 0, "mesh");
  const std::vector<Vec3d> pr = clipped_samples(reference, o, 1, "reference");
  r.mesh_to_reference = stats_of(pm, total_area(mesh, nullptr), o.samples, bvh_ref, o.thresholds);
  r.reference_to_mesh = stats_of(pr, total_area(reference, nullptr), o.samples, bvh_mesh, o.thresholds);
  if (o.visible_reference) {
    const std::vector<Vec3d> pv = clipped_samples(*o.visible_reference, o, 2, "visible reference");
    r.visible_reference_to_mesh =
        stats_of(pv, total_area(*o.visible_reference, nullptr), o.samples, bvh_mesh, o.thresholds);
    r.completeness_visible = r.visible_reference_to_mesh->within;
    // The mesh samples facing the visible part: closest reference point on a visible triangle.
    const sim::TriangleBvh bvh_vis(*o.visible_reference);
    Vec3d lo{1e300, 1e300, 1e300}, hi{-1e300, -1e300, -1e300};
    for (const auto& p : reference.positions)
      for (int k = 0; k < 3; ++k) lo[k] = std::min(lo[k], double(p[k])), hi[k] = std::max(hi[k], double(p[k]));
    const double tol = 1e-6 * std::max(1e-12, norm(hi - lo));
    std::vector<std::uint8_t> keep(pm.size(), 0);
    tbb::parallel_for(tbb::blocked_range<std::size_t>(0, pm.size(), 256), [&](const tbb::blocked_range<std::size_t>& br) {
      for (std::size_t i = br.begin(); i < br.end(); ++i) {
        const auto cp = bvh_ref.closest_point(pm[i]);
        const auto cv = cp ? bvh_vis.closest_point(cp->point) : std::nullopt;
        keep[i] = cv && cv->distance <= tol;
      }
    });
    std::vector<Vec3d> observed;
    for (std::size_t i = 0; i < pm.size(); ++i)
      if (keep[i]) observed.push_back(pm[i]);
    r.observed_mesh_to_reference = stats_of(observed, total_area(mesh, nullptr), o.samples, bvh_ref, o.thresholds);
  }
  r.chamfer = 0.5 * (r.mesh_to_reference.mean + r.reference_to_mesh.mean);
  r.hausdorff = std::max(r.mesh_to_reference.max, r.reference_to_mesh.max);
  r.precision = r.mesh_to_reference.within;
  r.completeness = r.reference_to_mesh.within;
  for (std::size_t k = 0; k < o.thresholds.size(); ++k) {
    const double p = r.precision[k], c = r.completeness[k];
    r.fscore.push_back(p + c > 0 ? 2 * p * c / (p + c) : 0.0);
  }
  return r;
}

namespace {
std::string threshold_key(double t) {
  // 0.001 -> "1mm", 0.0025 -> "2.5mm"
  return fmt::format("{:g}mm", std::round(t * 1e6) / 1e3);
}

nlohmann::ordered_json stats_json(const DistanceStats& s, const std::vector<double>& thresholds) {
  nlohmann::ordered_json j;
  j["samples"] = s.samples;
  j["area_m2"] = s.area;
  j["mean_mm"] = s.mean * 1e3;
  j["rms_mm"] = s.rms * 1e3;
  j["median_mm"] = s.median * 1e3;
  j["p95_mm"] = s.p95 * 1e3;
  j["max_mm"] = s.max * 1e3;
  j["signed_mean_mm"] = s.signed_mean * 1e3;
  nlohmann::ordered_json w;
  for (std::size_t k = 0; k < thresholds.size(); ++k) w[threshold_key(thresholds[k])] = s.within[k];
  j["within"] = w;
  return j;
}
}  // namespace

std::string CompareReport::to_json() const {
  nlohmann::ordered_json j;
  j["units"] = "distances in mm, assuming both meshes are in metres";
  j["samples_per_surface"] = samples_requested;
  j["seed"] = seed;
  j["mesh_to_reference"] = stats_json(mesh_to_reference, thresholds);
  j["reference_to_mesh"] = stats_json(reference_to_mesh, thresholds);
  if (visible_reference_to_mesh) j["visible_reference_to_mesh"] = stats_json(*visible_reference_to_mesh, thresholds);
  if (observed_mesh_to_reference)
    j["observed_mesh_to_reference"] = stats_json(*observed_mesh_to_reference, thresholds);
  j["chamfer_mm"] = chamfer * 1e3;
  j["hausdorff_mm"] = hausdorff * 1e3;
  nlohmann::ordered_json p, c, cv, f;
  for (std::size_t k = 0; k < thresholds.size(); ++k) {
    const std::string key = threshold_key(thresholds[k]);
    p[key] = precision[k];
    c[key] = completeness[k];
    if (!completeness_visible.empty()) cv[key] = completeness_visible[k];
    f[key] = fscore[k];
  }
  j["precision"] = p;
  j["completeness"] = c;
  if (!completeness_visible.empty()) j["completeness_visible"] = cv;
  j["fscore"] = f;
  return j.dump(2);
}

}  // namespace scanforge
