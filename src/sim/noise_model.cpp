// The plain sensor model of the simulator. Real ARKit depth is noisier far away (roughly
// quadratic in range, as for any triangulating or time-of-flight sensor with a fixed angular
// error), is least trustworthy where the surface is seen edge-on and along silhouettes (where
// the phone's depth network mixes foreground and background), and says so in its confidence
// map. This model reproduces those three effects with a handful of parameters; it does not
// model flying pixels, temporal smoothing or per-device bias.
#include "sim/noise_model.hpp"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "scanforge/error.hpp"
#include "sim/rng.hpp"

namespace scanforge::sim {
namespace {
constexpr std::uint64_t kNoiseStream = 0x6E6F697365ull;  // "noise"
constexpr double kPi = 3.14159265358979323846;
}  // namespace

double depth_sigma_m(const NoiseModelParams& params, double depth_m) {
  return params.sigma0_m + params.sigma_k_per_m * depth_m * depth_m;
}

void apply_noise_model(const NoiseModelParams& params, const ExactDepth& exact, double noise_scale,
                       std::uint64_t seed, std::uint64_t frame_index, image::ImageU16& depth_mm,
                       image::ImageU8& confidence) {
  const int w = exact.width, h = exact.height;
  const std::size_t n = std::size_t(w) * std::size_t(h);
  if (w <= 0 || h <= 0 || exact.depth_m.size() != n || exact.cos_incidence.size() != n)
    throw Error(ErrorKind::internal, "apply_noise_model: inconsistent frame buffers");
  auto valid = [&](std::size_t i) {
    double z = exact.depth_m[i];
    return z > 0 && z <= params.max_range_m;
  };

  // Pass 1: discontinuities (a 4-neighbour with no depth, or a step larger than the threshold).
  std::vector<std::uint8_t> edge(n, 0);
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y < rows.end(); ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = std::size_t(y) * w + x;
        if (!valid(i)) continue;
        const double z = exact.depth_m[i];
        const double thr = params.discontinuity_abs_m + params.discontinuity_rel * z;
        const int nx[4] = {x - 1, x + 1, x, x}, ny[4] = {y, y, y - 1, y + 1};
        for (int k = 0; k < 4; ++k) {
          if (nx[k] < 0 || nx[k] >= w || ny[k] < 0 || ny[k] >= h) continue;
          const std::size_t j = std::size_t(ny[k]) * w + nx[k];
          if (!valid(j) || std::abs(exact.depth_m[j] - z) > thr) {
            edge[i] = 1;
            break;
          }
        }
      }
  });

  // Pass 2: confidence, noise and millimetre quantisation.
  const double cos_medium = std::cos(params.medium_incidence_deg * kPi / 180);
  const double cos_low = std::cos(params.low_incidence_deg * kPi / 180);
  const int band = std::max(0, params.medium_band_px);
  depth_mm.width = confidence.width = w;
  depth_mm.height = confidence.height = h;
  depth_mm.pixels.assign(n, 0);
  confidence.pixels.assign(n, confidence_low);
  tbb::parallel_for(tbb::blocked_range<int>(0, h), [&](const tbb::blocked_range<int>& rows) {
    for (int y = rows.begin(); y < rows.end(); ++y)
      for (int x = 0; x < w; ++x) {
        const std::size_t i = std::size_t(y) * w + x;
        if (!valid(i)) continue;
        const double z = exact.depth_m[i];
        double z_noisy = z;
        if (noise_scale > 0) {
          SplitMix64 rng = SplitMix64::keyed(seed, kNoiseStream, frame_index, i);
          z_noisy = z + noise_scale * depth_sigma_m(params, z) * rng.normal();
        }
        if (!(z_noisy > 0 && z_noisy <= params.max_range_m)) continue;
        const long mm = std::lround(z_noisy * 1000.0);
        if (mm < 1 || mm > 65535) continue;
        depth_mm.pixels[i] = std::uint16_t(mm);

        std::uint8_t c = confidence_high;
        const double ci = exact.cos_incidence[i];
        if (edge[i] || ci < cos_low) {
          c = confidence_low;
        } else {
          if (ci < cos_medium) c = confidence_medium;
          for (int dy = -band; dy <= band && c == confidence_high; ++dy)
            for (int dx = -band; dx <= band; ++dx) {
              const int xx = x + dx, yy = y + dy;
              if (xx < 0 || xx >= w || yy < 0 || yy >= h) continue;
              if (edge[std::size_t(yy) * w + xx]) {
                c = confidence_medium;
                break;
              }
            }
        }
        confidence.pixels[i] = c;
      }
  });
}

}  // namespace scanforge::sim
