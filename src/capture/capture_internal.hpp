#pragma once
// Internal pieces shared by the capture readers: the per-layout openers list frames and
// parse poses/intrinsics; capture.cpp applies the common skip rules, probes the depth size,
// rescales intrinsics and streams frames.
#include <cstdint>
#include <filesystem>
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "scanforge/capture.hpp"
#include "scanforge/error.hpp"
#include "scanforge/frame.hpp"
#include "scanforge/geometry.hpp"
#include "scanforge/limits.hpp"
#include "util/ascii.hpp"

namespace scanforge::capture_detail {
namespace fs = std::filesystem;

enum class DepthFormat {
  png_u16_mm,  ///< uint16 PNG, millimetres, 0 invalid
  exr_f32_m,   ///< float EXR, metres, NaN/inf/<=0 invalid
};

/// One depth frame found in the folder, before it is read.
struct ListedFrame {
  long long id = 0;                  ///< numeric id from the file name
  std::string name;                  ///< Frame::name
  fs::path depth_path;
  fs::path confidence_path;          ///< empty: no confidence for this frame
  fs::path color_path;               ///< empty: no colour image (set by finalize's attach_colour)
  double timestamp_s = std::numeric_limits<double>::quiet_NaN();
  /// Intrinsics as stored by the source, at CaptureData::source_width x source_height;
  /// rescaled to the depth resolution by finalize().
  CameraIntrinsics K;
  Rigid3d T_world_camera;            ///< c2w, CV camera axes
  std::optional<SkipReason> skip;    ///< set when the frame will not be returned
};

struct CaptureData {
  CaptureInfo info;
  DepthFormat format = DepthFormat::png_u16_mm;
  bool png_65535_invalid = false;    ///< Kinect datasets mark "no reading" as 65535
  /// Resolution the intrinsics refer to (pixels); 0 = already at the depth resolution.
  double source_width = 0, source_height = 0;
  /// Depth size stated by metadata (Record3D "dw"/"dh"), checked against the images.
  std::optional<std::pair<int, int>> metadata_depth_size;
  fs::path metadata_path;
  /// File whose image the intrinsics refer to (set by note_source_size): finalize() then also
  /// refuses a depth map whose aspect ratio differs from that image's (a rotated or mismatched
  /// image cannot be rescaled to the depth map).
  fs::path source_size_path;
  std::vector<ListedFrame> frames;   ///< every listed frame, in capture order
};

/// A new capture of `layout` rooted at `folder` with uint16-millimetre PNG depth; `world_up` when
/// the source's world is gravity aligned.
CaptureData png_capture(const char* layout, const fs::path& folder, std::optional<Vec3d> world_up);
/// The frame of depth map `depth`, numbered `id` and named `name`; `confidence` is attached (and the capture marked
/// as having confidence) when that file exists.
ListedFrame listed_frame(CaptureData& d, long long id, const fs::path& depth, std::string name,
                         const fs::path& confidence);

/// Records the image size (pixels) that a frame's intrinsics refer to, as stated by `from`. The
/// first call sets d.source_width/height; a later frame stating another size is an error naming
/// both files (one capture, one image size).
void note_source_size(CaptureData& d, int width, int height, const fs::path& from);

// ---- layouts (each returns frames with poses parsed and per-frame skips set) ----
CaptureData open_stray(const fs::path& folder, const Limits& limits);
CaptureData open_record3d(const fs::path& folder, const Limits& limits);
CaptureData open_7scenes(const fs::path& folder, const Limits& limits);
/// Redwood / Open3D folders (depth/*.png + a .log trajectory): the trajectory file to use, if
/// the folder has one (trajectory.log, else the only .log that is not odometry.log).
std::optional<fs::path> find_redwood_log(const fs::path& folder);
CaptureData open_redwood(const fs::path& folder, const fs::path& log_path, const Limits& limits);
/// Polycam raw data (keyframes/depth, keyframes/confidence, keyframes/[corrected_]cameras).
CaptureData open_polycam(const fs::path& folder, const Limits& limits);
/// 3D Scanner App "All Data" export (depth_NNNNN.png, conf_NNNNN.png, frame_NNNNN.json/.jpg).
CaptureData open_scanner3d(const fs::path& folder, const Limits& limits);
/// ARKitScenes video folder (lowres_depth/, confidence/, lowres_wide_intrinsics/, lowres_wide.traj).
CaptureData open_arkitscenes(const fs::path& folder, const Limits& limits);

// ---- poses ----
struct PoseResult {
  std::optional<SkipReason> bad;  ///< non_finite_pose or non_rigid_rotation
  Rigid3d T;
};
/// Pose from a (not necessarily unit) quaternion (x, y, z, w) and a translation.
PoseResult pose_from_quaternion(double qx, double qy, double qz, double qw, double tx, double ty, double tz);
/// Pose from a row-major 4x4 matrix.
PoseResult pose_from_matrix(const double m[16]);
/// `T` as computed from finite inputs (an axis-angle rotation, say), checked: a non-finite
/// entry (an overflow on the way) is non_finite_pose, a rotation that is not rigid
/// non_rigid_rotation.
PoseResult checked_pose(const Rigid3d& T);
/// Rotation matrix for the GL->CV camera flip: T_cv = T_gl * diag(1, -1, -1, 1).
Rigid3d gl_to_cv(const Rigid3d& T_world_camera_gl);
/// pose_from_matrix of a row-major 4x4 c2w with GL camera axes, returned with CV axes.
PoseResult pose_from_gl_matrix(const double m[16]);
/// Marks the leading tracking-not-started run (see SkipReason::tracking_not_started).
void mark_tracking_not_started(std::vector<ListedFrame>& frames);

// ---- files and text ----
struct NumberedFile {
  long long id;
  std::string stem;  ///< the file name without `suffix`
  fs::path path;
};
/// Files of `dir` named PREFIX<digits>SUFFIX, sorted by number. `already` frames were listed
/// before; the total is checked against limits.max_frames (naming `root`).
std::vector<NumberedFile> list_numbered(const fs::path& dir, std::string_view prefix, std::string_view suffix,
                                        const Limits& limits, std::size_t already, const fs::path& root);
/// Whole text file, bounded by limits.max_text_bytes (Error(limit_exceeded) naming the limit).
std::string read_text(const fs::path& path, const Limits& limits);
/// Lines of a text, '\r' stripped; line numbers are index + 1.
std::vector<std::string_view> split_lines(std::string_view text);
std::string_view trim(std::string_view s);
/// `s` with ASCII letters in lower case (file names and CSV headers).
using util::ascii_lower;
/// Parses a whole token as a double (accepts nan/inf, a leading '+'). False when unparsable.
bool parse_double(std::string_view token, double& out);
/// Splits on `sep` (',' for CSV); when sep == ' ' splits on any run of blanks/tabs.
std::vector<std::string_view> split_fields(std::string_view line, char sep);

// ---- from-memory parsers (the layouts call them on read_text's result; also the fuzzing
// entry points). `path` only names the file in messages. ----
struct OdometryRow {
  std::size_t line = 0;
  double timestamp_s = std::numeric_limits<double>::quiet_NaN();
  std::optional<long long> frame;
  double x = 0, y = 0, z = 0, qx = 0, qy = 0, qz = 0, qw = 1;
};
/// Stray odometry.csv (with or without a header); at most limits.max_frames rows.
std::vector<OdometryRow> parse_odometry_text(std::string_view text, const fs::path& path, const Limits& limits);
/// Stray camera_matrix.csv: a 3x3 pinhole K.
Mat3d parse_camera_matrix_text(std::string_view text, const fs::path& path);
/// Exactly `count` whitespace-separated numbers (7-Scenes pose.txt: 16, camera-intrinsics.txt: 9).
std::vector<double> parse_numbers_text(std::string_view text, const fs::path& path, std::size_t count,
                                       const char* what);
/// 7-Scenes camera-intrinsics.txt.
CameraIntrinsics parse_intrinsics_text(std::string_view text, const fs::path& path);
/// Record3D metadata.json applied to the listed depth files: sets d's source size, metadata
/// depth size and one ListedFrame per depth file (pose, intrinsics, timestamp, skip).
void apply_record3d_metadata(std::string_view text, const fs::path& meta_path, const std::vector<NumberedFile>& depth,
                             const Limits& limits, CaptureData& d);

/// Redwood .log trajectory: per entry a line "i j n" then a 4x4 c2w matrix (CV axes).
struct RedwoodPose {
  long long id = 0;            ///< first number of the "i j n" line: the frame id
  std::size_t line = 0;        ///< line of the "i j n" header
  Rigid3d T_world_camera;
  std::optional<SkipReason> bad;
};
std::vector<RedwoodPose> parse_redwood_log_text(std::string_view text, const fs::path& path, const Limits& limits);
/// Open3D camera JSON: "intrinsic_matrix" (column-major), optional "width"/"height" (0 = absent).
struct RedwoodIntrinsics {
  CameraIntrinsics K;
  int width = 0, height = 0;
};
RedwoodIntrinsics parse_redwood_intrinsics_text(std::string_view text, const fs::path& path, const Limits& limits);

/// One camera JSON (Polycam keyframes/cameras/<us>.json, 3D Scanner App frame_NNNNN.json):
/// intrinsics at the image size (width/height 0 = the file does not say), the pose already
/// converted to a c2w with CV camera axes (or its skip reason).
struct CameraJson {
  CameraIntrinsics K;
  int width = 0, height = 0;
  PoseResult pose;
  double timestamp_s = std::numeric_limits<double>::quiet_NaN();
};
/// Sets a frame's intrinsics, pose (or skip reason) and, when the file states it, timestamp.
void apply_camera(ListedFrame& f, const CameraJson& cam);
/// Polycam camera JSON: fx, fy, cx, cy, width, height and t_00 .. t_23 (row-major 3x4 c2w, GL axes).
CameraJson parse_polycam_camera_text(std::string_view text, const fs::path& path, const Limits& limits);
/// 3D Scanner App frame JSON: "intrinsics" (9 numbers, row-major, at the JPG size) and
/// "cameraPoseARFrame" (16 numbers, row-major 4x4 c2w, GL axes); optional "time" (seconds).
CameraJson parse_scanner3d_frame_text(std::string_view text, const fs::path& path, const Limits& limits);
/// Width and height of a JPEG from its frame header (SOFn), without decoding it. nullopt when
/// `bytes` ends before the frame header and `whole_file` is false (read more and call again).
std::optional<std::pair<int, int>> parse_jpeg_size(std::string_view bytes, const fs::path& path, bool whole_file,
                                                   const Limits& limits);
/// The same, reading only as much of the file as the headers before the frame header need.
std::pair<int, int> read_jpeg_size(const fs::path& path, const Limits& limits);

/// ARKitScenes .pincam: one line "w h fx fy cx cy".
struct Pincam {
  CameraIntrinsics K;
  int width = 0, height = 0;
};
Pincam parse_pincam_text(std::string_view text, const fs::path& path, const Limits& limits);
/// ARKitScenes lowres_wide.traj: per line "ts rx ry rz tx ty tz", an axis-angle world-to-camera
/// transform in CV axes; returned inverted (c2w), sorted by timestamp.
struct TrajPose {
  double timestamp_s = 0;
  std::size_t line = 0;
  PoseResult pose;  ///< c2w, CV axes
};
std::vector<TrajPose> parse_arkit_traj_text(std::string_view text, const fs::path& path, const Limits& limits);

/// Message prefix "PATH:LINE: ".
std::string at_line(const fs::path& path, std::size_t line);

/// Folder-level message helpers.
[[noreturn]] void throw_no_depth(const fs::path& folder);
bool has_colour_files(const fs::path& folder);

}  // namespace scanforge::capture_detail
