#pragma once
// Frame-to-model processing: what a frame's depth and pose look like against the TSDF model
// fused so far (or fused by a previous pass).
//   * TsdfSampler: trilinear signed distance, its gradient and the observation weight at any
//     world point.
//   * refine_pose: aligns a frame to the model by Gauss-Newton on the point-to-surface
//     distance read straight from the TSDF (the "SDF tracking" form of KinectFusion's
//     frame-to-model ICP: no raycast, no correspondences to search).
//   * reject_outliers: marks depths that disagree with the model along their ray.
//   * drop_depth_edges: removes pixels next to depth discontinuities (flying pixels).
//   * fuse_capture: the whole two-pass fusion the pipeline calls when any of these is on.
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <vector>

#include "scanforge/capture.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/volume.hpp"

namespace scanforge::refine {

struct Sample {
  bool valid = false;   ///< all 8 voxels inside the volume and observed with at least min_weight
  float tsdf = 1;       ///< normalised, [-1, 1]
  float weight = 0;     ///< smallest of the 8 weights
};

class TsdfSampler {
 public:
  /// `cell_bits`: also build the per-cell bits confident_at() answers from (one pass over the
  /// volume); without them confident_at() is at().
  TsdfSampler(const TsdfVolume& volume, double truncation_m, float min_weight, bool cell_bits = true);
  Sample at(Vec3d p_world) const;
  /// As at(), plus the gradient of tsdf * mu (metres per metre; about a unit normal near the
  /// surface), from the trilinear interpolant of the cell.
  Sample at(Vec3d p_world, Vec3d& gradient) const;
  double truncation() const { return mu_; }
  double voxel() const { return vs_; }
  /// Ray parameters [t0, t1] (t along `dir`) where o + t dir lies inside the voxel-centre box;
  /// false when the ray misses it.
  bool clip_ray(Vec3d o, Vec3d dir, double& t0, double& t1) const;
  /// True when p lies inside the voxel-centre box shrunk by `margin` on every side.
  bool inside(Vec3d p, double margin) const;
  float min_weight() const { return min_w_; }
  bool has_cell_bits() const { return !cell_ok_.empty(); }
  /// at(p) without the gradient where the cell's eight voxels all have at least min_weight();
  /// elsewhere an invalid sample of weight 0, answered from a bit per cell (built once by the
  /// constructor) without reading the voxels. What a ray march asks most often: most of its
  /// samples fall where the model has too little evidence.
  Sample confident_at(Vec3d p) const;
  /// With the cell bits: when no sample in the 8^3 block of cells holding o + t dir can be
  /// confident with tsdf <= 0 (no voxel of the block and its +1 layer is both confident and not
  /// positive), the parameter at which the ray leaves that block, so that a march looking for
  /// the first confident crossing may jump there; otherwise (and without the cell bits) t.
  double uncrossable_exit(Vec3d o, Vec3d dir, double t) const;
  /// Asks the cache for the voxels a sample at p will read and, with `cell_bits`, for its
  /// cell bit (a hint: no effect on any answer).
  void prefetch(Vec3d p, bool cell_bits) const;

