#pragma once
// The simulator's sensor model: turns exact rendered depth into what an iPhone LiDAR depth
// map looks like (range-dependent noise, millimetre quantisation, ARKit-style confidence).
// Deliberately plain and isolated here so a model measured from real captures can replace it.
#include <cstdint>
#include <vector>

#include "image/image_io.hpp"

namespace scanforge::sim {

/// Parameters of the plain range-dependent model.
struct NoiseModelParams {
  double sigma0_m = 0.001;            ///< depth noise standard deviation at zero range (m)
  double sigma_k_per_m = 0.002;       ///< growth: sigma(z) = sigma0 + k * z^2 (k in m per m^2)
  double max_range_m = 5.0;           ///< depths beyond this are invalid (0), as on the iPhone
  double medium_incidence_deg = 60;   ///< angle(ray, normal) above this: confidence 1 (medium)
  double low_incidence_deg = 75;      ///< above this: confidence 0 (low)
  double discontinuity_abs_m = 0.02;  ///< a 4-neighbour step over abs + rel * z (or a neighbour
  double discontinuity_rel = 0.02;    ///< with no depth) makes the pixel a discontinuity: low
  int medium_band_px = 2;             ///< pixels within this (Chebyshev) of one are medium
};

/// ARKit confidence levels as Stray Scanner stores them.
enum Confidence : std::uint8_t { confidence_low = 0, confidence_medium = 1, confidence_high = 2 };

/// Standard deviation of the depth noise at depth `depth_m` (metres), before noise_scale.
double depth_sigma_m(const NoiseModelParams& params, double depth_m);

/// Exact rendering of one frame: camera z depth (metres, 0 = no surface) and the cosine of
/// the angle between the viewing ray and the surface normal, row-major width x height.
struct ExactDepth {
  int width = 0, height = 0;
  std::vector<double> depth_m;
  std::vector<float> cos_incidence;
  std::vector<std::uint32_t> triangle;  ///< scene triangle hit per pixel (kNoTriangle: none); may be empty
};
constexpr std::uint32_t kNoTriangle = 0xFFFFFFFFu;

/// Applies the model to one frame: depth in millimetres (0 = invalid) and confidence 0/1/2.
/// Noise is drawn per pixel from a stream keyed by (seed, frame_index, pixel), so the result
/// is identical for any thread count. noise_scale 0 gives exact depth (still rounded to mm).
void apply_noise_model(const NoiseModelParams& params, const ExactDepth& exact, double noise_scale,
                       std::uint64_t seed, std::uint64_t frame_index, image::ImageU16& depth_mm,
                       image::ImageU8& confidence);

}  // namespace scanforge::sim
