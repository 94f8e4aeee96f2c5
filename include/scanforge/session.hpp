#pragma once
/// \file session.hpp
/// The guided scan session (white paper, "scanning flow"): a person aims at an object, a box
/// is fitted around it on its support plane, confirming the box allocates the volume, frames
/// are integrated at 10 Hz while the angular coverage around the box is tracked, and "finish"
/// is allowed once every sector is covered and enough frames are integrated. The phases are
///   idle -> placing_box -> scanning -> processing(progress) -> complete(path) | failed(message)
/// A live capture app drives a ScanSession frame by frame from its capture thread while its
/// user interface reads the state from another; `scanforge scan` replays a recorded capture
/// through the same object. docs/SESSION.md explains the phases, the defaults and why.
///
/// Frames: the box frame ("box") has its origin at the centre of the box's bottom face, which
/// lies on the support plane, +Z up (the plane normal, away from the table) and X, Y horizontal.
/// The box occupies [-size_m.x/2, size_m.x/2] x [-size_m.y/2, size_m.y/2] x [0, size_m.z].
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "scanforge/capture.hpp"
#include "scanforge/device.hpp"
#include "scanforge/extract.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/geometry.hpp"
#include "scanforge/integrate.hpp"
#include "scanforge/limits.hpp"
#include "scanforge/pipeline.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {

// ---------------------------------------------------------------------------------------------
// The box

/// An oriented box standing on a support plane (see the frame convention above).
struct ScanBox {
  Rigid3d T_world_box;   ///< box frame -> capture world (metres)
  Vec3d size_m;          ///< full extents along the box's x, y, z (metres, all > 0)
};

/// World-axis-aligned bounds of the box's eight corners (metres, world frame).
Box3d world_bounds(const ScanBox& box);

/// The ScanBox equal to an axis-aligned world box (`--box`): its +Z is the world axis (either
/// sign) nearest to `up_world`, its bottom face is the box face on the down side. Throws
/// Error(invalid_input) for an empty box.
ScanBox scan_box_from_world_aabb(const Box3d& box_world, const Vec3d& up_world);

/// True when world point `p_world` lies inside the box (faces included, `tolerance_m` slack).
bool contains(const ScanBox& box, const Vec3d& p_world, double tolerance_m = 0);

/// The support plane: points p with dot(normal_world, p) = offset_m.
struct SupportPlane {
  Vec3d normal_world{0, 1, 0};  ///< unit, pointing up (away from the table, towards the cameras)
  double offset_m = 0;
  std::size_t inliers = 0;      ///< sampled points within the inlier distance
  double rms_m = 0;             ///< RMS distance of those inliers to the refined plane
};

/// Box fitting from a few frames (the desktop counterpart of the paper's fit from ARKit's live
/// mesh): points the other frames agree with (multi-view consistency), a RANSAC support plane
/// near "up", points above it clustered, the cluster nearest the image-centre ray taken as the
/// object, a box aligned with the plane around it (docs/SESSION.md).
struct BoxFitOptions {
  int sample_stride_px = 2;          ///< back-project every Nth pixel in x and y
  /// Low-confidence pixels are never fitted from (71 % of ARKit's flying pixels are low, and
  /// low depth is off by tens of centimetres: docs/NOISE_MODEL.md). Medium pixels are, by
  /// default: they hold the grazing sides and tops of an object, and the consistency test
  /// below removes their outliers. true: high only (medium too in a frame where fewer than
  /// `min_high_fraction` of the confident pixels are high).
  bool high_confidence_only = false;
  double min_high_fraction = 0.3;
  /// Multi-view consistency: a point is kept only when the other fit frames see a surface at
  /// its depth (within tolerance_m + tolerance_rel * depth) at least as often as they see
  /// through it. This removes flying pixels and the heavy-tailed depth errors of LiDAR (a
  /// fifth of a frame can be off by 14 sigma), which are independent from frame to frame
  /// while the object is not. Off, or with a single frame, every point is kept.
  bool multi_view_consistency = true;
  double consistency_tolerance_m = 0.004;
  double consistency_tolerance_rel = 0.005;
  double min_depth_m = 0.1;          ///< depths outside [min, max] are ignored (object scans are close)
  double max_depth_m = 2.0;
  int ransac_iterations = 300;       ///< per plane searched
  std::uint64_t seed = 1;            ///< RANSAC is deterministic for a seed
  double plane_inlier_m = 0.01;      ///< RANSAC / refinement inlier distance
  double max_tilt_deg = 10;          ///< the support plane's normal is within this of gravity
  double max_tilt_estimated_deg = 30; ///< ... of the cameras' mean image-up when gravity is unknown
  double min_plane_fraction = 0.05;  ///< a plane needs this fraction of the sampled points
  double min_height_m = 0.008;       ///< object points lie at least this far above the plane
  double max_height_m = 1.0;         ///< ... and at most this far
  double cluster_cell_m = 0.01;      ///< grid cell of the connected-component clustering (at least)
  std::size_t min_object_points = 100;
  double min_object_size_m = 0.02;   ///< a smaller cluster is noise or a bump, not an object
  double max_object_size_m = 1.0;    ///< a larger cluster is not an object to scan (a wall, a sofa)
  double max_center_distance_m = 0.15;  ///< the object must come this close to the centre ray
  double margin_m = 0.02;            ///< added on the four sides and the top (not below: the base
  double margin_fraction = 0;        ///< stays on the plane); margin = max(margin_m, fraction * largest extent)
  /// Yaw from the object's footprint (minimum-area rectangle); false: the box faces the camera.
  bool align_to_object = true;
  /// When the fit frames see the object from less than half way around, its back is hidden:
  /// extend the box (facing the camera) back to the first table points visible behind the
  /// object, which the object cannot cover; twice the seen extent where no table is seen.
  bool complete_hidden_side = true;
};

