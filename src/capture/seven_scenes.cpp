// 7-Scenes / 3DMatch frame folders: frame-NNNNNN.depth.png (uint16 mm; 0 and 65535 mean no
// reading), frame-NNNNNN.pose.txt (4x4 c2w, CV axes) and camera-intrinsics.txt (3x3, already at
// the depth resolution). Frames sit in the folder itself (7-Scenes sequence folder) or in
// seq-*/ subfolders (a 3DMatch scene, with camera-intrinsics.txt at the top). A sequence's own
// camera-intrinsics.txt wins over the top-level one. Frames are ordered by sequence name, then
// by number. The world is the dataset's reconstruction frame: no gravity direction is claimed.
#include <algorithm>
#include <cmath>

#include "capture/capture_internal.hpp"
#include "io/file_io.hpp"

namespace scanforge::capture_detail {
/// Exactly `max_count` whitespace-separated numbers; errors name the line.
std::vector<double> parse_numbers_text(std::string_view text, const fs::path& path, std::size_t max_count,
                                       const char* what) {
  const auto lines = split_lines(text);
  std::vector<double> values;
  for (std::size_t li = 0; li < lines.size(); ++li) {
    for (std::string_view tok : split_fields(lines[li], ' ')) {
      double v = 0;
      if (!parse_double(tok, v))
        throw Error(ErrorKind::invalid_input,
                    at_line(path, li + 1) + "cannot parse \"" + io::printable(tok) + "\" as a number (" + what + ")");
      if (values.size() == max_count)
        throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "more than " + std::to_string(max_count) +
                                                  " numbers: expected " + what);
      values.push_back(v);
    }
  }
  if (values.size() < max_count)
    throw Error(ErrorKind::invalid_input, path.string() + ": expected " + what + " (" + std::to_string(max_count) +
                                              " numbers), found " + std::to_string(values.size()) + " numbers");
  return values;
}

CameraIntrinsics parse_intrinsics_text(std::string_view text, const fs::path& path) {
  auto v = parse_numbers_text(text, path, 9, "a 3x3 intrinsics matrix");
  for (double x : v)
    if (!std::isfinite(x))
      throw Error(ErrorKind::invalid_input, path.string() + ": intrinsics matrix has a non-finite value");
  if (!(v[0] > 0) || !(v[4] > 0) || !(v[2] > 0) || !(v[5] > 0) || std::abs(v[3]) > 1e-9 || std::abs(v[6]) > 1e-9 ||
      std::abs(v[7]) > 1e-9 || std::abs(v[8] - 1.0) > 1e-6)
    throw Error(ErrorKind::invalid_input,
                path.string() + ": not a pinhole intrinsics matrix: expected [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy, cx, cy > 0");
  CameraIntrinsics K;
  K.fx = v[0];
  K.fy = v[4];
  K.cx = v[2];
  K.cy = v[5];
  return K;
}

namespace {
CameraIntrinsics parse_intrinsics(const fs::path& path, const Limits& limits) {
  return parse_intrinsics_text(read_text(path, limits), path);
}
}  // namespace

CaptureData open_7scenes(const fs::path& folder, const Limits& limits) {
  CaptureData d = png_capture("7scenes", folder, std::nullopt);
  d.png_65535_invalid = true;
  d.source_width = 0;  // intrinsics are at the depth resolution

  // Frame folders: the folder itself, then seq-* subfolders in name order.
  std::vector<fs::path> dirs = {folder};
  std::vector<fs::path> seqs;
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code ec2;
    if (it->is_directory(ec2) && it->path().filename().string().rfind("seq-", 0) == 0) seqs.push_back(it->path());
  }
  std::sort(seqs.begin(), seqs.end());
  dirs.insert(dirs.end(), seqs.begin(), seqs.end());

  const fs::path top_intrinsics = folder / "camera-intrinsics.txt";
  std::optional<CameraIntrinsics> top_K;

  for (const fs::path& dir : dirs) {
    auto files = list_numbered(dir, "frame-", ".depth.png", limits, d.frames.size(), folder);
    if (files.empty()) continue;
    fs::path kpath = dir / "camera-intrinsics.txt";
    CameraIntrinsics K;
    if (dir != folder && fs::exists(kpath, ec)) {
      K = parse_intrinsics(kpath, limits);
    } else {
      if (!top_K) {
        if (!fs::exists(top_intrinsics, ec))
          throw Error(ErrorKind::invalid_input,
                      top_intrinsics.string() + ": file not found: a 7-Scenes/3DMatch capture needs camera-intrinsics.txt "
                                                "(3x3 K) in the capture folder or in each seq-* folder");
        top_K = parse_intrinsics(top_intrinsics, limits);
      }
      K = *top_K;
    }
    const std::string prefix = dir == folder ? std::string() : dir.filename().string() + "/";
    for (const NumberedFile& nf : files) {
      ListedFrame f;
      f.id = nf.id;
      // "frame-000123.depth" -> "frame-000123": the ".depth" is part of the file type.
      f.name = prefix + nf.stem;
      f.depth_path = nf.path;
      f.K = K;
      const fs::path pose_path = dir / (nf.stem + ".pose.txt");
      if (!fs::exists(pose_path, ec)) {
        f.skip = SkipReason::missing_pose;
      } else {
        auto m = parse_numbers_text(read_text(pose_path, limits), pose_path, 16, "a 4x4 camera-to-world matrix");
        PoseResult p = pose_from_matrix(m.data());
        f.T_world_camera = p.T;
        f.skip = p.bad;
      }
      d.frames.push_back(std::move(f));
    }
  }
  if (d.frames.empty()) throw_no_depth(folder);
  return d;
}

}  // namespace scanforge::capture_detail
