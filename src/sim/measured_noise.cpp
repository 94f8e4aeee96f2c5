// The measured sensor model (see measured_noise.hpp and docs/NOISE_MODEL.md). Random fields are
// white noise drawn row by row from streams keyed by (seed, purpose, frame, row), blurred with a
// separable Gaussian and normalised analytically to unit variance; long correlation lengths are
// generated on a coarse grid (at most 1/5 of the blur per cell) and interpolated bilinearly.
// Per-pixel draws use streams keyed by (seed, purpose, frame, pixel). Nothing depends on the
// thread count or the order in which rows are processed.
#include "util/chebyshev.hpp"
#include "sim/measured_noise.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <limits>

#include "scanforge/error.hpp"
#include "sim/rng.hpp"

namespace scanforge::sim {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr std::uint64_t kShortField = 0x6673686F7274ull;   // "fshort"
constexpr std::uint64_t kLongField = 0x666C6F6E67ull;      // "flong"
constexpr std::uint64_t kTailField = 0x667461696Cull;      // "ftail"
constexpr std::uint64_t kConfField = 0x66636F6E66ull;      // "fconf"
constexpr std::uint64_t kPixelStream = 0x6D706978656Cull;  // "mpixel"
constexpr std::uint64_t kFrameStream = 0x6D6672616D65ull;  // "mframe"

std::vector<double> gaussian_kernel(double sigma, int radius) {
  std::vector<double> k(std::size_t(2 * radius + 1));
  double sum = 0;
  for (int i = -radius; i <= radius; ++i) sum += k[std::size_t(i + radius)] = std::exp(-0.5 * i * i / (sigma * sigma));
  for (auto& v : k) v /= sum;
  return k;
}

/// Unit-variance Gaussian random field of w x h pixels with a Gaussian blur of sigma_px.
std::vector<float> blurred_field(int w, int h, double sigma_px, std::uint64_t seed, std::uint64_t stream,
                                 std::uint64_t frame) {
  const std::size_t n = std::size_t(w) * std::size_t(h);
  std::vector<float> out(n, 0.0f);
  if (!(sigma_px > 0)) {  // white noise
    for (int y = 0; y < h; ++y) {
      SplitMix64 rng = SplitMix64::keyed(seed, stream, frame, std::uint64_t(y));
      for (int x = 0; x < w; ++x) out[std::size_t(y) * w + x] = float(rng.normal());
    }
    return out;
  }
  const int cell = std::max(1, int(sigma_px / 5.0));
  const double sc = sigma_px / cell;  // blur in cells
  const int radius = std::max(1, int(std::ceil(3.0 * sc)));
  const int cw = (w - 1) / cell + 2, ch = (h - 1) / cell + 2;  // coarse samples covering the image (+1 for bilinear)
  const int pw = cw + 2 * radius, ph = ch + 2 * radius;
  std::vector<double> noise(std::size_t(pw) * ph);
  for (int y = 0; y < ph; ++y) {
    SplitMix64 rng = SplitMix64::keyed(seed, stream, frame, std::uint64_t(y));
    for (int x = 0; x < pw; ++x) noise[std::size_t(y) * pw + x] = rng.normal();
  }
  const std::vector<double> k = gaussian_kernel(sc, radius);
  double k2 = 0;
  for (double v : k) k2 += v * v;
  const double norm = 1.0 / k2;  // (sum k^2)^2 is the variance of the separable blur: divide by its sqrt twice
  // Horizontal pass over all padded rows, then vertical, keeping only the coarse window.
  std::vector<double> hpass(std::size_t(cw) * ph);
  for (int y = 0; y < ph; ++y)
    for (int x = 0; x < cw; ++x) {
      double s = 0;
      const double* row = &noise[std::size_t(y) * pw + x];
      for (int t = 0; t <= 2 * radius; ++t) s += k[std::size_t(t)] * row[t];
      hpass[std::size_t(y) * cw + x] = s;
    }
  std::vector<double> coarse(std::size_t(cw) * ch);
  for (int y = 0; y < ch; ++y)
    for (int x = 0; x < cw; ++x) {
      double s = 0;
      for (int t = 0; t <= 2 * radius; ++t) s += k[std::size_t(t)] * hpass[std::size_t(y + t) * cw + x];
      coarse[std::size_t(y) * cw + x] = s * norm;
    }
  for (int y = 0; y < h; ++y) {
    const double gy = double(y) / cell;
    const int y0 = int(gy);
    const double fy = gy - y0;
    for (int x = 0; x < w; ++x) {
      const double gx = double(x) / cell;
      const int x0 = int(gx);
      const double fx = gx - x0;
      const double* c0 = &coarse[std::size_t(y0) * cw + x0];
      const double* c1 = c0 + cw;
      const double v = (1 - fy) * ((1 - fx) * c0[0] + fx * c0[1]) + fy * ((1 - fx) * c1[0] + fx * c1[1]);
      out[std::size_t(y) * w + x] = float(v);
    }
  }
  return out;
}

/// A field correlated across frames with correlation rho from one frame to the next:
/// sum_k rho^k G(frame - k), truncated and renormalised to unit variance.
std::vector<float> temporal_field(int w, int h, double sigma_px, double rho, std::uint64_t seed, std::uint64_t stream,
                                  std::uint64_t frame) {
  int terms = 1;
  if (rho > 0) {
    while (terms < 13 && std::pow(rho, terms) >= 0.02) ++terms;
  }
  std::vector<float> acc(std::size_t(w) * h, 0.0f);
  double var = 0;
  for (int k = 0; k < terms; ++k) {
    const double c = std::pow(rho, k);
    var += c * c;
    const auto g = blurred_field(w, h, sigma_px, seed, stream, frame - std::uint64_t(k));
    for (std::size_t i = 0; i < acc.size(); ++i) acc[i] += float(c * g[i]);
  }
  const float s = float(1.0 / std::sqrt(var));
  for (auto& v : acc) v *= s;
  return acc;
}

double phi(double x) { return 0.5 * std::erfc(-x / std::sqrt(2.0)); }

/// Inverse of the standard normal CDF (Acklam's rational approximation, |error| < 1.2e-9),
/// used once per frame for the heavy-tail threshold.
double inverse_phi(double p) {
  static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02,
                             1.383577518672690e+02,  -3.066479806614716e+01, 2.506628277459239e+00};
  static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02,
                             6.680131188771972e+01,  -1.328068155288572e+01};
  static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00,
                             -2.549732539343734e+00, 4.374664141464968e+00,  2.938163982698783e+00};
  static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                             3.754408661907416e+00};
  p = std::clamp(p, 1e-12, 1 - 1e-12);
  if (p < 0.02425) {
    const double q = std::sqrt(-2 * std::log(p));
    return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
           ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
  }
  if (p > 1 - 0.02425) return -inverse_phi(1 - p);
  const double q = p - 0.5, r = q * q;
  return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
         (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
}