/// A fitted box and how it was found.
struct BoxFit {
  ScanBox box;                 ///< with the margin; bottom face on the plane
  ScanBox object_box;          ///< tight around the object's seen points (no margin, no hidden back)
  SupportPlane plane;
  Vec3d up_world;              ///< gravity "up" used (given, or estimated from the cameras)
  bool gravity_known = false;  ///< up came from the capture (ARKit world), not an estimate
  std::size_t points = 0;          ///< sampled points used
  std::size_t object_points = 0;   ///< of which in the object's cluster
  std::size_t points_inconsistent = 0;  ///< sampled points dropped by the multi-view consistency test
  int frames_used = 0;
  bool hidden_side_completed = false;  ///< the box was extended behind the object (see above)
  double view_span_deg = 0;            ///< spread of the fit cameras' bearings around the object
};

/// Fits a box from `frames` (any number, usually the first few of a scan). `world_up` is the
/// capture's gravity when known (CaptureInfo::world_up). Throws Error(invalid_input) with
/// "no support plane found in the first N frames: point the camera at the object on its table"
/// or "no object found standing on the plane near the image centre: ..." (plus what was seen).
BoxFit fit_box(std::span<const Frame> frames, const std::optional<Vec3d>& world_up,
               const BoxFitOptions& options = {});

// ---------------------------------------------------------------------------------------------
// Coverage and the finish gate

struct CoverageOptions {
  /// Sectors around the box's vertical axis (30 degrees each by default; see docs/SESSION.md).
  int sectors = 12;
  /// Elevation band edges in degrees (camera elevation over the box centre): bands
  /// (-90, 20), [20, 50), [50, 90].
  std::vector<double> band_edges_deg{20.0, 50.0};
  /// A frame counts only when the box points it sees (valid depth inside the box, above the
  /// base) cover at least this fraction of the projected area of the object's seen extent
  /// (BoxFit::object_box) for a fitted box, of the box itself for a given one.
  double min_seen_fraction = 0.1;
  int sample_stride_px = 4;  ///< pixel stride of that measurement
};

/// Coverage so far. Sector k (1-based) is centred on bearing
/// origin + (k - 1) * 360 / sectors degrees, the bearing being measured about the box's +Z
/// from its +X axis (counter-clockwise seen from above); sector 1 is centred on the first
/// frame that counted.
struct Coverage {
  int sectors = 12;
  std::vector<int> sector_frames;       ///< frames counted per sector (index 0 = sector 1)
  std::vector<double> band_edges_deg;
  std::vector<int> band_frames;         ///< frames counted per elevation band (lowest first)
  std::optional<double> origin_deg;     ///< bearing of sector 1's centre; empty until a frame counted
  /// Missing sectors (fewer than `min_frames_per_sector` frames), 1-based, ascending.
  std::vector<int> missing_sectors(int min_frames_per_sector = 1) const;
  int bands_seen() const;
};

/// Sector (0-based) of a bearing: floor(wrap(bearing - origin + half a sector) / sector width),
/// wrap into [0, 2 pi). Radians in, well-defined for any finite angles.
int sector_of_bearing(double bearing_rad, double origin_rad, int sectors);
/// Elevation band (0-based) of an elevation in degrees for ascending `edges_deg`.
int band_of_elevation(double elevation_deg, const std::vector<double>& edges_deg);
/// "7", "7-9", "2, 5-7, 11-12": runs of consecutive 1-based sectors (input ascending).
std::string format_sector_runs(const std::vector<int>& sectors_one_based);
/// Human name of a band: "below 20 deg", "20-50 deg", "above 50 deg".
std::string band_name(int band, const std::vector<double>& edges_deg);

