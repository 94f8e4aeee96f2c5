#pragma once
// The measured iPhone LiDAR sensor model (docs/NOISE_MODEL.md, "Parameters for the simulator"):
// the default of `scanforge simulate`. Every default below is a figure measured from the two
// real captures in ../shared/data/captures by tools/noise_study/measure.py; the section of
// NOISE_MODEL.md it comes from is named beside it. The plain model (noise_model.hpp) stays
// available as --noise-profile plain.
//
// Per frame, in this order (the document's order):
//   1. confidence from exact depth, incidence and distance to a depth discontinuity, drawn
//      through a smooth uniform field so that confidence regions are coherent;
//   2. per-pixel depth error sigma_c(z) * s_f * F(u, v): a per-confidence sigma(z), a per-frame
//      lognormal scale s_f, and a spatially correlated unit field F (a short and a long
//      correlation length) with heavy-tailed blobs, correlated from frame to frame;
//   3. a per-frame depth bias: offset, relative scale and a small tilt of the depth map, AR(1)
//      across frames;
//   5. flying pixels within 2 px of a discontinuity (depth between the two surfaces) and a few
//      overshooting ones;
//   6. dropout (measured: none; the range limit shows as low confidence instead), then float16
//      storage rounded to millimetres.
// (4, pose error, is applied to the trajectory: pose_noise.hpp.)
#include <cstdint>
#include <string>
#include <vector>

#include "image/image_io.hpp"
#include "sim/noise_model.hpp"

namespace scanforge::sim {

struct MeasuredNoiseParams {
  // Discontinuities: a 4-neighbour step over abs + rel * z, or a neighbour without depth.
  double discontinuity_abs_m = 0.02;
  double discontinuity_rel = 0.02;
  double max_range_m = 7.0;  ///< section 6: ARKit returns depth up to about 7 m

  // 1. Confidence. Edge table (distance d = 0, 1, 2 px) by range bin (< 2.5, 2.5-4, >= 4 m):
  //    P(high), P(medium); P(low) is the rest.
  double edge_high[3][3] = {{.07, .13, .00}, {.20, .15, .01}, {.38, .29, .06}};
  double edge_medium[3][3] = {{.30, .26, .07}, {.42, .38, .16}, {.34, .35, .21}};
  double interior_band_factor_3_5 = 0.6;   ///< P(high) multiplier at 3-5 px from an edge
  double interior_band_factor_6_10 = 0.7;  ///< ... at 6-10 px
  double confidence_blur_px = 5;           ///< smoothness of the confidence copula field (at 256 px)

  // 2. Per-pixel noise, sigma = a + b z^2 + c / z (metres), by confidence.
  double sigma_high_a = 0.0001, sigma_high_b = 0.00043, sigma_high_c = 0.00052;
  double sigma_medium_a = 0.0052, sigma_medium_b = 0.0046;
  double sigma_low_a = 0.038, sigma_low_b = 0.0098;
  double short_variance_share = 0.34;  ///< the rest of F's variance is the long-scale part
  double short_blur_px = 3;            ///< Gaussian blur of the short-scale part (at 256 px width)
  double long_blur_px = 40;            ///< ... of the long-scale part
  double tail_area_share = 0.20;       ///< heavy tail: blob-shaped regions covering this share
  double tail_scale = 14;              ///< F is multiplied by this inside them (high confidence)
  double core_scale = 0.87;            ///< ... and by this elsewhere
  double frame_scale_sdlog = 0.65;     ///< s_f: lognormal, median 1
  double field_correlation_60hz = 0.7; ///< F's correlation between consecutive 60 fps frames

  // 3. Per-frame bias z' = z (1 + eps_f)(1 + tilt) + delta_f, AR(1) at 60 fps.
  double bias_offset_sigma_m = 0.001;
  double bias_scale_sigma = 0.0015;
  double bias_correlation_60hz = 0.7;
  double tilt_sigma_deg = 0.5;         ///< per axis
  double tilt_correlation_60hz = 0.65;

  // 5. Flying pixels at Chebyshev distance d = 0, 1, 2 from a discontinuity.
  double flying_probability[3] = {0.5, 0.12, 0.05};
  double flying_beta = 0.7;            ///< position between the surfaces: Beta(a, a)
  double flying_confidence_low = 0.71, flying_confidence_medium = 0.23;  ///< high: the rest
  double overshoot_probability = 0.05; ///< d <= 2: depth pushed 1-3 cm in front of the nearer surface
  double overshoot_min_m = 0.01, overshoot_max_m = 0.03;
  /// Depth standing in for the background where the simulated scene has none (the room
  /// beyond the table that a real capture would see), for flying pixels against it.
  double background_depth_m = 3.0;

  // 6. Dropout (measured: 0 at every range, incidence and edge distance).
  double dropout_edge_probability = 0;     ///< invalidate a pixel at d <= 1
  double dropout_grazing_probability = 0;  ///< invalidate a pixel seen beyond grazing_deg
  double grazing_deg = 80;

  bool float16_storage = true;  ///< depth stored as float16, then rounded to mm (Stray)
};

/// Sets one parameter by name (the field names above, flying/dropout probabilities as
/// flying_probability_0..2, edge tables as edge_high_D_R / edge_medium_D_R). Returns false for
/// an unknown name.
bool set_measured_noise_parameter(MeasuredNoiseParams& params, const std::string& name, double value);
std::vector<std::string> measured_noise_parameter_list();

/// The per-frame part of the model (s_f and the bias), drawn for a whole capture at once
/// because the bias is correlated from frame to frame.
struct FrameNoiseState {
  double scale = 1;         ///< s_f
  double offset_m = 0;      ///< delta_f
  double rel_scale = 0;     ///< eps_f
  double tilt_x_rad = 0;    ///< depth-map tilt about the camera x axis
  double tilt_y_rad = 0;    ///< ... and y axis
};

/// States for frames 0..count-1 at `rate_hz`, deterministic for the seed.
std::vector<FrameNoiseState> frame_noise_states(const MeasuredNoiseParams& params, std::size_t count,
                                                double rate_hz, std::uint64_t seed);

/// sigma(z) of the per-pixel noise for a confidence level (before s_f and F).
double measured_sigma_m(const MeasuredNoiseParams& params, Confidence level, double depth_m);

/// Pixel-ray geometry for the tilt and the frame rate for the temporal correlation.
struct NoiseCamera {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  double rate_hz = 10;
};

/// Applies the measured model to one frame: depth in mm (0 = none) and confidence 0/1/2.
/// noise_scale multiplies every depth error (per pixel and per frame); the flying-pixel and
/// overshoot probabilities are multiplied by min(1, noise_scale), so 0 gives exact depth
/// (rounded as stored) with the model's confidence. Deterministic for (seed, frame_index) and
/// independent of the thread count.
void apply_measured_noise(const MeasuredNoiseParams& params, const ExactDepth& exact, const NoiseCamera& camera,
                          const FrameNoiseState& state, double noise_scale, std::uint64_t seed,
                          std::uint64_t frame_index, image::ImageU16& depth_mm, image::ImageU8& confidence);

/// Depth as the iPhone stores it: float16 (round to nearest even), then millimetres.
long stored_depth_mm(double depth_m, bool float16);

/// Chebyshev distance (px) of every pixel to the nearest discontinuity pixel, capped at `cap`:
/// the edge map of the measured model, exposed for tests. `edge` marks discontinuity pixels.
std::vector<std::uint8_t> discontinuity_distance(const ExactDepth& exact, const MeasuredNoiseParams& params,
                                                 int cap, std::vector<std::uint8_t>* edge = nullptr);

}  // namespace scanforge::sim
