// Frame-to-model alignment and consistency checks (see refine.hpp).
//
// Pose refinement minimises sum_i rho(sdf(T p_i)) over the rigid correction, where p_i are the
// frame's back-projected depths and sdf is the model's signed distance (tsdf * mu, trilinear).
// Its gradient is the surface normal, so each point contributes the point-to-plane row
// [(p - c) x n, n]; rotations are about a pivot c near the object so that rotation and
// translation are not coupled through a lever arm of a metre. Huber weights and a gate on
// |tsdf| keep far-off points (outliers, parts the model has not seen) out; a small
// Levenberg damping keeps directions the geometry does not constrain (a sphere's rotation)
// where they were.
//
// Outlier rejection walks each pixel's ray through the model (large steps in confident free
// space, half-voxel steps near the surface, and a jump over every 8^3 block of cells where no
// voxel is both confident and not positive, so that no sample there could end the walk) to the
// first confident + to - crossing: the depth the model predicts. Residuals (measured minus predicted) give the frame's own robust spread
// (median and MAD), so a frame that is noisier overall is judged by its own standard.
#include "util/chebyshev.hpp"
#include "refine/refine.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <limits>

#include "integrate/frame_blocks.hpp"
#include "integrate/frame_params.hpp"
#include "scanforge/error.hpp"

