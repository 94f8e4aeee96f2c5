// Stray Scanner captures: depth/NNNNNN.png (uint16 mm), confidence/NNNNNN.png (0/1/2),
// odometry.csv (c2w poses, already CV camera axes, ARKit gravity-aligned world with +Y up)
// and camera_matrix.csv (3x3 K at the RGB resolution).
//
// Two app generations are in the wild: odometry.csv with a `timestamp, frame, x, y, z, qx, qy,
// qz, qw` header (rows matched to depth files by the frame column) and older files with only
// the seven pose columns (matched by row order). Columns are found by header name when there
// is a header, so additional columns written by newer versions are ignored.
//
// The RGB resolution that K refers to is not stored anywhere in the capture. Rule used here:
// Stray records RGB at 1920x1440 on every LiDAR iPhone, so when the principal point is within
// 5% of (960, 720) the RGB size is taken as 1920x1440; otherwise the principal point is assumed
// to sit near the image centre and the RGB size is (2 cx, 2 cy), each rounded to the nearest
// multiple of 16 (camera sensor modes come in multiples of 16). K is then scaled by
// depth_w / rgb_w horizontally and depth_h / rgb_h vertically.
#include <algorithm>
#include <cmath>
#include <map>

#include "capture/capture_internal.hpp"
#include "io/file_io.hpp"

namespace scanforge::capture_detail {
std::vector<OdometryRow> parse_odometry_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const auto lines = split_lines(text);
  std::size_t first = 0;
  while (first < lines.size() && trim(lines[first]).empty()) ++first;
  if (first == lines.size())
    throw Error(ErrorKind::invalid_input,
                path.string() + ": empty file: expected a header `timestamp, frame, x, y, z, qx, qy, qz, qw` "
                                "and one pose row per frame");

  // Column indices; -1 = absent.
  int c_ts = -1, c_frame = -1, c_x = -1, c_y = -1, c_z = -1, c_qx = -1, c_qy = -1, c_qz = -1, c_qw = -1;
  std::size_t data_start = first;
  auto head = split_fields(lines[first], ',');
  double probe = 0;
  const bool has_header = !parse_double(head[0], probe);
  if (has_header) {
    for (std::size_t i = 0; i < head.size(); ++i) {
      const std::string n = ascii_lower(head[i]);
      const int ii = int(i);
      if (n == "timestamp") c_ts = ii;
      else if (n == "frame") c_frame = ii;
      else if (n == "x") c_x = ii;
      else if (n == "y") c_y = ii;
      else if (n == "z") c_z = ii;
      else if (n == "qx") c_qx = ii;
      else if (n == "qy") c_qy = ii;
      else if (n == "qz") c_qz = ii;
      else if (n == "qw") c_qw = ii;
    }
    const std::pair<const char*, int> required[] = {{"x", c_x},   {"y", c_y},   {"z", c_z},  {"qx", c_qx},
                                                    {"qy", c_qy}, {"qz", c_qz}, {"qw", c_qw}};
    for (auto& [name, idx] : required)
      if (idx < 0)
        throw Error(ErrorKind::invalid_input,
                    at_line(path, first + 1) + "header has no column \"" + name +
                        "\": expected `timestamp, frame, x, y, z, qx, qy, qz, qw`");
    data_start = first + 1;
  } else if (head.size() == 7) {
    c_x = 0, c_y = 1, c_z = 2, c_qx = 3, c_qy = 4, c_qz = 5, c_qw = 6;
  } else if (head.size() == 9) {
    c_ts = 0, c_frame = 1, c_x = 2, c_y = 3, c_z = 4, c_qx = 5, c_qy = 6, c_qz = 7, c_qw = 8;
  } else {
    throw Error(ErrorKind::invalid_input,
                at_line(path, first + 1) + "no header and " + std::to_string(head.size()) +
                    " columns: expected 9 (timestamp, frame, x, y, z, qx, qy, qz, qw) or 7 (x, y, z, qx, qy, qz, qw)");
  }
  const int needed = std::max({c_ts, c_frame, c_x, c_y, c_z, c_qx, c_qy, c_qz, c_qw}) + 1;
  const char* col_names[] = {"timestamp", "frame", "x", "y", "z", "qx", "qy", "qz", "qw"};

  std::vector<OdometryRow> rows;
  for (std::size_t li = data_start; li < lines.size(); ++li) {
    if (trim(lines[li]).empty()) continue;
    auto f = split_fields(lines[li], ',');
    if (int(f.size()) < needed)
      throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "expected " + std::to_string(needed) +
                                                " comma-separated values, found " + std::to_string(f.size()));
    OdometryRow row;
    row.line = li + 1;
    const int cols[] = {c_ts, c_frame, c_x, c_y, c_z, c_qx, c_qy, c_qz, c_qw};
    double vals[9] = {};
    for (int k = 0; k < 9; ++k) {
      if (cols[k] < 0) continue;
      if (!parse_double(f[cols[k]], vals[k]))
        throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "cannot parse \"" + io::printable(f[cols[k]]) +
                                                  "\" as a number (column " + col_names[k] + ")");
    }
    if (c_ts >= 0) row.timestamp_s = vals[0];
    if (c_frame >= 0) {
      if (!(vals[1] >= 0) || vals[1] != std::floor(vals[1]) || vals[1] > 9e15)
        throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "frame number \"" +
                                                  io::printable(f[c_frame]) + "\" is not a non-negative integer");
      row.frame = (long long)vals[1];
    }
    row.x = vals[2], row.y = vals[3], row.z = vals[4];
    row.qx = vals[5], row.qy = vals[6], row.qz = vals[7], row.qw = vals[8];
    rows.push_back(row);
    if (rows.size() > limits.max_frames)
      throw Error(ErrorKind::limit_exceeded, path.string() + ": more than " + std::to_string(limits.max_frames) +
                                                 " pose rows, over the limit max_frames (Limits::max_frames; raise it with --max-frames)");
  }
  return rows;
}

