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