/// Beta(a, a) by Johnk's method (a < 1 keeps the acceptance rate high).
double beta_symmetric(SplitMix64& rng, double a) {
  if (!(a > 0)) return rng.uniform();
  for (int i = 0; i < 1000; ++i) {
    const double x = std::pow(rng.uniform(), 1.0 / a), y = std::pow(rng.uniform(), 1.0 / a);
    if (x + y <= 1 && x + y > 0) return x / (x + y);
  }
  return 0.5;
}

struct ConfidenceP {
  double high, medium;
};

ConfidenceP confidence_probabilities(const MeasuredNoiseParams& p, double z, double cos_inc, int d) {
  const int rb = z < 2.5 ? 0 : (z < 4.0 ? 1 : 2);
  if (d <= 2) return {p.edge_high[d][rb], p.edge_medium[d][rb]};
  double ph = z < 0.5 ? 0.98 : z < 2.5 ? 0.88 : z < 4.0 ? 0.75 : z < 4.5 ? 0.29 : z < 5.0 ? 0.21 : 0.01;
  const double inc = std::acos(std::clamp(cos_inc, 0.0, 1.0)) * 180 / kPi;
  ph *= inc < 30 ? 1.0 : inc < 45 ? 0.85 : inc < 60 ? 0.5 : inc < 80 ? 0.8 : 0.01;
  if (d <= 5) ph *= p.interior_band_factor_3_5;
  else if (d <= 10) ph *= p.interior_band_factor_6_10;
  const double ratio = z < 2.5 ? 0.7 : (z < 4.0 ? 0.4 : 0.15);  // medium : low
  return {ph, (1 - ph) * ratio / (1 + ratio)};
}