namespace scanforge::refine {
namespace {

constexpr double kPi = 3.14159265358979323846;


double rotation_angle(const Mat3d& R) {
  const double c = std::clamp((R.m[0][0] + R.m[1][1] + R.m[2][2] - 1) / 2, -1.0, 1.0);
  return std::acos(c);
}

// Solves A x = b for a symmetric positive definite 6x6 A (Cholesky). False if not SPD.
bool solve6(double A[6][6], const double b[6], double x[6]) {
  double L[6][6] = {};
  for (int i = 0; i < 6; ++i)
    for (int j = 0; j <= i; ++j) {
      double s = A[i][j];
      for (int k = 0; k < j; ++k) s -= L[i][k] * L[j][k];
      if (i == j) {
        if (!(s > 0)) return false;
        L[i][i] = std::sqrt(s);
      } else {
        L[i][j] = s / L[j][j];
      }
    }
  double y[6];
  for (int i = 0; i < 6; ++i) {
    double s = b[i];
    for (int k = 0; k < i; ++k) s -= L[i][k] * y[k];
    y[i] = s / L[i][i];
  }
  for (int i = 5; i >= 0; --i) {
    double s = y[i];
    for (int k = i + 1; k < 6; ++k) s -= L[k][i] * x[k];
    x[i] = s / L[i][i];
  }
  return true;
}

float pixel_weight(const Frame& f, std::size_t i, const IntegrationParams& ip) {
  if (f.confidence.empty()) return ip.weight_high;
  const std::uint8_t c = f.confidence[i];
  return c >= 2 ? ip.weight_high : (c == 1 ? ip.weight_medium : ip.weight_low);
}

bool usable_depth(float d, const IntegrationParams& ip) { return d >= ip.min_depth_m && d <= ip.max_depth_m; }

}  // namespace

// ---------------------------------------------------------------------------------------
// Sampler

TsdfSampler::TsdfSampler(const TsdfVolume& v, double mu, float min_weight, bool cell_bits)
    : vol_(v), mu_(mu), vs_(v.geometry().voxel_size_m), inv_vs_(1.0 / vs_), min_w_(min_weight),
      origin_(v.geometry().origin_m), nx_(v.geometry().nx), ny_(v.geometry().ny), nz_(v.geometry().nz) {
  if (!cell_bits) return;
  // Per voxel first (bit set: weight not below min_w_), then per cell: the AND of its two
  // voxel rows in each of y and z, and of each bit with its +x neighbour. Rows of nx bits are
  // packed one after the other (bit x + nx (y + ny z)): a row starts anywhere in a word.
  const std::size_t n = std::size_t(nx_) * std::size_t(ny_) * std::size_t(nz_), words = (n + 63) / 64;
  std::vector<std::uint64_t> ok(words + 1, 0);
  cell_ok_.assign(words + 1, 0);
  const Voxel* vox = v.data();
  const float mw = min_w_;
  tbb::parallel_for(tbb::blocked_range<std::size_t>(0, words), [&](const tbb::blocked_range<std::size_t>& r) {
    for (std::size_t w = r.begin(); w != r.end(); ++w) {
      const std::size_t b = 64 * w, e = std::min(n, b + 64);
      std::uint64_t bits = 0;
      for (std::size_t i = b; i < e; ++i) bits |= std::uint64_t(!(vox[i].weight < mw)) << (i - b);
      ok[w] = bits;
    }
  });
  if (nx_ < 2 || ny_ < 2 || nz_ < 2) return;
  // Blocks of 8^3 cells that may hold a confident sample with tsdf <= 0: the cells' corner
  // voxels 8 b .. 8 b + 8 per axis.
  bnx_ = (nx_ - 1 + 7) / 8;
  bny_ = (ny_ - 1 + 7) / 8;
  bnz_ = (nz_ - 1 + 7) / 8;
  block_cross_.assign(std::size_t(bnx_) * bny_ * bnz_, 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, bnz_), [&](const tbb::blocked_range<int>& r) {
    for (int bz = r.begin(); bz != r.end(); ++bz)
      for (int z = 8 * bz; z <= std::min(nz_ - 1, 8 * bz + 8); ++z)
        for (int y = 0; y < ny_; ++y) {
          const Voxel* row = vox + v.index(0, y, z);
          const int by_lo = y >= 1 ? (y - 1) / 8 : 0, by_hi = std::min(bny_ - 1, y / 8);  // blocks whose cells touch row y
          for (int x = 0; x < nx_; ++x) {
            if (row[x].weight < mw || !(row[x].tsdf <= 0)) continue;
            const int bx_lo = x >= 1 ? (x - 1) / 8 : 0, bx_hi = std::min(bnx_ - 1, x / 8);
            for (int by = by_lo; by <= by_hi; ++by)
              for (int bx = bx_lo; bx <= bx_hi; ++bx)
                block_cross_[std::size_t(bx) + std::size_t(bnx_) * (std::size_t(by) + std::size_t(bny_) * bz)] = 1;
          }
        }
  });
  const std::size_t sy = std::size_t(nx_), sz = std::size_t(nx_) * std::size_t(ny_);
  auto bits64 = [&](std::size_t j) {  // bits j..j+63 of ok, j on a word boundary or not
    const std::size_t wj = j >> 6, sh = j & 63;
    return sh == 0 ? ok[wj] : (ok[wj] >> sh) | (ok[wj + 1] << (64 - sh));
  };
  // Cells of one row 64 at a time: the AND of the four voxel rows around them, each with its
  // +x neighbour. A run of 64 cells straddles two words of cell_ok_, which other rows (other
  // threads) may share at the row's ends: atomic ORs.
  tbb::parallel_for(tbb::blocked_range<int>(0, nz_ - 1), [&](const tbb::blocked_range<int>& r) {
    for (int z = r.begin(); z != r.end(); ++z)
      for (int y = 0; y + 1 < ny_; ++y) {
        const std::size_t row = sy * std::size_t(y) + sz * std::size_t(z), cells = std::size_t(nx_ - 1);
        for (std::size_t x = 0; x < cells; x += 64) {
          const std::size_t i = row + x, count = std::min<std::size_t>(64, cells - x);
          std::uint64_t m = count == 64 ? ~std::uint64_t(0) : (std::uint64_t(1) << count) - 1;
          for (const std::size_t j : {i, i + sy, i + sz, i + sy + sz}) m &= bits64(j) & bits64(j + 1);
          if (!m) continue;
          const std::size_t w = i >> 6, sh = i & 63;
          __atomic_fetch_or(&cell_ok_[w], m << sh, __ATOMIC_RELAXED);
          if (sh) __atomic_fetch_or(&cell_ok_[w + 1], m >> (64 - sh), __ATOMIC_RELAXED);
        }
      }
  });
}

