// Redwood / Open3D RGB-D folders: depth/NNNNN.png (uint16 mm, 0 = no reading), a trajectory in
// the Redwood ".log" format (per frame a line "i j n", then the 4 rows of a 4x4 camera-to-world
// matrix, CV camera axes), and optionally a JSON camera file with "intrinsic_matrix" (9 numbers,
// column-major) and "width"/"height"; without one, Open3D's PrimeSense defaults (fx = fy = 525,
// cx = 319.5, cy = 239.5 at 640x480) apply, as Open3D itself assumes.
//
// The first number of each "i j n" line is the frame id, matched against the depth file's
// number; depth frames without a trajectory entry are skipped as missing_pose. When the folder
// holds several .log files, trajectory.log wins (odometry.log in Open3D's examples is the
// frame-to-frame odometry, not camera poses). The world is the dataset's: no gravity claimed.
#include <algorithm>
#include <cmath>
#include <map>

#include <nlohmann/json.hpp>

#include "capture/capture_internal.hpp"
#include "capture/json_limited.hpp"
#include "io/file_io.hpp"

namespace scanforge::capture_detail {
namespace {
using nlohmann::json;

// Open3D's PinholeCameraIntrinsicParameters::PrimeSenseDefault.
constexpr double kPrimeSenseF = 525.0, kPrimeSenseCx = 319.5, kPrimeSenseCy = 239.5;
constexpr int kPrimeSenseW = 640, kPrimeSenseH = 480;

bool ends_with(const std::string& s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::vector<fs::path> files_with_suffix(const fs::path& folder, std::string_view suffix) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code ec2;
    if (it->is_regular_file(ec2) && ends_with(it->path().filename().string(), suffix)) out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

}  // namespace

std::optional<fs::path> find_redwood_log(const fs::path& folder) {
  std::error_code ec;
  if (fs::is_regular_file(folder / "trajectory.log", ec)) return folder / "trajectory.log";
  auto logs = files_with_suffix(folder, ".log");
  std::erase_if(logs, [](const fs::path& p) { return p.filename() == "odometry.log"; });
  if (logs.size() == 1) return logs.front();
  return std::nullopt;
}

std::vector<RedwoodPose> parse_redwood_log_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const auto lines = split_lines(text);
  std::vector<RedwoodPose> out;
  std::size_t li = 0;
  auto next_nonblank = [&]() -> bool {
    while (li < lines.size() && trim(lines[li]).empty()) ++li;
    return li < lines.size();
  };
  while (next_nonblank()) {
    const std::size_t header_line = li + 1;
    const auto head = split_fields(trim(lines[li]), ' ');
    if (head.size() != 3)
      throw Error(ErrorKind::invalid_input, at_line(path, header_line) +
                                                "expected a Redwood trajectory entry header \"i j n\" (3 integers), found " +
                                                std::to_string(head.size()) + " fields");
    double id = 0;
    if (!parse_double(head[0], id) || !(id >= 0) || id != std::floor(id) || id > 1e15)
      throw Error(ErrorKind::invalid_input, at_line(path, header_line) + "frame id \"" + io::printable(head[0]) +
                                                "\" is not a non-negative integer");
    ++li;
    double m[16];
    for (int r = 0; r < 4; ++r) {
      if (li >= lines.size())
        throw Error(ErrorKind::invalid_input, path.string() + ": truncated: the entry at line " +
                                                  std::to_string(header_line) + " needs 4 matrix rows, found " +
                                                  std::to_string(r));
      const auto row = split_fields(trim(lines[li]), ' ');
      if (row.size() != 4)
        throw Error(ErrorKind::invalid_input, at_line(path, li + 1) + "expected 4 numbers in a matrix row, found " +
                                                  std::to_string(row.size()));
      for (int c = 0; c < 4; ++c)
        if (!parse_double(row[c], m[4 * r + c]))
          throw Error(ErrorKind::invalid_input,
                      at_line(path, li + 1) + "cannot parse \"" + io::printable(row[c]) + "\" as a number");
      ++li;
    }
    RedwoodPose p;
    p.id = (long long)id;
    p.line = header_line;
    const PoseResult pr = pose_from_matrix(m);
    p.T_world_camera = pr.T;
    p.bad = pr.bad;
    // The bottom row must be (0 0 0 1): anything else is not a rigid camera-to-world matrix.
    if (!p.bad && (std::abs(m[12]) > 1e-6 || std::abs(m[13]) > 1e-6 || std::abs(m[14]) > 1e-6 ||
                   std::abs(m[15] - 1) > 1e-6))
      p.bad = SkipReason::non_rigid_rotation;
    out.push_back(p);
    if (out.size() > limits.max_frames)
      throw Error(ErrorKind::limit_exceeded,
                  path.string() + ": more than " + std::to_string(limits.max_frames) +
                      " trajectory entries, over the limit max_frames (Limits::max_frames; raise it with --max-frames)");
  }
  return out;
}

RedwoodIntrinsics parse_redwood_intrinsics_text(std::string_view text, const fs::path& path, const Limits& limits) {
  const json j = parse_json_limited(text, path, limits);
  if (!j.is_object() || !j.contains("intrinsic_matrix"))
    throw Error(ErrorKind::invalid_input,
                path.string() + ": expected a JSON object with \"intrinsic_matrix\" (9 numbers, column-major)");
  const json& k = j["intrinsic_matrix"];
  const char* expected = ": key \"intrinsic_matrix\" must be an array of 9 numbers [fx,0,0, 0,fy,0, cx,cy,1]";
  if (!k.is_array() || k.size() != 9) throw Error(ErrorKind::invalid_input, path.string() + expected);
  double v[9];
  for (int i = 0; i < 9; ++i) {
    if (!k[i].is_number()) throw Error(ErrorKind::invalid_input, path.string() + expected);
    v[i] = k[i].get<double>();
    if (!std::isfinite(v[i])) throw Error(ErrorKind::invalid_input, path.string() + expected);
  }
  if (!(v[0] > 0) || !(v[4] > 0) || !(v[6] > 0) || !(v[7] > 0) || std::abs(v[1]) > 1e-9 || std::abs(v[2]) > 1e-9 ||
      std::abs(v[3]) > 1e-9 || std::abs(v[5]) > 1e-9 || std::abs(v[8] - 1) > 1e-6)
    throw Error(ErrorKind::invalid_input, path.string() + ": \"intrinsic_matrix\" is not a column-major pinhole "
                                                          "matrix [fx,0,0, 0,fy,0, cx,cy,1]");
  RedwoodIntrinsics r;
  r.K.fx = v[0];
  r.K.fy = v[4];
  r.K.cx = v[6];
  r.K.cy = v[7];
  for (const char* key : {"width", "height"}) {
    if (!j.contains(key)) continue;
    const json& s = j[key];
    if (!s.is_number_integer() || s.get<long long>() < 1 || s.get<long long>() > limits.max_image_side)
      throw Error(ErrorKind::invalid_input, path.string() + ": key \"" + key + "\" must be a positive integer of at most " +
                                                std::to_string(limits.max_image_side));
    (std::string(key) == "width" ? r.width : r.height) = int(s.get<long long>());
  }
  return r;
}

CaptureData open_redwood(const fs::path& folder, const fs::path& log_path, const Limits& limits) {
  CaptureData d = png_capture("redwood", folder, std::nullopt);

  const auto depth = list_numbered(folder / "depth", "", ".png", limits, 0, folder);
  if (depth.empty()) throw_no_depth(folder);

  // The camera: the one JSON file holding "intrinsic_matrix", else PrimeSense defaults.
  RedwoodIntrinsics cam;
  cam.K.fx = cam.K.fy = kPrimeSenseF;
  cam.K.cx = kPrimeSenseCx;
  cam.K.cy = kPrimeSenseCy;
  cam.width = kPrimeSenseW;
  cam.height = kPrimeSenseH;
  for (const fs::path& p : files_with_suffix(folder, ".json")) {
    const std::string text = read_text(p, limits);
    if (text.find("intrinsic_matrix") == std::string::npos) continue;
    RedwoodIntrinsics parsed = parse_redwood_intrinsics_text(text, p, limits);
    if (!parsed.width) parsed.width = cam.width;
    if (!parsed.height) parsed.height = cam.height;
    cam = parsed;
    d.metadata_path = p;
    break;
  }
  // The intrinsics refer to width x height; finalize() rescales them to the depth images.
  d.source_width = cam.width;
  d.source_height = cam.height;

  std::map<long long, RedwoodPose> poses;
  for (const RedwoodPose& p : parse_redwood_log_text(read_text(log_path, limits), log_path, limits))
    if (!poses.emplace(p.id, p).second)
      throw Error(ErrorKind::invalid_input, at_line(log_path, p.line) + "frame id " + std::to_string(p.id) +
                                                " appears twice in the trajectory");

  for (const NumberedFile& nf : depth) {
    ListedFrame f;
    f.id = nf.id;
    f.name = nf.stem;
    f.depth_path = nf.path;
    f.K = cam.K;
    auto it = poses.find(nf.id);
    if (it == poses.end()) {
      f.skip = SkipReason::missing_pose;
    } else {
      f.T_world_camera = it->second.T_world_camera;
      f.skip = it->second.bad;
    }
    d.frames.push_back(std::move(f));
  }
  return d;
}

}  // namespace scanforge::capture_detail
