// ARKitScenes video folders (the raw and 3dod "<video_id>_frames" layouts): lowres_depth/
// <vid>_<ts>.png (uint16 mm, 0 = no reading, 256x192), confidence/<vid>_<ts>.png (ARKit 0/1/2),
// per-frame intrinsics <vid>_<ts>.pincam ("w h fx fy cx cy", already at the depth size) in
// lowres_wide_intrinsics/ (or, without that folder, beside the other folders), and
// lowres_wide.traj: per line "ts rx ry rz tx ty tz", an axis-angle rotation (radians) and a
// translation (metres) that map WORLD to CAMERA coordinates with CV camera axes. They are
// inverted here into the camera-to-world poses every reader returns. <ts> is in seconds, written
// with 3 decimals; the world is the dataset's, so no gravity direction is claimed.
//
// Matching by timestamp: file names round the frame's time to 1 ms, while the trajectory and the
// intrinsics files may be written at another rounding, so a frame takes the trajectory line (and
// the .pincam) whose timestamp is NEAREST to its own, provided it is within kMatchTolerance_s =
// 5 ms. 5 ms covers the 1 ms rounding of the names with room to spare (ARKitScenes' own loader
// accepts keys within 5 ms too) and stays below half the 60 Hz frame spacing (8.3 ms), so a frame
// can never take a neighbouring frame's pose. A frame without a trajectory line that close is
// skipped as missing_pose; a frame without intrinsics that close is an error naming the file
// looked for. The intrinsics' w x h are honoured (finalize() rescales them to the depth maps'
// actual size if they ever differ, FORMATS.md pitfall 1).
#include <algorithm>
#include <cmath>

#include "capture/capture_internal.hpp"
#include "io/file_io.hpp"

namespace scanforge::capture_detail {
namespace {

constexpr double kMatchTolerance_s = 0.005;

/// A file named <vid>_<ts><suffix>: its time (seconds) and stem.
struct TimedFile {
  double timestamp_s = 0;
  std::string stem;
  fs::path path;
};

/// Files of `dir` named <anything>_<number><suffix>, sorted by time; others are ignored.
std::vector<TimedFile> list_timed(const fs::path& dir, std::string_view suffix, const Limits& limits,
                                  const fs::path& root) {
  std::vector<TimedFile> out;
  try {
    for (const fs::directory_entry& e : fs::directory_iterator(dir)) {
      const std::string stem = e.path().stem().string();
      const std::size_t us = stem.rfind('_');
      double ts = 0;
      if (e.path().extension() != suffix || us == std::string::npos || !e.is_regular_file() ||
          !parse_double(std::string_view(stem).substr(us + 1), ts) || !std::isfinite(ts))
        continue;
      out.push_back({ts, stem, e.path()});
      if (out.size() > limits.max_frames)
        throw Error(ErrorKind::limit_exceeded,
                    root.string() + ": the capture lists more than " + std::to_string(limits.max_frames) + " " +
                        std::string(suffix) + " files in " + dir.filename().string() +
                        ", over the limit max_frames (Limits::max_frames; raise it with --max-frames)");
    }
  } catch (const fs::filesystem_error& e) {
    throw Error(ErrorKind::invalid_input, dir.string() + ": cannot list folder: " + e.code().message());
  }
  std::sort(out.begin(), out.end(), [](const TimedFile& x, const TimedFile& y) {
    return x.timestamp_s != y.timestamp_s ? x.timestamp_s < y.timestamp_s : x.stem < y.stem;
  });
  return out;
}

/// Index of the element whose time() is nearest to t, if within kMatchTolerance_s.
template <class T, class Time>
std::optional<std::size_t> nearest(const std::vector<T>& sorted, double t, Time time) {
  auto it = std::lower_bound(sorted.begin(), sorted.end(), t, [&](const T& e, double v) { return time(e) < v; });
  std::optional<std::size_t> best;
  double best_dt = kMatchTolerance_s;
  for (auto c : {it, it == sorted.begin() ? it : it - 1}) {
    if (c == sorted.end()) continue;
    const double dt = std::abs(time(*c) - t);
    if (dt <= best_dt) best = std::size_t(c - sorted.begin()), best_dt = dt;
  }
  return best;
}

}  // namespace

Pincam parse_pincam_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const auto v = parse_numbers_text(text, path, 6, "a pinhole camera `w h fx fy cx cy`");
  for (int i = 0; i < 2; ++i)
    if (!(v[i] >= 1) || v[i] != std::floor(v[i]) || v[i] > double(limits.max_image_side))
      throw Error(ErrorKind::invalid_input, path.string() + ": image " + (i ? "height" : "width") + " " +
                                                io::printable(std::to_string(v[i])) +
                                                " is not a positive integer of at most " +
                                                std::to_string(limits.max_image_side));
  for (int i = 2; i < 6; ++i)
    if (!(v[i] > 0) || !std::isfinite(v[i]))
      throw Error(ErrorKind::invalid_input,
                  path.string() + ": fx, fy, cx and cy must be positive finite numbers (`w h fx fy cx cy`)");
  Pincam p;
  p.width = int(v[0]);
  p.height = int(v[1]);
  p.K.fx = v[2];
  p.K.fy = v[3];
  p.K.cx = v[4];
  p.K.cy = v[5];
  return p;
}

