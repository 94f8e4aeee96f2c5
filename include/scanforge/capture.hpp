#pragma once
/// \file capture.hpp
/// Capture readers: a folder exported by a capture app, read frame by frame.
/// Supported layouts (auto-detected from the folder's contents); the colour images each one
/// keeps (optional) are given in brackets:
///   "stray"     Stray Scanner (depth/*.png mm, confidence/*.png, odometry.csv, camera_matrix.csv)
///               [rgb/NNNNNN.jpg|png or color/..., frames extracted from the app's rgb.mp4]
///   "record3d"  Record3D EXR+JPG export (depth/N.exr metres, metadata.json) [rgb/N.jpg]
///   "7scenes"   7-Scenes / 3DMatch frame folders (frame-NNNNNN.depth.png, .pose.txt,
///               camera-intrinsics.txt), frames directly in the folder or in seq-*/ subfolders
///               [frame-NNNNNN.color.jpg|png]
///   "redwood"   Redwood / Open3D RGB-D folders (depth/*.png mm, trajectory.log, optional
///               camera JSON with "intrinsic_matrix"; PrimeSense defaults otherwise) [color/]
///   "polycam"   Polycam raw data (keyframes/depth/*.png mm, keyframes/confidence/*.png 0/127/255,
///               keyframes/cameras/*.json, keyframes/corrected_cameras/ preferred) [keyframes/images/]
///   "scanner3d" 3D Scanner App "All Data" export (depth_NNNNN.png mm, conf_NNNNN.png,
///               frame_NNNNN.json with intrinsics at the frame_NNNNN.jpg size) [frame_NNNNN.jpg]
///   "arkitscenes" ARKitScenes (lowres_depth/*.png mm, confidence/, .pincam intrinsics,
///               lowres_wide.traj world-to-camera poses, matched by timestamp) [lowres_wide/]
/// All poses are returned camera-to-world with CV camera axes. Frames whose pose cannot be
/// used are skipped and counted by reason; they are never returned by next().
#include <filesystem>
#include <map>
#include <memory>
#include <optional>
#include <string>

#include "scanforge/frame.hpp"
#include "scanforge/limits.hpp"

namespace scanforge {

/// Why a listed frame was not returned.
enum class SkipReason {
  non_finite_pose,        ///< NaN or infinite value in the pose
  non_rigid_rotation,     ///< rotation part is not orthonormal with det +1 (tolerance 1e-3)
  tracking_not_started,   ///< leading run of exactly-zero translations while rotation changes (ARKit)
  missing_pose,           ///< depth present but no pose for it
};
const char* to_string(SkipReason r);

struct CaptureInfo {
  std::string layout;                 ///< "stray", "record3d", "7scenes", "redwood", "polycam",
                                      ///< "scanner3d" or "arkitscenes"
  std::filesystem::path root;
  std::size_t frames_listed = 0;      ///< depth frames found
  std::size_t frames_usable = 0;      ///< frames next() will return
  bool has_confidence = false;
  int depth_width = 0, depth_height = 0;  ///< from the first frame's metadata or image
  /// Gravity "up" in world coordinates when the source's world is gravity aligned
  /// (ARKit worlds: +Y). Empty when unknown.
  std::optional<Vec3d> world_up;
  std::map<SkipReason, std::size_t> skipped;  ///< frames skipped, by reason
  /// For each reason in `skipped`, the name (Frame::name) of the first listed frame it skipped,
  /// so that a user can find the bad pose in the capture's files.
  std::map<SkipReason, std::string> first_skipped;
  /// Usable frames with a colour image (Frame::color_path). Colour is optional: Record3D
  /// exports keep every 5th JPG, Stray Scanner stores a video (see color_note).
  std::size_t frames_with_color = 0;
  /// Why a capture that has colour in some form gives none to ScanForge, with what to do
  /// about it (Stray's rgb.mp4: extract it to rgb/ with ffmpeg). Empty otherwise.
  std::string color_note;
};

struct CaptureOptions {
  Limits limits = default_limits();
  double depth_scale_override = 0;  ///< reserved: 0 = the layout's own units
};

/// A capture being read. Not thread-safe; one reader per thread.
class CaptureSource {
 public:
  virtual ~CaptureSource() = default;
  virtual const CaptureInfo& info() const = 0;
  /// Reads the next usable frame into `out` (reusing its buffers). Returns false at the end.
  /// Throws Error(invalid_input) naming the file for a corrupt/truncated/wrong-size image.
  virtual bool next(Frame& out) = 0;
  /// Starts again from the first usable frame.
  virtual void rewind() = 0;
  /// Reads the next usable frame that has a colour image (Frame::color_path), passing over the
  /// others; returns false at the end. Folder captures pass over them without decoding their
  /// depth maps (the colour pass of --color reads only the frames that kept an image).
  virtual bool next_with_color(Frame& out) {
    while (next(out))
      if (!out.color_path.empty()) return true;
    return false;
  }
};

/// Detects the layout of `folder` and opens it. Throws Error(invalid_input) with a message
/// naming the folder for: a missing folder, an unknown layout, a capture with no depth maps
/// ("this capture has no depth maps: ScanForge needs a LiDAR or depth camera"), missing,
/// short or unparsable pose/intrinsics files, and a capture with no usable frame.
std::unique_ptr<CaptureSource> open_capture(const std::filesystem::path& folder,
                                            const CaptureOptions& options = {});

}  // namespace scanforge