double per_frame_rho(double rho60, double rate_hz) {
  if (!(rho60 > 0)) return 0;
  return std::pow(rho60, 60.0 / std::max(1e-6, rate_hz));
}

}  // namespace

namespace {
struct NamedParam {
  const char* name;
  double MeasuredNoiseParams::*field;
};
constexpr NamedParam kParams[] = {
    {"discontinuity_abs_m", &MeasuredNoiseParams::discontinuity_abs_m},
    {"discontinuity_rel", &MeasuredNoiseParams::discontinuity_rel},
    {"max_range_m", &MeasuredNoiseParams::max_range_m},
    {"interior_band_factor_3_5", &MeasuredNoiseParams::interior_band_factor_3_5},
    {"interior_band_factor_6_10", &MeasuredNoiseParams::interior_band_factor_6_10},
    {"confidence_blur_px", &MeasuredNoiseParams::confidence_blur_px},
    {"sigma_high_a", &MeasuredNoiseParams::sigma_high_a},
    {"sigma_high_b", &MeasuredNoiseParams::sigma_high_b},
    {"sigma_high_c", &MeasuredNoiseParams::sigma_high_c},
    {"sigma_medium_a", &MeasuredNoiseParams::sigma_medium_a},
    {"sigma_medium_b", &MeasuredNoiseParams::sigma_medium_b},
    {"sigma_low_a", &MeasuredNoiseParams::sigma_low_a},
    {"sigma_low_b", &MeasuredNoiseParams::sigma_low_b},
    {"short_variance_share", &MeasuredNoiseParams::short_variance_share},
    {"short_blur_px", &MeasuredNoiseParams::short_blur_px},
    {"long_blur_px", &MeasuredNoiseParams::long_blur_px},
    {"tail_area_share", &MeasuredNoiseParams::tail_area_share},
    {"tail_scale", &MeasuredNoiseParams::tail_scale},
    {"core_scale", &MeasuredNoiseParams::core_scale},
    {"frame_scale_sdlog", &MeasuredNoiseParams::frame_scale_sdlog},
    {"field_correlation_60hz", &MeasuredNoiseParams::field_correlation_60hz},
    {"bias_offset_sigma_m", &MeasuredNoiseParams::bias_offset_sigma_m},
    {"bias_scale_sigma", &MeasuredNoiseParams::bias_scale_sigma},
    {"bias_correlation_60hz", &MeasuredNoiseParams::bias_correlation_60hz},
    {"tilt_sigma_deg", &MeasuredNoiseParams::tilt_sigma_deg},
    {"tilt_correlation_60hz", &MeasuredNoiseParams::tilt_correlation_60hz},
    {"flying_beta", &MeasuredNoiseParams::flying_beta},
    {"flying_confidence_low", &MeasuredNoiseParams::flying_confidence_low},
    {"flying_confidence_medium", &MeasuredNoiseParams::flying_confidence_medium},
    {"overshoot_probability", &MeasuredNoiseParams::overshoot_probability},
    {"overshoot_min_m", &MeasuredNoiseParams::overshoot_min_m},
    {"overshoot_max_m", &MeasuredNoiseParams::overshoot_max_m},
    {"background_depth_m", &MeasuredNoiseParams::background_depth_m},
    {"dropout_edge_probability", &MeasuredNoiseParams::dropout_edge_probability},
    {"dropout_grazing_probability", &MeasuredNoiseParams::dropout_grazing_probability},
    {"grazing_deg", &MeasuredNoiseParams::grazing_deg},
};
}  // namespace