 private:
  const TsdfVolume& vol_;
  double mu_, vs_, inv_vs_;
  float min_w_;
  Vec3d origin_;
  int nx_, ny_, nz_;
  /// Bit x + nx (y + ny z): every voxel of the cell (x..x+1, y..y+1, z..z+1) has a weight not
  /// below min_w_ (a NaN weight counts as enough, as in at()'s minimum).
  std::vector<std::uint64_t> cell_ok_;
  /// Per 8^3 block of cells (x fastest, bnx_ x bny_ x bnz_): 1 when a voxel of its cells is
  /// confident (as in cell_ok_) with tsdf <= 0, so that a sample there may end a march.
  std::vector<std::uint8_t> block_cross_;
  int bnx_ = 0, bny_ = 0, bnz_ = 0;
  template <bool kGradient, bool kCheckBits>
  Sample sample(Vec3d p, Vec3d* gradient) const;
};

struct PoseRefineParams {
  int max_iterations = 12;
  int pixel_stride = 2;         ///< use every n-th pixel in each direction
  float min_weight = 3.0f;      ///< model voxels observed less than this are ignored
  double max_abs_tsdf = 0.8;    ///< only points this close to the surface (in units of mu)
  double huber_m = 0.002;       ///< Huber threshold on the point-to-surface distance
  std::size_t min_points = 200; ///< fewer usable points: keep the input pose
  double max_step_m = 0.02;     ///< a larger correction than this is refused (a bad solve)
};

struct PoseRefineResult {
  Rigid3d T_world_camera;
  bool refined = false;          ///< false: too few usable points, the input pose is returned
  int iterations = 0;
  std::size_t points = 0;        ///< points used in the last iteration
  double rms_m = 0;              ///< rms point-to-surface distance after alignment (inliers)
};

/// Aligns `frame` (its depth, at the pose `T_init`) to the model. Rotations are taken about
/// `pivot` (e.g. the volume centre), which keeps the 6x6 system well conditioned.
PoseRefineResult refine_pose(const TsdfSampler& model, const Frame& frame, const Rigid3d& T_init, Vec3d pivot,
                             const IntegrationParams& ip, const PoseRefineParams& params = {});

struct OutlierParams {
  double sigmas = 3.0;         ///< threshold in robust standard deviations of the residuals
  double min_threshold_m = 0;  ///< 0 = one voxel
  float min_weight = 3.0f;     ///< model evidence needed to judge a pixel
};

struct OutlierStats {
  std::size_t judged = 0;      ///< pixels whose ray met confident model data
  std::size_t rejected = 0;
  double offset_m = 0;         ///< median residual (measured minus model depth)
  double threshold_m = 0;
  std::size_t samples = 0;     ///< model samples the rays' marches took
};

/// Sets to 0 the depth of every pixel of `frame` that the model contradicts: its measured
/// point lies more than the threshold behind the first confident surface along its ray, or in
/// front of it in space the model has confidently seen empty. Pixels where the model knows
/// nothing are kept.
/// `carve_depth`, when given, receives the frame's depth with each rejected see-through
/// measurement replaced by the model's depth along its ray: what the frame says about empty
/// space once its outliers are explained.
OutlierStats reject_outliers(const TsdfSampler& model, Frame& frame, const IntegrationParams& ip,
                             const OutlierParams& params = {}, std::vector<float>* carve_depth = nullptr);

/// Sets to 0 the depth of pixels within `radius_px` (Chebyshev) of a depth discontinuity: a
/// 4-neighbour without depth or with a step larger than 2 cm + 2 % of the depth. Returns the
/// number of pixels dropped.
std::size_t drop_depth_edges(Frame& frame, int radius_px);

struct FusionStats {
  std::size_t frames_read = 0, frames_integrated = 0, frames_seeing_nothing = 0;
  std::size_t poses_refined = 0;
  double mean_correction_m = 0, max_correction_m = 0;  ///< final pose vs capture pose (translation)
  double mean_correction_deg = 0;
  double rejected_share = 0;        ///< of the depths in the volume, second pass
  std::size_t edge_pixels_dropped = 0;
  int passes = 1;
  /// With refine_poses: the pose each frame was fused with in the final pass, by Frame::index
  /// (what the colour pass must use, not the capture's poses).
  std::map<std::size_t, Rigid3d> fused_poses;
};

using IntegratorFactory = std::function<std::unique_ptr<Integrator>()>;
using FrameCallback = std::function<void(const Frame&)>;
using PassProgress = std::function<void(int pass, int passes, double fraction)>;

/// Fuses every frame of `source` with the processing `options` asks for and returns the
/// integrator holding the final volume. `on_frame` sees each frame once (first pass) with the
/// capture's pose, `progress` the fraction done.
std::unique_ptr<Integrator> fuse_capture(CaptureSource& source, const FrameRefineOptions& options,
                                         const IntegrationParams& ip, const IntegratorFactory& make_integrator,
                                         const FrameCallback& on_frame, const PassProgress& progress,
                                         FusionStats* stats);

}  // namespace scanforge::refine