struct GateOptions {
  int min_frames = 60;             ///< integrated (counted) frames required
  int min_frames_per_sector = 1;   ///< a sector is covered with this many frames
  int min_bands = 1;               ///< elevation bands that must be seen (1 = any height)
};

struct GateStatus {
  bool open = false;
  std::vector<int> missing_sectors;  ///< 1-based
  int frames = 0, frames_needed = 60;
  int bands_seen = 0, bands_needed = 1;
  /// Empty when open, else exactly what is missing, e.g.
  /// "sectors 7-9 of 12 not yet seen; 41 of 60 frames".
  std::string message;
  /// Advice that does not close the gate, e.g. "seen from one height only (20-50 deg)".
  std::string note;
};

GateStatus evaluate_gate(const Coverage& coverage, int frames_counted, const GateOptions& options);

// ---------------------------------------------------------------------------------------------
// The state machine

enum class ScanPhase { idle, placing_box, scanning, processing, complete, failed };
const char* to_string(ScanPhase phase);

/// The session's observable state: a phase and its payload. A user interface can be a pure
/// function of this (plus coverage() while scanning).
struct ScanState {
  ScanPhase phase = ScanPhase::idle;
  double progress = 0;              ///< processing: 0 to 1 (1 also in complete)
  std::filesystem::path output;     ///< complete: the mesh written
  /// failed: why; placing_box: why there is no box yet (empty once one is proposed);
  /// idle after cancel(): "cancelled".
  std::string message;
  /// placing_box: the proposed box (if any); scanning and after: the confirmed box.
  std::optional<ScanBox> box;
};

/// One state change (a phase transition or a payload change within a phase).
struct SessionEvent {
  std::uint64_t sequence = 0;   ///< 0, 1, 2, ... per session
  double time_s = 0;            ///< seconds since the session was created (steady clock)
  ScanPhase from = ScanPhase::idle;
  ScanState state;              ///< the state after the change
};
/// One line of JSON (no newline): {"seq":..,"t":..,"from":..,"phase":..,...payload}.
std::string to_json(const SessionEvent& event);

/// What add_frame did with a frame.
enum class FrameOutcome {
  ignored,            ///< not placing_box or scanning: nothing to do with it
  thinned,            ///< arrived sooner than the cadence allows (dropped, counted)
  fit,                ///< placing_box: used to fit the box
  integrated,         ///< scanning: fused and counted for coverage
  too_little_of_box,  ///< scanning: saw too little of the box; not fused, not counted
};
const char* to_string(FrameOutcome outcome);

struct FrameResult {
  FrameOutcome outcome = FrameOutcome::ignored;
  double seen_fraction = 0;       ///< scanning: box points seen / projected box area
  int sector = -1, band = -1;     ///< scanning, counted frames: 0-based sector and band
  std::size_t voxels_updated = 0;
};

struct SessionStats {
  std::size_t frames_received = 0;    ///< add_frame calls
  std::size_t frames_ignored = 0;     ///< outside placing_box / scanning
  std::size_t frames_thinned = 0;     ///< dropped by the cadence
  std::size_t frames_fit = 0;         ///< used for box fitting
  std::size_t frames_integrated = 0;  ///< fused and counted
  std::size_t frames_too_little_of_box = 0;
  std::size_t frames_rejected = 0;    ///< invalid frames (add_frame threw)
  /// With SessionOptions::refine_poses: integrated frames whose pose the alignment corrected
  /// (the others were fused with the capture's pose and the running correction), and the
  /// translation between each integrated frame's fused pose and the capture's (metres).
  std::size_t frames_pose_refined = 0;
  double mean_pose_correction_m = 0, max_pose_correction_m = 0;
};