bool set_measured_noise_parameter(MeasuredNoiseParams& p, const std::string& name, double value) {
  for (const auto& np : kParams)
    if (name == np.name) {
      p.*(np.field) = value;
      return true;
    }
  if (name == "float16_storage") {
    p.float16_storage = value != 0;
    return true;
  }
  for (int d = 0; d < 3; ++d) {
    if (name == "flying_probability_" + std::to_string(d)) {
      p.flying_probability[d] = value;
      return true;
    }
    for (int r = 0; r < 3; ++r) {
      const std::string suffix = "_" + std::to_string(d) + "_" + std::to_string(r);
      if (name == "edge_high" + suffix) return p.edge_high[d][r] = value, true;
      if (name == "edge_medium" + suffix) return p.edge_medium[d][r] = value, true;
    }
  }
  return false;
}

std::vector<std::string> measured_noise_parameter_list() {
  std::vector<std::string> v;
  for (const auto& np : kParams) v.push_back(np.name);
  v.push_back("float16_storage");
  for (int d = 0; d < 3; ++d) v.push_back("flying_probability_" + std::to_string(d));
  v.push_back("edge_high_D_R, edge_medium_D_R (D = 0..2 px, R = 0..2 range bin)");
  return v;
}

long stored_depth_mm(double z, bool float16) {
  if (!(z > 0) || !std::isfinite(z)) return 0;
  if (float16) {
    int e = 0;
    std::frexp(z, &e);                              // z = m 2^e, m in [0.5, 1)
    const double quantum = std::ldexp(1.0, e - 11);  // 11 significant bits
    z = std::nearbyint(z / quantum) * quantum;      // round to nearest, ties to even
  }
  return std::lround(z * 1000.0);
}

double measured_sigma_m(const MeasuredNoiseParams& p, Confidence level, double z) {
  switch (level) {
    case confidence_high: return p.sigma_high_a + p.sigma_high_b * z * z + (z > 0 ? p.sigma_high_c / z : 0);
    case confidence_medium: return p.sigma_medium_a + p.sigma_medium_b * z * z;
    default: return p.sigma_low_a + p.sigma_low_b * z * z;
  }
}

std::vector<FrameNoiseState> frame_noise_states(const MeasuredNoiseParams& p, std::size_t count, double rate_hz,
                                                std::uint64_t seed) {
  std::vector<FrameNoiseState> s(count);
  const double rb = per_frame_rho(p.bias_correlation_60hz, rate_hz);
  const double rt = per_frame_rho(p.tilt_correlation_60hz, rate_hz);
  const double tilt = p.tilt_sigma_deg * kPi / 180;
  double off = 0, rel = 0, tx = 0, ty = 0;
  for (std::size_t f = 0; f < count; ++f) {
    SplitMix64 rng = SplitMix64::keyed(seed, kFrameStream, f);
    const double n_scale = rng.normal(), n_off = rng.normal(), n_rel = rng.normal(), n_tx = rng.normal(),
                 n_ty = rng.normal();
    const double ib = f == 0 ? 1.0 : std::sqrt(1 - rb * rb), it = f == 0 ? 1.0 : std::sqrt(1 - rt * rt);
    const double kb = f == 0 ? 0.0 : rb, kt = f == 0 ? 0.0 : rt;
    off = kb * off + ib * p.bias_offset_sigma_m * n_off;
    rel = kb * rel + ib * p.bias_scale_sigma * n_rel;
    tx = kt * tx + it * tilt * n_tx;
    ty = kt * ty + it * tilt * n_ty;
    s[f] = {std::exp(p.frame_scale_sdlog * n_scale), off, rel, tx, ty};
  }
  return s;
}