template <bool kGradient, bool kCheckBits>
Sample TsdfSampler::sample(Vec3d p, Vec3d* grad) const {
  Sample s;
  if (kGradient) *grad = {0, 0, 0};
  const double gx = (p.x - origin_.x) / vs_, gy = (p.y - origin_.y) / vs_, gz = (p.z - origin_.z) / vs_;
  if (!(gx >= 0) || !(gy >= 0) || !(gz >= 0)) return s;
  const int ix = int(gx), iy = int(gy), iz = int(gz);
  if (ix + 1 >= nx_ || iy + 1 >= ny_ || iz + 1 >= nz_) return s;
  if (kCheckBits) {
    const std::size_t i = vol_.index(ix, iy, iz);
    if (!((cell_ok_[i >> 6] >> (i & 63)) & 1u)) return s;
  }
  const double fx = gx - ix, fy = gy - iy, fz = gz - iz;
  double v[2][2][2];
  float wmin = std::numeric_limits<float>::infinity();
  for (int dz = 0; dz < 2; ++dz)
    for (int dy = 0; dy < 2; ++dy)
      for (int dx = 0; dx < 2; ++dx) {
        const Voxel& vx = vol_.at(ix + dx, iy + dy, iz + dz);
        v[dz][dy][dx] = vx.tsdf;
        wmin = std::min(wmin, vx.weight);
      }
  // Trilinear value and its partial derivatives.
  const double c00 = v[0][0][0] * (1 - fx) + v[0][0][1] * fx, c01 = v[0][1][0] * (1 - fx) + v[0][1][1] * fx;
  const double c10 = v[1][0][0] * (1 - fx) + v[1][0][1] * fx, c11 = v[1][1][0] * (1 - fx) + v[1][1][1] * fx;
  const double c0 = c00 * (1 - fy) + c01 * fy, c1 = c10 * (1 - fy) + c11 * fy;
  s.tsdf = float(c0 * (1 - fz) + c1 * fz);
  s.weight = wmin;
  s.valid = wmin >= min_w_;
  if (kGradient) {
    const double dx00 = v[0][0][1] - v[0][0][0], dx01 = v[0][1][1] - v[0][1][0];
    const double dx10 = v[1][0][1] - v[1][0][0], dx11 = v[1][1][1] - v[1][1][0];
    const double ddx = (dx00 * (1 - fy) + dx01 * fy) * (1 - fz) + (dx10 * (1 - fy) + dx11 * fy) * fz;
    const double ddy = (c01 - c00) * (1 - fz) + (c11 - c10) * fz;
    const double ddz = c1 - c0;
    const double k = mu_ / vs_;
    *grad = {ddx * k, ddy * k, ddz * k};
  }
  return s;
}

Sample TsdfSampler::at(Vec3d p) const { return sample<false, false>(p, nullptr); }
Sample TsdfSampler::at(Vec3d p, Vec3d& grad) const { return sample<true, false>(p, &grad); }
Sample TsdfSampler::confident_at(Vec3d p) const {
  return has_cell_bits() ? sample<false, true>(p, nullptr) : sample<false, false>(p, nullptr);
}

double TsdfSampler::uncrossable_exit(Vec3d o, Vec3d dir, double t) const {
  if (block_cross_.empty()) return t;
  const Vec3d p = o + dir * t;
  const double g[3] = {(p.x - origin_.x) / vs_, (p.y - origin_.y) / vs_, (p.z - origin_.z) / vs_};
  if (!(g[0] >= 0) || !(g[1] >= 0) || !(g[2] >= 0)) return t;
  const int ix = int(g[0]), iy = int(g[1]), iz = int(g[2]);
  if (ix + 1 >= nx_ || iy + 1 >= ny_ || iz + 1 >= nz_) return t;
  const int b[3] = {ix / 8, iy / 8, iz / 8};
  if (block_cross_[std::size_t(b[0]) + std::size_t(bnx_) * (std::size_t(b[1]) + std::size_t(bny_) * b[2])]) return t;
  const double o3[3] = {o.x, o.y, o.z}, d3[3] = {dir.x, dir.y, dir.z}, org[3] = {origin_.x, origin_.y, origin_.z};
  double te = std::numeric_limits<double>::infinity();
  for (int a = 0; a < 3; ++a) {
    if (d3[a] > 0)
      te = std::min(te, (org[a] + vs_ * (8.0 * b[a] + 8) - o3[a]) / d3[a]);
    else if (d3[a] < 0)
      te = std::min(te, (org[a] + vs_ * (8.0 * b[a]) - o3[a]) / d3[a]);
  }
  return std::isfinite(te) && te > t ? te : t;
}

void TsdfSampler::prefetch(Vec3d p, bool cell_bits) const {
  // The cell from a multiplication rather than sample()'s division (cheaper, and a cell off by
  // one at a rounding boundary only prefetches a neighbour). The voxels are asked for even
  // where the cell bit will say that the sample does not read them: waiting for the bit here
  // would cost the latency this hides.
  const double gx = (p.x - origin_.x) * inv_vs_, gy = (p.y - origin_.y) * inv_vs_, gz = (p.z - origin_.z) * inv_vs_;
  if (!(gx >= 0) || !(gy >= 0) || !(gz >= 0)) return;
  const int ix = int(gx), iy = int(gy), iz = int(gz);
  if (ix + 1 >= nx_ || iy + 1 >= ny_ || iz + 1 >= nz_) return;
  const std::size_t i = vol_.index(ix, iy, iz);
  if (cell_bits && !cell_ok_.empty()) __builtin_prefetch(&cell_ok_[i >> 6]);
  const Voxel* c = vol_.data() + i;
  const std::size_t sy = std::size_t(nx_), sz = std::size_t(nx_) * std::size_t(ny_);
  for (const std::size_t o : {std::size_t(0), sy, sz, sy + sz}) {
    __builtin_prefetch(c + o);
    __builtin_prefetch(c + o + 1);
  }
}