Mat3d parse_camera_matrix_text(std::string_view text, const fs::path& path) {
  const auto lines = split_lines(text);
  Mat3d K;
  int row = 0;
  for (std::size_t li = 0; li < lines.size(); ++li) {
    if (trim(lines[li]).empty()) continue;
    if (row == 3)
      throw Error(ErrorKind::invalid_input,
                  at_line(path, li + 1) + "extra line: expected 3 rows of 3 comma-separated numbers (a 3x3 K)");
    auto f = split_fields(lines[li], ',');
    if (f.size() != 3)
      throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "expected 3 comma-separated numbers, found " +
                                                std::to_string(f.size()));
    for (int c = 0; c < 3; ++c)
      if (!parse_double(f[c], K.m[row][c]) || !std::isfinite(K.m[row][c]))
        throw Error(ErrorKind::invalid_input,
                    at_line(path, li + 1) + "cannot parse \"" + io::printable(f[c]) + "\" as a finite number");
    ++row;
  }
  if (row < 3)
    throw Error(ErrorKind::invalid_input, path.string() + ": expected 3 rows of 3 comma-separated numbers (a 3x3 K), found " +
                                              std::to_string(row) + " rows");
  if (!(K.m[0][0] > 0) || !(K.m[1][1] > 0) || !(K.m[0][2] > 0) || !(K.m[1][2] > 0) ||
      std::abs(K.m[1][0]) > 1e-9 || std::abs(K.m[2][0]) > 1e-9 || std::abs(K.m[2][1]) > 1e-9 ||
      std::abs(K.m[2][2] - 1.0) > 1e-6)
    throw Error(ErrorKind::invalid_input,
                path.string() + ": not a pinhole intrinsics matrix: expected [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy, cx, cy > 0");
  return K;
}

namespace {

double round_to_16(double v) { return std::max(16.0, 16.0 * std::round(v / 16.0)); }

}  // namespace

CaptureData open_stray(const fs::path& folder, const Limits& limits) {
  CaptureData d = png_capture("stray", folder, Vec3d{0, 1, 0});

  const fs::path depth_dir = folder / "depth";
  std::error_code ec;
  if (!fs::is_directory(depth_dir, ec)) throw_no_depth(folder);
  auto depth = list_numbered(depth_dir, "", ".png", limits, 0, folder);
  if (depth.empty()) {
    if (!list_numbered(depth_dir, "", ".npy", limits, 0, folder).empty())
      throw Error(ErrorKind::invalid_input,
                  depth_dir.string() + ": depth maps are .npy files (a very old Stray Scanner version); "
                                       "expected depth/NNNNNN.png: re-export with a current Stray Scanner");
    throw_no_depth(folder);
  }

  const fs::path conf_dir = folder / "confidence";
  const bool conf_dir_exists = fs::is_directory(conf_dir, ec);

  const fs::path odometry_path = folder / "odometry.csv", camera_matrix_path = folder / "camera_matrix.csv";
  const auto rows = parse_odometry_text(read_text(odometry_path, limits), odometry_path, limits);
  const Mat3d K = parse_camera_matrix_text(read_text(camera_matrix_path, limits), camera_matrix_path);

  // RGB size K refers to: see the rule in the comment at the top of this file.
  const double cx = K.m[0][2], cy = K.m[1][2];
  if (std::abs(cx - 960.0) <= 0.05 * 960.0 && std::abs(cy - 720.0) <= 0.05 * 720.0) {
    d.source_width = 1920;
    d.source_height = 1440;
  } else {
    d.source_width = round_to_16(2 * cx);
    d.source_height = round_to_16(2 * cy);
  }

  const bool by_frame = !rows.empty() && rows.front().frame.has_value();
  std::map<long long, std::size_t> row_of_frame;
  if (by_frame) {
    for (std::size_t i = 0; i < rows.size(); ++i) {
      auto [it, inserted] = row_of_frame.emplace(*rows[i].frame, i);
      if (!inserted)
        throw Error(ErrorKind::invalid_input, at_line(folder / "odometry.csv", rows[i].line) + "frame " +
                                                  std::to_string(*rows[i].frame) + " appears twice (first on line " +
                                                  std::to_string(rows[it->second].line) + ")");
    }
  }

  d.frames.reserve(depth.size());
  for (std::size_t i = 0; i < depth.size(); ++i) {
    ListedFrame f;
    f.id = depth[i].id;
    f.name = depth[i].stem;
    f.depth_path = depth[i].path;
    if (conf_dir_exists) {
      fs::path c = conf_dir / (depth[i].stem + ".png");
      if (fs::is_regular_file(c, ec)) {
        f.confidence_path = c;
        d.info.has_confidence = true;
      }
    }
    f.K.fx = K.m[0][0];
    f.K.fy = K.m[1][1];
    f.K.cx = cx;
    f.K.cy = cy;
    const OdometryRow* row = nullptr;
    if (by_frame) {
      auto it = row_of_frame.find(f.id);
      if (it != row_of_frame.end()) row = &rows[it->second];
    } else if (i < rows.size()) {
      row = &rows[i];
    }
    if (!row) {
      f.skip = SkipReason::missing_pose;
    } else {
      f.timestamp_s = row->timestamp_s;
      PoseResult p = pose_from_quaternion(row->qx, row->qy, row->qz, row->qw, row->x, row->y, row->z);
      f.T_world_camera = p.T;
      f.skip = p.bad;
    }
    d.frames.push_back(std::move(f));
  }
  return d;
}

}  // namespace scanforge::capture_detail