std::vector<std::uint8_t> discontinuity_distance(const ExactDepth& e, const MeasuredNoiseParams& p, int cap,
                                                 std::vector<std::uint8_t>* edge_out) {
  const int w = e.width, h = e.height;
  const std::size_t n = std::size_t(w) * h;
  cap = std::clamp(cap, 0, 255);
  auto valid = [&](std::size_t i) { return e.depth_m[i] > 0 && e.depth_m[i] <= p.max_range_m; };
  std::vector<std::uint8_t> edge(n, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const std::size_t i = std::size_t(y) * w + x;
      const bool vi = valid(i);
      const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
      for (int k = 0; k < 4 && !edge[i]; ++k) {
        if (nx[k] < 0 || nx[k] >= w || ny[k] < 0 || ny[k] >= h) continue;
        const std::size_t j = std::size_t(ny[k]) * w + nx[k];
        const bool vj = valid(j);
        if (vi != vj) {
          edge[i] = 1;
        } else if (vi) {
          const double zi = e.depth_m[i], zj = e.depth_m[j];
          if (std::abs(zi - zj) > p.discontinuity_abs_m + p.discontinuity_rel * std::min(zi, zj)) edge[i] = 1;
        }
      }
    }
  // Two-pass chamfer transform with unit 8-neighbour steps: the exact Chebyshev distance.
  std::vector<int> dist(n);
  for (std::size_t i = 0; i < n; ++i) dist[i] = edge[i] ? 0 : cap;
  util::chebyshev_distance(dist, w, h);
  std::vector<std::uint8_t> out(n);
  for (std::size_t i = 0; i < n; ++i) out[i] = std::uint8_t(std::min(dist[i], cap));
  if (edge_out) *edge_out = std::move(edge);
  return out;
}