std::vector<TrajPose> parse_arkit_traj_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const auto lines = split_lines(text);
  std::vector<TrajPose> out;
  for (std::size_t li = 0; li < lines.size(); ++li) {
    if (trim(lines[li]).empty()) continue;
    const auto f = split_fields(trim(lines[li]), ' ');
    if (f.size() != 7)
      throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "expected 7 numbers `ts rx ry rz tx ty tz`, found " +
                                                std::to_string(f.size()) + " fields");
    double v[7];
    for (int k = 0; k < 7; ++k)
      if (!parse_double(f[k], v[k]))
        throw Error(ErrorKind::invalid_input,
                    at_line(path, li + 1) + "cannot parse \"" + io::printable(f[k]) + "\" as a number");
    if (!std::isfinite(v[0]))
      throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "timestamp \"" + io::printable(f[0]) +
                                                "\" is not a finite number");
    TrajPose p;
    p.timestamp_s = v[0];
    p.line = li + 1;
    if (!std::isfinite(v[1] + v[2] + v[3] + v[4] + v[5] + v[6])) {
      p.pose.bad = SkipReason::non_finite_pose;
    } else {
      // Finite numbers can still overflow on the way (the squared length of a rotation vector
      // with a component over about 1e154 is infinite, its rotation NaN), so the pose is
      // checked as computed.
      const Rigid3d T_camera_world{rotation_from_vector({v[1], v[2], v[3]}), {v[4], v[5], v[6]}};
      p.pose = checked_pose(T_camera_world.inverse());
    }
    out.push_back(p);
    if (out.size() > limits.max_frames)
      throw Error(ErrorKind::limit_exceeded,
                  path.string() + ": more than " + std::to_string(limits.max_frames) +
                      " trajectory lines, over the limit max_frames (Limits::max_frames; raise it with --max-frames)");
  }
  std::stable_sort(out.begin(), out.end(),
                   [](const TrajPose& a, const TrajPose& b) { return a.timestamp_s < b.timestamp_s; });
  return out;
}

CaptureData open_arkitscenes(const fs::path& folder, const Limits& limits) {
  CaptureData d = png_capture("arkitscenes", folder, std::nullopt);
  std::error_code ec;
  if (!fs::is_directory(folder / "lowres_depth", ec)) throw_no_depth(folder);
  const auto depth = list_timed(folder / "lowres_depth", ".png", limits, folder);
  if (depth.empty()) throw_no_depth(folder);

  const fs::path traj_path = folder / "lowres_wide.traj";
  const auto traj = parse_arkit_traj_text(read_text(traj_path, limits), traj_path, limits);
  const fs::path intr_dir =
      fs::is_directory(folder / "lowres_wide_intrinsics", ec) ? folder / "lowres_wide_intrinsics" : folder;
  const auto pincams = list_timed(intr_dir, ".pincam", limits, folder);

  for (const TimedFile& tf : depth) {
    const fs::path conf = folder / "confidence" / (tf.stem + ".png");
    ListedFrame f = listed_frame(d, (long long)d.frames.size(), tf.path, tf.stem, conf);
    f.timestamp_s = tf.timestamp_s;
    const auto pi = nearest(pincams, tf.timestamp_s, [](const TimedFile& p) { return p.timestamp_s; });
    if (!pi)
      throw Error(ErrorKind::invalid_input,
                  (intr_dir / (tf.stem + ".pincam")).string() + ": file not found: the intrinsics of " +
                      tf.path.filename().string() + " (no .pincam within " +
                      std::to_string(int(kMatchTolerance_s * 1000)) + " ms of its timestamp in " + intr_dir.string() +
                      ")");
    const Pincam cam = parse_pincam_text(read_text(pincams[*pi].path, limits), pincams[*pi].path, limits);
    note_source_size(d, cam.width, cam.height, pincams[*pi].path);
    f.K = cam.K;
    const auto ti = nearest(traj, tf.timestamp_s, [](const TrajPose& p) { return p.timestamp_s; });
    if (ti) {
      f.T_world_camera = traj[*ti].pose.T;
      f.skip = traj[*ti].pose.bad;
    } else {
      f.skip = SkipReason::missing_pose;
    }
    d.frames.push_back(std::move(f));
  }
  return d;
}

}  // namespace scanforge::capture_detail
