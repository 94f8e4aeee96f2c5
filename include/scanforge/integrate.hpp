#pragma once
/// \file integrate.hpp
/// TSDF integration (Curless & Levoy weighted running average, paper section 2.1):
///   tsdf <- (W tsdf + w clamp(sdf/mu, -1, 1)) / (W + w),  W <- min(W + w, W_max)
/// where sdf is the depth measured along the pixel's ray minus the voxel's depth, and w is
/// the observation weight (ARKit confidence low/medium/high). Voxels more than mu behind the
/// measured surface are not updated. Only the voxels of blocks near the frame's measured
/// surface are visited ("touch only what the frame sees").
#include <memory>
#include <string>

#include "scanforge/device.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {

struct IntegrationParams {
  double truncation_m = 0.008;   ///< mu; default 4 voxels of 2 mm
  float max_weight = 255.0f;     ///< weight cap W_max
  float weight_low = 0.2f;       ///< observation weight of a low-confidence pixel (0 = ignore)
  float weight_medium = 0.6f;    ///< ... medium confidence
  float weight_high = 1.0f;      ///< ... high confidence (and sources without confidence)
  double min_depth_m = 0.1;      ///< depths outside [min, max] are ignored
  double max_depth_m = 5.0;
  /// Free-space band in front of the truncation band, in units of mu: the blocks a pixel's ray
  /// crosses that far in front of the measured surface are visited too, so their voxels take
  /// +1 (seen empty). This is what out-votes flying pixels and depths that read short in the
  /// space around an object. 0: only the blocks of the truncation band.
  double front_trunc = 4.0;
  /// Occupied band behind the truncation band, in units of mu: voxels between mu and
  /// (1 + behind_trunc) mu behind the measured surface take -1 at behind_weight times the
  /// pixel's weight (the inside of a solid object, which otherwise only outlier depths ever
  /// reach). 0 or a zero weight: none (the plain TSDF).
  double behind_trunc = 4.0;
  float behind_weight = 0.2f;
  /// Limit on the weight the band gives (0 = none, the plain average): a band vote still moves
  /// the voxel's average but raises its weight at most to behind_max_weight, so that band votes
  /// alone never reach the outlier rejection's confidence (weight 3) however many frames vote
  /// (core::band_capped_weight, docs/ACCURACY.md "Error growing with the frame count").
  /// Voxels whose average says free space are left to the plain average unless
  /// behind_limit_free is set. The default, 2, is below that confidence at any frame count.
  float behind_max_weight = 2.0f;
  bool behind_limit_free = false;
  /// Frames that must see an 8^3 block entirely empty before it is carved as free space.
  int carve_min_frames = 3;
};

/// Per-frame processing before integration (src/refine). Outlier rejection is on by default
/// (docs/ACCURACY.md: measured iPhone depth has a heavy tail that a running average cannot
/// absorb); pose refinement and edge dropping are off. When pose refinement or outlier
/// rejection is on, the capture is fused twice: the first pass builds a model (aligning each
/// frame to the model built so far), the second re-fuses every frame into a fresh volume,
/// aligned to and checked against the first pass's model, which has seen every frame.
struct FrameRefineOptions {
  /// Frame-to-model alignment: each frame's pose is refined against the TSDF (point-to-plane
  /// on the signed distance field, as KinectFusion does with ICP) instead of trusting the
  /// capture's poses blindly.
  bool refine_poses = false;
  /// Drop depths that disagree with the model along their ray (the measured point lies behind
  /// the model's surface, or in space the model has seen empty) by more than `outlier_sigmas`
  /// robust standard deviations of the frame's residuals.
  bool reject_outliers = true;
  double outlier_sigmas = 3.0;
  /// Also judge each frame of the first pass against the model built so far (from the frames
  /// before it) and fuse only what it does not contradict. Off: measured less accurate, and
  /// slower (docs/ACCURACY.md, "Rejection in the first pass"); the default until 2026-12-20.
  bool reject_in_first_pass = false;
  /// Drop pixels within this many pixels of a depth discontinuity (0 = keep): flying pixels.
  int drop_edges_px = 0;
  bool enabled() const { return refine_poses || reject_outliers || drop_edges_px > 0; }
};

/// Integrates frames into a volume it owns. Created by make_integrator (one dispatch point).
class Integrator {
 public:
  virtual ~Integrator() = default;
  /// Fuses one frame and waits for it. Returns the number of voxels it updated.
  virtual std::size_t integrate(const Frame& frame) = 0;
  /// Queues one frame; a GPU backend returns before the work is done (the frame's buffers may be
  /// reused at once). The CPU backend simply integrates.
  virtual void integrate_async(const Frame& frame) { (void)integrate(frame); }
  /// Voxel updates over all frames so far (waits for queued work).
  virtual std::size_t total_updates() = 0;
  /// The volume as integrated so far (a GPU backend downloads it first).
  virtual const TsdfVolume& volume() = 0;
  virtual Device device() const = 0;
  virtual const IntegrationParams& params() const = 0;
};

std::unique_ptr<Integrator> make_integrator(const VolumeGeometry& geometry,
                                            const IntegrationParams& params,
                                            Device device = Device::auto_select);

}  // namespace scanforge