bool TsdfSampler::inside(Vec3d p, double margin) const {
  return p.x >= origin_.x + margin && p.y >= origin_.y + margin && p.z >= origin_.z + margin &&
         p.x <= origin_.x + (nx_ - 1) * vs_ - margin && p.y <= origin_.y + (ny_ - 1) * vs_ - margin &&
         p.z <= origin_.z + (nz_ - 1) * vs_ - margin;
}

bool TsdfSampler::clip_ray(Vec3d o, Vec3d d, double& t0, double& t1) const {
  t0 = -std::numeric_limits<double>::infinity();
  t1 = std::numeric_limits<double>::infinity();
  const double eps = 1e-6 * vs_;
  const double lo[3] = {origin_.x, origin_.y, origin_.z};
  const double hi[3] = {origin_.x + (nx_ - 1) * vs_ - eps, origin_.y + (ny_ - 1) * vs_ - eps,
                        origin_.z + (nz_ - 1) * vs_ - eps};
  for (int a = 0; a < 3; ++a) {
    if (std::abs(d[a]) < 1e-15) {
      if (o[a] < lo[a] || o[a] > hi[a]) return false;
      continue;
    }
    double ta = (lo[a] - o[a]) / d[a], tb = (hi[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  return t1 > t0;
}

// ---------------------------------------------------------------------------------------
// Pose refinement

PoseRefineResult refine_pose(const TsdfSampler& model, const Frame& f, const Rigid3d& T_init, Vec3d pivot,
                             const IntegrationParams& ip, const PoseRefineParams& prm) {
  PoseRefineResult res;
  res.T_world_camera = T_init;
  // The frame's points in camera coordinates.
  std::vector<Vec3d> pc;
  const int stride = std::max(1, prm.pixel_stride);
  for (int v = stride / 2; v < f.height; v += stride)
    for (int u = stride / 2; u < f.width; u += stride) {
      const std::size_t i = std::size_t(v) * f.width + u;
      const float d = f.depth_m[i];
      if (!usable_depth(d, ip) || !(pixel_weight(f, i, ip) > 0)) continue;
      pc.push_back({(u - f.K.cx) / f.K.fx * d, (v - f.K.cy) / f.K.fy * d, double(d)});
    }
  if (pc.size() < prm.min_points) return res;
  const double L = 0.1;  // rotation scaled by a lever of 10 cm: comparable units in the system
  Rigid3d T = T_init;
  for (int it = 0; it < prm.max_iterations; ++it) {
    double H[6][6] = {}, g[6] = {};
    double sum_r2 = 0;
    std::size_t used = 0;
    for (const Vec3d& p : pc) {
      const Vec3d pw = T * p;
      Vec3d n;
      const Sample s = model.at(pw, n);
      if (!s.valid || std::abs(s.tsdf) > prm.max_abs_tsdf) continue;
      // The raw gradient, not the unit normal: the fused field is a projective distance whose
      // slope is often 1.5-2.5 rather than 1, and linearising with the unit normal would
      // overshoot by that factor (and oscillate).
      const double gn = norm(n);
      if (!(gn > 0.3) || !(gn < 6.0)) continue;  // not a clean distance field here
      const double r = double(s.tsdf) * model.truncation();
      const Vec3d q = cross(pw - pivot, n) * (1.0 / L);
      const double J[6] = {q.x, q.y, q.z, n.x, n.y, n.z};
      const double ar = std::abs(r);
      const double w = ar <= prm.huber_m ? 1.0 : prm.huber_m / ar;
      for (int a = 0; a < 6; ++a) {
        g[a] += w * J[a] * r;
        for (int b = 0; b <= a; ++b) H[a][b] += w * J[a] * J[b];
      }
      if (ar <= 2 * prm.huber_m) sum_r2 += r * r;
      ++used;
    }
    res.points = used;
    res.iterations = it + 1;
    if (used < prm.min_points) return res.refined ? res : PoseRefineResult{T_init, false, it + 1, used, 0};
    res.rms_m = std::sqrt(sum_r2 / double(used));
    double trace = 0;
    for (int a = 0; a < 6; ++a) {
      for (int b = 0; b < a; ++b) H[b][a] = H[a][b];
      trace += H[a][a];
    }
    for (int a = 0; a < 6; ++a) H[a][a] += 1e-3 * trace / 6 + 1e-12;
    double rhs[6], x[6];
    for (int a = 0; a < 6; ++a) rhs[a] = -g[a];
    if (!solve6(H, rhs, x)) break;
    const Vec3d w{x[0] / L, x[1] / L, x[2] / L}, t{x[3], x[4], x[5]};
    const Mat3d dR = rotation_from_vector(w);
    T.R = dR * T.R;
    T.t = pivot + dR * (T.t - pivot) + t;
    res.T_world_camera = T;
    res.refined = true;
    if (norm(t) < 1e-6 && norm(w) < 1e-6) break;
  }
  if (res.refined && norm(res.T_world_camera.t - T_init.t) > prm.max_step_m) {
    res.T_world_camera = T_init;  // a jump this large is a failed solve, not a correction
    res.refined = false;
  }
  return res;
}

// ---------------------------------------------------------------------------------------
// Outlier rejection

OutlierStats reject_outliers(const TsdfSampler& model, Frame& f, const IntegrationParams& ip,
                             const OutlierParams& prm, std::vector<float>* carve_depth) {
  OutlierStats st;
  const std::size_t n = std::size_t(f.width) * f.height;
  enum : std::uint8_t { kUnjudged = 0, kResidual = 1, kFree = 2 };
  std::vector<std::uint8_t> kind(n, kUnjudged);
  std::vector<float> residual(n, 0.0f), predicted(n, 0.0f);
  const double mu = model.truncation(), vs = model.voxel();
  const Rigid3d& T = f.T_world_camera;
  // The model's own threshold: cells below it are answered without reading voxels.
  const bool bits = model.has_cell_bits() && prm.min_weight == model.min_weight();
  std::atomic<std::size_t> samples{0};
  // Each ray's march is a chain of dependent samples, most of them cache misses in a volume
  // far larger than the cache, so the rays of a row range are marched kLanes at a time, one
  // step each in turn: a step ends by prefetching the voxels of its ray's next sample, which
  // arrive while the other lanes take theirs. Every ray takes exactly the samples, in exactly
  // the order, that a march on its own would.
  constexpr int kLanes = 8;
  struct Ray {
    std::size_t i = 0;
    Vec3d dir{}, p{};
    double t = 0, t1 = 0, t_end = 0, t_prev = 0, s_prev = 0;
    float d = 0;
    int step = 0;
    bool prev_free = false, final = false;  // final: the last sample, at the measured depth
  };
  tbb::parallel_for(tbb::blocked_range<int>(0, f.height), [&](const tbb::blocked_range<int>& rows) {
    std::size_t taken = 0;
    const std::size_t last = std::size_t(rows.end()) * f.width;
    std::size_t next_pixel = std::size_t(rows.begin()) * f.width;
    // Starts the ray of the next pixel whose depth is usable and whose ray meets the model's
    // box in front of that depth; false when the range has none left.
    auto start = [&](Ray& r) {
      for (; next_pixel < last; ++next_pixel) {
        const std::size_t i = next_pixel;
        const float d = f.depth_m[i];
        if (!usable_depth(d, ip)) continue;
        const int u = int(i % std::size_t(f.width)), v = int(i / std::size_t(f.width));
        const Vec3d dir = T.R * Vec3d{(u - f.K.cx) / f.K.fx, (v - f.K.cy) / f.K.fy, 1.0};
        double t0, t1;
        if (!model.clip_ray(T.t, dir, t0, t1)) continue;
        t0 = std::max(t0, ip.min_depth_m);
        if (d + mu < t0 || t1 < t0) continue;  // the point is in front of the model's box
        r = Ray{};
        r.i = i;
        r.dir = dir;
        r.d = d;
        r.t = t0;
        r.t1 = t1;
        r.t_end = std::min(t1, double(d) + mu);
        ++next_pixel;
        return true;
      }
      return false;
    };
    // Places the ray's next sample (after the block jump) and prefetches it; false when the
    // march has ended without a crossing.
    auto place = [&](Ray& r) {
      if (!(r.step < 100000 && r.t <= r.t_end)) return false;
      if (bits) {
        // Samples that cannot end the march are skipped: the ray jumps to half a voxel before
        // it leaves a block where no sample is confident and not positive, and the sample
        // there sets the state the next block is entered with.
        const double land = model.uncrossable_exit(T.t, r.dir, r.t) - 0.5 * vs;
        if (land > r.t + vs) r.t = land;
      }
      r.p = T.t + r.dir * r.t;
      model.prefetch(r.p, bits);
      return true;
    };
    // The end of a ray without a crossing: its depth is free space if the model says so there.
    auto place_final = [&](Ray& r) {
      if (!(r.d <= r.t1)) return false;
      r.final = true;
      r.p = T.t + r.dir * double(r.d);
      model.prefetch(r.p, false);
      return true;
    };
    // Takes the ray's pending sample; false when the ray is done.
    auto take = [&](Ray& r) {
      if (r.final) {
        const Sample s = model.at(r.p);
        if (s.weight >= prm.min_weight && s.tsdf > 0.5f) kind[r.i] = kFree;
        return false;
      }
      ++taken;
      const Sample s = bits ? model.confident_at(r.p) : model.at(r.p);
      if (s.weight >= prm.min_weight) {
        if (s.tsdf <= 0 && r.prev_free) {
          const double t_cross = r.t_prev + (r.t - r.t_prev) * r.s_prev / (r.s_prev - double(s.tsdf));
          kind[r.i] = kResidual;
          residual[r.i] = float(r.d - t_cross);
          predicted[r.i] = float(t_cross);
          return false;
        }
        r.prev_free = s.tsdf > 0;
        r.s_prev = s.tsdf;
        r.t_prev = r.t;
        r.t += r.prev_free ? std::max(0.5 * vs, 0.5 * double(s.tsdf) * mu) : 0.5 * vs;
      } else {
        r.prev_free = false;
        r.t += vs;
      }
      ++r.step;
      return place(r) || place_final(r);
    };
    // A lane's next ray with its first sample placed; false when the range is exhausted.
    auto refill = [&](Ray& r) {
      while (start(r))
        if (place(r) || place_final(r)) return true;
      return false;
    };
    Ray lane[kLanes];
    bool busy[kLanes];
    int active = 0;
    for (int k = 0; k < kLanes; ++k) active += busy[k] = refill(lane[k]);
    while (active > 0)
      for (int k = 0; k < kLanes; ++k)
        if (busy[k] && !take(lane[k]) && !(busy[k] = refill(lane[k]))) --active;
    samples += taken;
  });
  st.samples = samples.load();
  // The frame's own spread: median and MAD of the residuals within the truncation band.
  std::vector<float> r;
  for (std::size_t i = 0; i < n; ++i)
    if (kind[i] == kResidual && std::abs(residual[i]) < mu) r.push_back(residual[i]);
  double med = 0, mad = 0;
  if (r.size() >= 50) {
    std::nth_element(r.begin(), r.begin() + long(r.size() / 2), r.end());
    med = r[r.size() / 2];
    for (auto& x : r) x = float(std::abs(x - med));
    std::nth_element(r.begin(), r.begin() + long(r.size() / 2), r.end());
    mad = r[r.size() / 2];
  }
  const double floor_m = prm.min_threshold_m > 0 ? prm.min_threshold_m : vs;
  const double thr = std::clamp(prm.sigmas * 1.4826 * mad, floor_m, mu);
  st.offset_m = med;
  st.threshold_m = thr;
  if (carve_depth) *carve_depth = f.depth_m;
  for (std::size_t i = 0; i < n; ++i) {
    if (kind[i] == kUnjudged) continue;
    ++st.judged;
    const bool bad = kind[i] == kFree || std::abs(double(residual[i]) - med) > thr;
    if (bad) {
      if (carve_depth && kind[i] == kResidual && residual[i] > 0) (*carve_depth)[i] = predicted[i];
      f.depth_m[i] = 0.0f;
      ++st.rejected;
    }
  }
  return st;
}

// ---------------------------------------------------------------------------------------
// Depth edges

std::size_t drop_depth_edges(Frame& f, int radius) {
  if (radius <= 0) return 0;
  const int w = f.width, h = f.height;
  const std::size_t n = std::size_t(w) * h;
  auto valid = [&](std::size_t i) { return f.depth_m[i] > 0 && std::isfinite(f.depth_m[i]); };
  std::vector<int> dist(n, radius + 1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = std::size_t(y) * w + x;
      if (!valid(i)) continue;
      const float z = f.depth_m[i];
      const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
      for (int k = 0; k < 4; ++k) {
        if (nx[k] < 0 || nx[k] >= w || ny[k] < 0 || ny[k] >= h) continue;
        const std::size_t j = std::size_t(ny[k]) * w + nx[k];
        if (!valid(j) || std::abs(f.depth_m[j] - z) > 0.02f + 0.02f * std::min(z, f.depth_m[j])) {
          dist[i] = 0;
          break;
        }
      }
    }
  util::chebyshev_distance(dist, w, h);
  std::size_t dropped = 0;
  for (std::size_t i = 0; i < n; ++i)
    if (valid(i) && dist[i] <= radius) {
      f.depth_m[i] = 0.0f;
      ++dropped;
    }
  return dropped;
}

// ---------------------------------------------------------------------------------------
// Two-pass fusion

namespace {

/// The final volume, with the free-space map completed from the carve images (see below).
class HeldVolume final : public Integrator {
 public:
  HeldVolume(TsdfVolume v, Device d, IntegrationParams p, std::size_t updates)
      : vol_(std::move(v)), dev_(d), params_(p), updates_(updates) {}
  std::size_t integrate(const Frame&) override {
    throw Error(ErrorKind::internal, "refine: the fused volume is final");
  }
  std::size_t total_updates() override { return updates_; }
  const TsdfVolume& volume() override { return vol_; }
  Device device() const override { return dev_; }
  const IntegrationParams& params() const override { return params_; }

 private:
  TsdfVolume vol_;
  Device dev_;
  IntegrationParams params_;
  std::size_t updates_;
};

/// Block-level space carving (the integrator's own rule, core::block_seen_empty) from a depth
/// image other than the one integrated. Dropping a pixel from integration (depth 0) would
/// otherwise also stop it from carving: a block is only seen empty when every pixel of its
/// footprint has a depth behind it, so scattered rejected pixels would leave free space
/// "never seen" and the extraction's unobserved-space policy would close surfaces there.
class Carver {
 public:
  Carver(const VolumeGeometry& g, const IntegrationParams& ip)
      : g_(g), grid_(block_grid(g)), pf_(core_params(ip)), free_(g.block_count(), 0), count_(g.block_count(), 0) {}
  void carve(const Frame& pose_and_camera, const std::vector<float>& depth, bool use_confidence) {
    Frame cf;
    cf.width = pose_and_camera.width;
    cf.height = pose_and_camera.height;
    cf.K = pose_and_camera.K;
    cf.T_world_camera = pose_and_camera.T_world_camera;
    cf.depth_m = depth;
    if (use_confidence) cf.confidence = pose_and_camera.confidence;
    const core::DepthPyramidView pyr = build_depth_pyramid(cf, pf_, pyramid_);
    const core::CameraF cam = camera_of(cf);
    const int nbx = g_.bx(), nby = g_.by(), nbz = g_.bz();
    tbb::parallel_for(tbb::blocked_range<int>(0, nbz), [&](const tbb::blocked_range<int>& r) {
      for (int bz = r.begin(); bz < r.end(); ++bz)
        for (int by = 0; by < nby; ++by)
          for (int bx = 0; bx < nbx; ++bx) {
            const std::size_t b = std::size_t(bx) + std::size_t(nbx) * (std::size_t(by) + std::size_t(nby) * bz);
            if (!free_[b] && core::block_seen_empty(grid_, cam, pyr, pf_, bx, by, bz))
              free_[b] = core::count_empty_view(count_[b], pf_);
          }
    });
  }
  const std::vector<std::uint8_t>& free_blocks() const { return free_; }

 private:
  VolumeGeometry g_;
  core::BlockGridF grid_;
  core::IntegrateParamsF pf_;
  std::vector<float> pyramid_;
  std::vector<std::uint8_t> free_, count_;
};

}  // namespace

std::unique_ptr<Integrator> fuse_capture(CaptureSource& src, const FrameRefineOptions& o, const IntegrationParams& ip,
                                         const IntegratorFactory& make, const FrameCallback& on_frame,
                                         const PassProgress& progress, FusionStats* stats_out) {
  FusionStats st;
  const int passes = (o.refine_poses || o.reject_outliers) ? 2 : 1;
  const bool judge_first = o.reject_outliers && o.reject_in_first_pass;  // rejection in pass 1 too
  st.passes = passes;
  const std::size_t total = std::max<std::size_t>(1, src.info().frames_usable);
  std::vector<Rigid3d> capture_pose, pose;
  std::vector<std::size_t> frame_index;  // Frame::index of pose[i]
  PoseRefineParams prp;
  OutlierParams orp;
  orp.sigmas = o.outlier_sigmas;

  auto integ = make();
  const VolumeGeometry g = integ->volume().geometry();
  const Box3d b = g.bounds();
  const Vec3d pivot = (b.min + b.max) * 0.5;
  const double mu = ip.truncation_m;
  std::size_t judged = 0, rejected = 0;
  Carver carver(g, ip);
  std::vector<float> original, carve_depth;

  // Pass 1: the capture's poses, corrected by the last refinement (ARKit drifts smoothly, so the
  // previous frame's correction is the best guess for this one), aligned to the model so far.
  Frame f;
  Rigid3d correction = Rigid3d::identity();
  std::size_t idx = 0;
  while (src.next(f)) {
    ++st.frames_read;
    if (on_frame) on_frame(f);
    capture_pose.push_back(f.T_world_camera);
    frame_index.push_back(f.index);
    if (passes == 1) original = f.depth_m;
    st.edge_pixels_dropped += drop_depth_edges(f, o.drop_edges_px);
    Rigid3d T = correction * f.T_world_camera;
    if (passes == 2 && idx > 0 && (o.refine_poses || judge_first)) {
      const TsdfSampler model(integ->volume(), mu, prp.min_weight, judge_first);
      if (o.refine_poses) {
        const PoseRefineResult r = refine_pose(model, f, T, pivot, ip, prp);
        if (r.refined) {
          T = r.T_world_camera;
          correction = T * capture_pose.back().inverse();
        }
      }
      if (judge_first) {
        f.T_world_camera = T;
        (void)reject_outliers(model, f, ip, orp);
      }
    }
    f.T_world_camera = T;
    pose.push_back(T);
    const std::size_t updated = integ->integrate(f);
    if (passes == 1) {
      carver.carve(f, original, true);
      if (updated == 0) ++st.frames_seeing_nothing;
      else ++st.frames_integrated;
    }
    ++idx;
    if (progress) progress(1, passes, double(idx) / double(total));
  }

  if (passes == 2) {
    // Pass 2: every frame again, into a fresh volume, against the whole first-pass model.
    std::unique_ptr<Integrator> first = std::move(integ);
    const TsdfSampler model(first->volume(), mu, prp.min_weight, o.reject_outliers);
    integ = make();
    src.rewind();
    idx = 0;
    while (src.next(f) && idx < pose.size()) {
      original = f.depth_m;
      (void)drop_depth_edges(f, o.drop_edges_px);
      Rigid3d T = pose[idx];
      if (o.refine_poses) {
        const PoseRefineResult r = refine_pose(model, f, T, pivot, ip, prp);
        if (r.refined) {
          T = r.T_world_camera;
          ++st.poses_refined;
        }
      }
      f.T_world_camera = T;
      pose[idx] = T;
      if (o.reject_outliers) {
        // Judge the unfiltered depth (so that the carve image keeps every pixel), then apply
        // both the rejection and the edge filter to what is integrated.
        Frame judged_frame = f;
        judged_frame.depth_m = original;
        const OutlierStats os = reject_outliers(model, judged_frame, ip, orp, &carve_depth);
        judged += os.judged;
        rejected += os.rejected;
        for (std::size_t i = 0; i < f.depth_m.size(); ++i)
          if (judged_frame.depth_m[i] == 0.0f) f.depth_m[i] = 0.0f;
      } else {
        carve_depth = original;
      }
      const std::size_t updated = integ->integrate(f);
      carver.carve(f, carve_depth, !o.reject_outliers);
      if (updated == 0) ++st.frames_seeing_nothing;
      else ++st.frames_integrated;
      ++idx;
      if (progress) progress(2, passes, double(idx) / double(total));
    }
  }
  double sum_t = 0, sum_a = 0;
  for (std::size_t i = 0; i < pose.size(); ++i) {
    const double dt = norm(pose[i].t - capture_pose[i].t);
    sum_t += dt;
    st.max_correction_m = std::max(st.max_correction_m, dt);
    sum_a += rotation_angle(pose[i].R * transpose(capture_pose[i].R)) * 180 / kPi;
  }
  if (!pose.empty()) {
    st.mean_correction_m = sum_t / double(pose.size());
    st.mean_correction_deg = sum_a / double(pose.size());
  }
  st.rejected_share = judged ? double(rejected) / double(judged) : 0;
  if (o.refine_poses)
    for (std::size_t i = 0; i < pose.size(); ++i) st.fused_poses[frame_index[i]] = pose[i];
  if (stats_out) *stats_out = std::move(st);

  TsdfVolume out = integ->volume();
  auto& fb = out.free_blocks();
  const auto& extra = carver.free_blocks();
  for (std::size_t i = 0; i < fb.size() && i < extra.size(); ++i) fb[i] = fb[i] || extra[i];
  const Device dev = integ->device();
  const std::size_t updates = integ->total_updates();
  return std::make_unique<HeldVolume>(std::move(out), dev, ip, updates);
}

}  // namespace scanforge::refine
