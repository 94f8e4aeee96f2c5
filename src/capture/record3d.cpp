// Record3D "EXR + JPG" exports: depth/N.exr (one channel, metres, portrait 192x256 on LiDAR
// iPhones) and metadata.json with K (column-major, at the RGB size w x h), poses as
// [qx, qy, qz, qw, tx, ty, tz] c2w with GL camera axes, and optional per-frame intrinsics
// and timestamps.
//
// Exports drop frames (ids have gaps), so the pose index is the file's number, never its
// position in the listing. Poses are converted to CV camera axes (T_cv = T_gl * diag(1,-1,-1,1)).
// The world is whatever ARKit session started the recording (its first pose may be identity),
// so no gravity direction is claimed. metadata.json comes from outside and is parsed with a
// nesting-depth limit and explicit type checks so a hostile file cannot exhaust memory or be
// half-understood.
#include <cmath>

#include <nlohmann/json.hpp>

#include "capture/capture_internal.hpp"
#include "capture/json_limited.hpp"
#include "io/file_io.hpp"
#include "io/json_limited.hpp"

namespace scanforge::capture_detail {
using nlohmann::json;

json parse_json_limited(std::string_view text, const fs::path& path, const Limits& limits) {
  try {
    return io::parse_json_limited(text, path, limits);
  } catch (const json::exception& e) {
    throw Error(ErrorKind::invalid_input, path.string() + ": invalid JSON: " + io::printable(e.what(), 200));
  }
}

namespace {

[[noreturn]] void type_error(const fs::path& path, const std::string& key, const std::string& expected) {
  throw Error(ErrorKind::invalid_input, path.string() + ": key \"" + key + "\" must be " + expected);
}

int positive_int(const json& j, const char* key, const fs::path& path) {
  const json& v = j.at(key);
  if (!v.is_number()) type_error(path, key, "a positive integer");
  const double d = v.get<double>();
  if (!(d >= 1) || d != std::floor(d) || d > 1e9) type_error(path, key, "a positive integer");
  return int(d);
}

/// Number, or NaN for JSON null (Record3D has no NaN literal); other types are an error.
double number_or_null(const json& v, const fs::path& path, const std::string& key, const std::string& expected) {
  if (v.is_null()) return std::numeric_limits<double>::quiet_NaN();
  if (!v.is_number()) type_error(path, key, expected);
  return v.get<double>();
}

}  // namespace

CaptureData open_record3d(const fs::path& folder, const Limits& limits) {
  CaptureData d;
  d.info.layout = "record3d";
  d.info.root = folder;
  d.format = DepthFormat::exr_f32_m;
  d.source_width = 0;

  const fs::path depth_dir = folder / "depth";
  std::error_code ec;
  std::vector<NumberedFile> depth;
  if (fs::is_directory(depth_dir, ec)) depth = list_numbered(depth_dir, "", ".exr", limits, 0, folder);
  if (depth.empty()) throw_no_depth(folder);

  const fs::path meta_path = folder / "metadata.json";
  apply_record3d_metadata(read_text(meta_path, limits), meta_path, depth, limits, d);
  return d;
}

void apply_record3d_metadata(std::string_view text, const fs::path& meta_path, const std::vector<NumberedFile>& depth,
                             const Limits& limits, CaptureData& d) {
  d.metadata_path = meta_path;
  const json meta = parse_json_limited(text, meta_path, limits);
  if (!meta.is_object())
    throw Error(ErrorKind::invalid_input, meta_path.string() + ": expected a JSON object at the top level");
  for (const char* key : {"K", "w", "h", "poses"})
    if (!meta.contains(key))
      throw Error(ErrorKind::invalid_input,
                  meta_path.string() + ": missing key \"" + key + "\" (Record3D metadata needs K, w, h and poses)");

  const json& jK = meta["K"];
  const char* k_expected = "an array of 9 numbers (3x3 K, column-major)";
  if (!jK.is_array() || jK.size() != 9) type_error(meta_path, "K", k_expected);
  double K[9];
  for (int i = 0; i < 9; ++i) {
    if (!jK[i].is_number()) type_error(meta_path, "K", k_expected);
    K[i] = jK[i].get<double>();
    if (!std::isfinite(K[i])) type_error(meta_path, "K", k_expected);
  }
  // Column-major: K[0]=fx, K[4]=fy, K[6]=cx, K[7]=cy, K[8]=1.
  if (!(K[0] > 0) || !(K[4] > 0) || !(K[6] > 0) || !(K[7] > 0) || std::abs(K[2]) > 1e-9 ||
      std::abs(K[5]) > 1e-9 || std::abs(K[1]) > 1e-9 || std::abs(K[8] - 1.0) > 1e-6)
    throw Error(ErrorKind::invalid_input,
                meta_path.string() + ": key \"K\" is not a column-major pinhole matrix [fx,0,0, 0,fy,0, cx,cy,1]");
  d.source_width = positive_int(meta, "w", meta_path);
  d.source_height = positive_int(meta, "h", meta_path);
  if (meta.contains("dw") || meta.contains("dh")) {
    if (!meta.contains("dw") || !meta.contains("dh"))
      throw Error(ErrorKind::invalid_input, meta_path.string() + ": has only one of \"dw\" and \"dh\"");
    d.metadata_depth_size = std::make_pair(positive_int(meta, "dw", meta_path), positive_int(meta, "dh", meta_path));
  }

  const json& poses = meta["poses"];
  if (!poses.is_array()) type_error(meta_path, "poses", "an array of [qx, qy, qz, qw, tx, ty, tz] arrays");

  const json* timestamps = nullptr;
  if (meta.contains("frameTimestamps")) {
    timestamps = &meta["frameTimestamps"];
    if (!timestamps->is_array()) type_error(meta_path, "frameTimestamps", "an array of numbers (seconds)");
  }
  const json* per_frame_K = nullptr;
  if (meta.contains("perFrameIntrinsicCoeffs")) {
    per_frame_K = &meta["perFrameIntrinsicCoeffs"];
    if (!per_frame_K->is_array())
      type_error(meta_path, "perFrameIntrinsicCoeffs", "an array of [fx, fy, cx, cy] arrays");
  }

  d.frames.reserve(depth.size());
  for (const NumberedFile& nf : depth) {
    ListedFrame f;
    f.id = nf.id;
    f.name = nf.stem;
    f.depth_path = nf.path;
    const std::size_t idx = std::size_t(nf.id);
    f.K.fx = K[0];
    f.K.fy = K[4];
    f.K.cx = K[6];
    f.K.cy = K[7];
    if (per_frame_K && idx < per_frame_K->size()) {
      const json& e = (*per_frame_K)[idx];
      const std::string key = "perFrameIntrinsicCoeffs[" + std::to_string(idx) + "]";
      if (!e.is_array() || e.size() != 4) type_error(meta_path, key, "an array of 4 numbers [fx, fy, cx, cy]");
      double v[4];
      for (int k = 0; k < 4; ++k) {
        if (!e[k].is_number()) type_error(meta_path, key, "an array of 4 numbers [fx, fy, cx, cy]");
        v[k] = e[k].get<double>();
      }
      if (!(v[0] > 0) || !(v[1] > 0) || !(v[2] > 0) || !(v[3] > 0) || !std::isfinite(v[0] + v[1] + v[2] + v[3]))
        type_error(meta_path, key, "positive finite [fx, fy, cx, cy]");
      f.K.fx = v[0], f.K.fy = v[1], f.K.cx = v[2], f.K.cy = v[3];
    }
    if (timestamps && idx < timestamps->size()) {
      const std::string key = "frameTimestamps[" + std::to_string(idx) + "]";
      f.timestamp_s = number_or_null((*timestamps)[idx], meta_path, key, "a number (seconds)");
    }
    if (idx >= poses.size()) {
      f.skip = SkipReason::missing_pose;
    } else {
      const json& p = poses[idx];
      const std::string key = "poses[" + std::to_string(idx) + "]";
      const char* expected = "an array of 7 numbers [qx, qy, qz, qw, tx, ty, tz]";
      if (!p.is_array() || p.size() != 7) type_error(meta_path, key, expected);
      double v[7];
      for (int k = 0; k < 7; ++k) v[k] = number_or_null(p[k], meta_path, key, expected);
      PoseResult r = pose_from_quaternion(v[0], v[1], v[2], v[3], v[4], v[5], v[6]);
      f.T_world_camera = gl_to_cv(r.T);
      f.skip = r.bad;
    }
    d.frames.push_back(std::move(f));
  }
}

}  // namespace scanforge::capture_detail