void apply_measured_noise(const MeasuredNoiseParams& p, const ExactDepth& exact, const NoiseCamera& cam,
                          const FrameNoiseState& st, double noise_scale, std::uint64_t seed, std::uint64_t frame,
                          image::ImageU16& depth_mm, image::ImageU8& confidence) {
  const int w = exact.width, h = exact.height;
  const std::size_t n = std::size_t(w) * std::size_t(h);
  if (w <= 0 || h <= 0 || exact.depth_m.size() != n || exact.cos_incidence.size() != n)
    throw Error(ErrorKind::internal, "apply_measured_noise: inconsistent frame buffers");
  if (!(cam.fx > 0) || !(cam.fy > 0)) throw Error(ErrorKind::internal, "apply_measured_noise: no intrinsics");
  auto valid = [&](std::size_t i) { return exact.depth_m[i] > 0 && exact.depth_m[i] <= p.max_range_m; };

  const std::vector<std::uint8_t> dist = discontinuity_distance(exact, p, 16);
  // Blur lengths are given at the iPhone's 256 px width; scale them with the resolution.
  const double res = double(w) / 256.0;
  const double rho = per_frame_rho(p.field_correlation_60hz, cam.rate_hz);
  const bool noisy = noise_scale > 0;
  std::vector<float> f_short, f_long, f_tail;
  if (noisy) {
    f_short = temporal_field(w, h, p.short_blur_px * res, rho, seed, kShortField, frame);
    f_long = temporal_field(w, h, p.long_blur_px * res, rho, seed, kLongField, frame);
    f_tail = temporal_field(w, h, p.long_blur_px * res, rho, seed, kTailField, frame);
  }
  const std::vector<float> f_conf = blurred_field(w, h, p.confidence_blur_px * res, seed, kConfField, frame);
  const double a_short = std::sqrt(std::clamp(p.short_variance_share, 0.0, 1.0));
  const double a_long = std::sqrt(1 - a_short * a_short);
  const double tail_threshold = inverse_phi(1 - std::clamp(p.tail_area_share, 0.0, 1.0));
  const double fly_scale = std::min(1.0, std::max(0.0, noise_scale));
  const double cos_grazing = std::cos(p.grazing_deg * kPi / 180);

  depth_mm.width = confidence.width = w;
  depth_mm.height = confidence.height = h;
  depth_mm.pixels.assign(n, 0);
  confidence.pixels.assign(n, confidence_low);
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y < rows.end(); ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = std::size_t(y) * w + x;
        const int d = dist[i];
        const bool vi = valid(i);
        if (!vi && d > 2) continue;
        SplitMix64 rng = SplitMix64::keyed(seed, kPixelStream, frame, i);
        const double u_fly = rng.uniform(), u_over = rng.uniform(), u_conf2 = rng.uniform();

        // The two surfaces around a discontinuity: nearest and farthest exact depth within 3 px.
        auto surfaces = [&](double& z_near, double& z_far) {
          z_near = std::numeric_limits<double>::infinity();
          z_far = 0;
          bool hole = false;
          for (int dy = -3; dy <= 3; ++dy)
            for (int dx = -3; dx <= 3; ++dx) {
              const int xx = x + dx, yy = y + dy;
              if (xx < 0 || xx >= w || yy < 0 || yy >= h) continue;
              const std::size_t j = std::size_t(yy) * w + xx;
              if (!valid(j)) {
                hole = true;
                continue;
              }
              z_near = std::min(z_near, exact.depth_m[j]);
              z_far = std::max(z_far, exact.depth_m[j]);
            }
          if (hole) z_far = std::max(z_far, p.background_depth_m);
          return std::isfinite(z_near) && z_far > z_near + p.discontinuity_abs_m + p.discontinuity_rel * z_near;
        };

        double z = 0;
        std::uint8_t level = confidence_low;
        bool flying = false;
        if (d <= 2 && u_fly < fly_scale * p.flying_probability[d]) {
          double zn, zf;
          if (surfaces(zn, zf)) {
            z = zn + beta_symmetric(rng, p.flying_beta) * (zf - zn);
            level = u_conf2 < p.flying_confidence_low
                        ? confidence_low
                        : (u_conf2 < p.flying_confidence_low + p.flying_confidence_medium ? confidence_medium
                                                                                          : confidence_high);
            flying = true;
          }
        }
        if (!flying) {
          if (!vi) continue;  // background beside an edge that did not fly: still no depth
          z = exact.depth_m[i];
          const ConfidenceP cp = confidence_probabilities(p, z, exact.cos_incidence[i], d);
          const double u = phi(f_conf[i]);
          level = u < cp.high ? confidence_high : (u < cp.high + cp.medium ? confidence_medium : confidence_low);
          double zn, zf;
          if (d <= 2 && u_over < fly_scale * p.overshoot_probability && surfaces(zn, zf)) {
            z = zn - (p.overshoot_min_m + (p.overshoot_max_m - p.overshoot_min_m) * rng.uniform());
          } else if (noisy) {
            double f = a_short * f_short[i] + a_long * f_long[i];
            if (level == confidence_high) f *= f_tail[i] > tail_threshold ? p.tail_scale : p.core_scale;
            z += noise_scale * measured_sigma_m(p, Confidence(level), z) * st.scale * f;
          }
          // Dropout (measured: none).
          if (d <= 1 && p.dropout_edge_probability > 0 && rng.uniform() < p.dropout_edge_probability) continue;
          if (p.dropout_grazing_probability > 0 && exact.cos_incidence[i] < cos_grazing &&
              rng.uniform() < p.dropout_grazing_probability)
            continue;
        }
        // Per-frame bias: offset, scale and a tilt of the depth map about the camera centre.
        if (noisy) {
          const double rx = (x - cam.cx) / cam.fx, ry = (y - cam.cy) / cam.fy;
          const double tilt = st.tilt_y_rad * rx - st.tilt_x_rad * ry;
          z = z * (1 + noise_scale * st.rel_scale) * (1 + noise_scale * tilt) + noise_scale * st.offset_m;
        }
        if (!(z > 0) || z > p.max_range_m) continue;
        const long mm = stored_depth_mm(z, p.float16_storage);
        if (mm < 1 || mm > 65535) continue;
        depth_mm.pixels[i] = std::uint16_t(mm);
        confidence.pixels[i] = level;
      }
  });
}

}  // namespace scanforge::sim