struct SessionOptions {
  double voxel_size_m = 0.002;
  double truncation_m = 0;            ///< 0 = 4 voxels
  IntegrationParams integration;      ///< truncation_m is overwritten from above
  ExtractParams extraction;           ///< support_face is set to 4 (-z, the base on the plane);
                                      ///< vertex_evidence colours the written mesh (.ply, .obj)
  Device device = Device::auto_select;
  Limits limits = default_limits();   ///< max_volume_bytes bounds the box's volume
  /// Gravity up in world coordinates (CaptureInfo::world_up); empty = estimate it.
  std::optional<Vec3d> world_up;
  BoxFitOptions box_fit;
  int fit_frames = 5;                 ///< accepted frames the box is fitted from (sliding window)
  /// The volume starts this far above the support plane, so that the table surface itself
  /// (noisy, at tsdf ~ 0) stays out of it and the object's cut is a clean flat base.
  double base_clearance_m = 0.004;
  double min_interval_s = 0.1;        ///< integration cadence: 10 Hz (the paper's)
  double cadence_tolerance_s = 0.005; ///< timestamp jitter accepted below min_interval_s
  CoverageOptions coverage;
  GateOptions gate;
  bool world_frame = false;           ///< write the mesh in world metres, not printer mm
  /// Frame-to-model alignment while scanning: each frame's pose (the capture's, corrected by
  /// the last alignment, since ARKit drifts smoothly) is aligned to the volume fused so far
  /// before the frame is fused (the first pass of `reconstruct --refine-poses`; a live session
  /// has no second pass). Costs a Gauss-Newton solve per frame, and on a GPU backend a copy of
  /// the volume to the host per frame. fused_poses() gives the poses used.
  bool refine_poses = false;
  /// When set, finish() colours the mesh with it before writing (positions in the box frame,
  /// T_world_box given; the output must be .ply or .obj). `scanforge scan --color` passes
  /// color_mesh_from_capture over the capture being replayed; a live app, its own images. With
  /// refine_poses the images must be registered with ScanSession::fused_poses() (readable from
  /// inside this function), not the capture's poses.
  FinishOptions::ColorFn color;
};

/// A guided scan. Thread-safe: one thread may feed frames while others read the state and
/// call confirm_box / finish / cancel. Mutating calls are serialised; add_frame integrates
/// synchronously (no queue: at most one frame is ever held), and returns at once while the
/// session is processing. Readers (state, coverage, gate, stats, events) take a short lock on
/// a published snapshot and never wait for an integration.
///
/// Illegal calls throw Error(invalid_state) and change nothing. Legal transitions:
///   start        idle -> placing_box
///   add_frame    placing_box -> placing_box (the proposal changed)
///   confirm_box  placing_box -> scanning (allocates the volume)
///   finish       scanning -> processing -> complete | failed
///   cancel       placing_box | scanning -> idle (message "cancelled")
///   abort        placing_box | scanning -> failed (the caller's message)
///   reset        complete | failed -> idle
class ScanSession {
 public:
  /// Called for every SessionEvent, in order, on the thread that caused it. It may read the
  /// session (state(), coverage(), ...) but must not call its mutating methods (they throw
  /// Error(invalid_state)); it must not throw.
  using EventFn = std::function<void(const SessionEvent&)>;

  explicit ScanSession(const SessionOptions& options = {}, EventFn on_event = {});
  ~ScanSession();
  ScanSession(const ScanSession&) = delete;
  ScanSession& operator=(const ScanSession&) = delete;

  void start();
  /// Feeds one frame (any thread, but one at a time is the intended use). Frames are thinned
  /// to the cadence by timestamp (wall clock when timestamp_s is NaN); in placing_box an
  /// accepted frame refits the box over the last fit_frames frames; in scanning it is re-posed
  /// into the box frame, checked for how much of the box it sees, fused and counted. Throws
  /// Error(invalid_input) naming the frame for a malformed frame (counted as rejected).
  FrameResult add_frame(const Frame& frame);
  /// Confirms the proposed box (invalid_state if there is none yet: the message says why).
  void confirm_box();
  /// Confirms the caller's box instead (an override or an adjusted proposal).
  void confirm_box(const ScanBox& box);
  /// Runs processing (extraction, verification, atomic write of `output`) on the calling thread
  /// and returns the path written. Throws Error(invalid_state) with the gate's message, leaving
  /// the session scanning, when the gate is closed and `force` is false. A processing failure
  /// moves to failed(message) and is rethrown.
  std::filesystem::path finish(const std::filesystem::path& output, bool force = false);
  void cancel();
  void abort(const std::string& message);
  void reset();

  ScanState state() const;
  Coverage coverage() const;
  GateStatus gate() const;
  SessionStats stats() const;
  std::vector<SessionEvent> events() const;   ///< every event so far (the phase timeline)
  std::optional<BoxFit> box_fit() const;      ///< details of the current proposal
  std::optional<VolumeGeometry> volume_geometry() const;  ///< box frame; after confirm_box
  std::optional<FinishReport> finish_report() const;      ///< after complete
  /// With SessionOptions::refine_poses: the world pose (T_world_camera) each integrated frame
  /// was fused with, by Frame::index; empty otherwise (every frame used the capture's pose).
  std::map<std::size_t, Rigid3d> fused_poses() const;
  /// After processing: the object as reconstructed, a box with the confirmed box's axes and
  /// bottom face, tight around the mesh (the fitted box can only bound the object's hidden back).
  std::optional<ScanBox> measured_object() const;
  const SessionOptions& options() const;
  /// The whole session as JSON: box, coverage per sector and band, frames, gate, phase
  /// timeline, volume and mesh.
  std::string report_json() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace scanforge
