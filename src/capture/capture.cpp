// open_capture: layout detection, the skip rules common to every layout, and frame streaming.
//
// Users point ScanForge at whatever folder their app exported, so the layout is detected from
// the folder's contents rather than asked for, and every way a folder can be wrong gets its own
// one-line message naming the file. Only poses and metadata are read when the capture is
// opened (plus the first usable depth map, whose size the intrinsics are rescaled to); depth
// maps are then decoded one at a time by next(), so memory stays flat for captures of any
// length. Depth is stored as float metres with 0 for "no reading", whatever the source's
// convention (0, 65535 or NaN).
#include <cmath>
#include <fstream>
#include <string>
#include <utility>

#include "capture/capture_internal.hpp"
#include "image/image_io.hpp"

namespace scanforge {

const char* to_string(SkipReason r) {
  switch (r) {
    case SkipReason::non_finite_pose: return "non_finite_pose";
    case SkipReason::non_rigid_rotation: return "non_rigid_rotation";
    case SkipReason::tracking_not_started: return "tracking_not_started";
    case SkipReason::missing_pose: return "missing_pose";
  }
  return "unknown";
}

namespace capture_detail {
namespace {

std::string size_text(int w, int h) { return std::to_string(w) + "x" + std::to_string(h); }

bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}

/// The colour image beside a depth map: the first of `stem` + .jpg / .jpeg / .png in `dir`.
fs::path colour_file(const fs::path& dir, const std::string& stem) {
  for (const char* ext : {".jpg", ".jpeg", ".png", ".JPG"})
    if (fs::path p = dir / (stem + ext); is_file(p)) return p;
  return {};
}

/// Where each layout keeps a frame's colour image, if it kept one.
fs::path colour_for(const CaptureData& d, const ListedFrame& f) {
  const std::string& layout = d.info.layout;
  const fs::path& depth = f.depth_path;
  const std::string stem = depth.stem().string();
  const fs::path dir = depth.parent_path();
  if (layout == "stray") {
    if (fs::path p = colour_file(d.info.root / "rgb", stem); !p.empty()) return p;
    return colour_file(d.info.root / "color", stem);
  }
  if (layout == "record3d") return colour_file(d.info.root / "rgb", stem);
  if (layout == "7scenes") {
    const std::string name = depth.filename().string();
    const std::string suffix = ".depth.png";
    if (name.size() <= suffix.size()) return {};
    return colour_file(dir, name.substr(0, name.size() - suffix.size()) + ".color");
  }
  if (layout == "redwood") {
    if (fs::path p = colour_file(dir.parent_path() / "color", stem); !p.empty()) return p;
    return colour_file(dir.parent_path() / "rgb", stem);
  }
  if (layout == "polycam") return colour_file(dir.parent_path() / "images", stem);
  if (layout == "scanner3d") {
    const std::string prefix = "depth_";
    return stem.rfind(prefix, 0) == 0 ? colour_file(dir, "frame_" + stem.substr(prefix.size())) : fs::path{};
  }
  if (layout == "arkitscenes") return colour_file(dir.parent_path() / "lowres_wide", stem);
  return {};
}

void attach_colour(CaptureData& d) {
  d.info.frames_with_color = 0;
  for (ListedFrame& f : d.frames) {
    if (f.skip) continue;
    f.color_path = colour_for(d, f);
    if (!f.color_path.empty()) ++d.info.frames_with_color;
  }
  d.info.color_note.clear();
  if (d.info.frames_with_color == 0 && d.info.layout == "stray" && is_file(d.info.root / "rgb.mp4"))
    d.info.color_note = (d.info.root / "rgb.mp4").string() +
                        " is a video; ScanForge reads colour from still images: extract its frames beside the "
                        "depth maps with `mkdir rgb && ffmpeg -i rgb.mp4 -start_number 0 -q:v 2 rgb/%06d.jpg` "
                        "in the capture folder";
}

void finalize(CaptureData& d, const Limits& limits) {
  mark_tracking_not_started(d.frames);
  CaptureInfo& info = d.info;
  info.frames_listed = d.frames.size();
  info.frames_usable = 0;
  info.skipped.clear();
  info.first_skipped.clear();
  const ListedFrame* first = nullptr;
  for (const ListedFrame& f : d.frames) {
    if (f.skip) {
      if (info.skipped[*f.skip]++ == 0) info.first_skipped[*f.skip] = f.name;
    } else {
      ++info.frames_usable;
      if (!first) first = &f;
    }
  }
  if (!first) {
    std::string reasons;
    for (auto& [reason, n] : info.skipped) {
      if (!reasons.empty()) reasons += ", ";
      reasons += std::string(to_string(reason)) + ": " + std::to_string(n) + " from frame " + info.first_skipped[reason];
    }
    throw Error(ErrorKind::invalid_input, info.root.string() + ": no usable frame: " +
                                              std::to_string(info.frames_listed) + " frames listed, all skipped (" +
                                              reasons + ")");
  }

  // The first usable depth map fixes the capture's depth size (never hard-coded per layout).
  if (d.format == DepthFormat::png_u16_mm) {
    auto img = image::read_png_u16(first->depth_path, limits);
    info.depth_width = img.width;
    info.depth_height = img.height;
  } else {
    auto img = image::read_exr_depth(first->depth_path, limits);
    info.depth_width = img.width;
    info.depth_height = img.height;
  }
  if (d.metadata_depth_size &&
      (d.metadata_depth_size->first != info.depth_width || d.metadata_depth_size->second != info.depth_height))
    throw Error(ErrorKind::invalid_input,
                first->depth_path.string() + ": wrong image size: " + size_text(info.depth_width, info.depth_height) +
                    ", but " + d.metadata_path.string() + " says the depth maps are " +
                    size_text(d.metadata_depth_size->first, d.metadata_depth_size->second) + " (dw x dh)");

  const double sx = d.source_width > 0 ? info.depth_width / d.source_width : 1.0;
  const double sy = d.source_height > 0 ? info.depth_height / d.source_height : 1.0;
  // Depth maps are the image scaled down (256x192 from 1920x1440, 1024x768...): both axes by the
  // same factor. Differing factors mean a rotated or mismatched image; 2% allows for sizes
  // rounded to whole pixels.
  if (!d.source_size_path.empty() && std::abs(sx / sy - 1.0) > 0.02)
    throw Error(ErrorKind::invalid_input,
                first->depth_path.string() + ": wrong image size: the depth map is " +
                    size_text(info.depth_width, info.depth_height) + ", but the intrinsics refer to a " +
                    size_text(int(d.source_width), int(d.source_height)) + " image (" + d.source_size_path.string() +
                    ") of another aspect ratio: they cannot be rescaled to the depth map");
  attach_colour(d);
  for (ListedFrame& f : d.frames) {
    f.K.fx *= sx;
    f.K.cx *= sx;
    f.K.fy *= sy;
    f.K.cy *= sy;
    f.K.width = info.depth_width;
    f.K.height = info.depth_height;
  }
}

}  // namespace

void note_source_size(CaptureData& d, int width, int height, const fs::path& from) {
  if (d.source_size_path.empty()) {
    d.source_width = width;
    d.source_height = height;
    d.source_size_path = from;
  } else if (width != d.source_width || height != d.source_height) {
    throw Error(ErrorKind::invalid_input,
                from.string() + ": wrong image size: " + size_text(width, height) + ", but " +
                    d.source_size_path.string() + " is " + size_text(int(d.source_width), int(d.source_height)) +
                    ": one capture's frames must share one image size");
  }
}

namespace {

class FolderSource final : public CaptureSource {
 public:
  FolderSource(CaptureData data, const CaptureOptions& options)
      : d_(std::move(data)), limits_(options.limits), scale_override_(options.depth_scale_override) {
    for (std::size_t i = 0; i < d_.frames.size(); ++i)
      if (!d_.frames[i].skip) usable_.push_back(i);
  }

  const CaptureInfo& info() const override { return d_.info; }

  void rewind() override { cursor_ = 0; }

  bool next_with_color(Frame& out) override {
    while (cursor_ < usable_.size() && d_.frames[usable_[cursor_]].color_path.empty()) ++cursor_;
    return next(out);
  }

  bool next(Frame& out) override {
    if (cursor_ >= usable_.size()) return false;
    const std::size_t listed_index = usable_[cursor_];
    // Advance first: after a corrupt frame throws, the following call moves on to the next one.
    ++cursor_;
    const ListedFrame& f = d_.frames[listed_index];
    const int W = d_.info.depth_width, H = d_.info.depth_height;
    const std::size_t n = std::size_t(W) * std::size_t(H);

    if (d_.format == DepthFormat::png_u16_mm) {
      image::ImageU16 img = image::read_png_u16(f.depth_path, limits_);
      check_size(f.depth_path, img.width, img.height);
      const double scale = scale_override_ > 0 ? scale_override_ : 0.001;
      const bool drop_max = d_.png_65535_invalid;
      out.depth_m.resize(n);
      for (std::size_t i = 0; i < n; ++i) {
        const std::uint16_t v = img.pixels[i];
        out.depth_m[i] = (v == 0 || (drop_max && v == 65535)) ? 0.0f : float(double(v) * scale);
      }
    } else {
      image::ImageF32 img = image::read_exr_depth(f.depth_path, limits_);
      check_size(f.depth_path, img.width, img.height);
      const double scale = scale_override_ > 0 ? scale_override_ : 1.0;
      out.depth_m.resize(n);
      for (std::size_t i = 0; i < n; ++i) {
        const float v = img.pixels[i];
        out.depth_m[i] = (std::isfinite(v) && v > 0) ? (scale == 1.0 ? v : float(double(v) * scale)) : 0.0f;
        if (!std::isfinite(out.depth_m[i])) out.depth_m[i] = 0.0f;
      }
    }

    if (!f.confidence_path.empty()) {
      image::ImageU8 c = image::read_png_u8(f.confidence_path, limits_);
      if (c.width != W || c.height != H)
        throw Error(ErrorKind::invalid_input, f.confidence_path.string() + ": wrong image size: confidence map is " +
                                                  size_text(c.width, c.height) + ", its depth map is " +
                                                  size_text(W, H));
      // ARKit's 0/1/2 is stored as is; a 0..255 scale (0/127/255) is mapped to thirds.
      std::uint8_t vmax = 0;
      for (std::uint8_t v : c.pixels) vmax = v > vmax ? v : vmax;
      out.confidence.resize(n);
      for (std::size_t i = 0; i < n; ++i) {
        const std::uint8_t v = c.pixels[i];
        out.confidence[i] = vmax <= 2 ? v : (v < 85 ? 0 : (v < 170 ? 1 : 2));
      }
    } else {
      out.confidence.clear();
    }

    out.index = listed_index;
    out.name = f.name;
    out.timestamp_s = f.timestamp_s;
    out.width = W;
    out.height = H;
    out.K = f.K;
    out.T_world_camera = f.T_world_camera;
    out.color_path = f.color_path;
    return true;
  }

 private:
  void check_size(const fs::path& path, int w, int h) const {
    if (w != d_.info.depth_width || h != d_.info.depth_height)
      throw Error(ErrorKind::invalid_input,
                  path.string() + ": wrong image size: " + size_text(w, h) + ", expected " +
                      size_text(d_.info.depth_width, d_.info.depth_height) + " like the capture's first depth map");
  }

  CaptureData d_;
  Limits limits_;
  double scale_override_;
  std::vector<std::size_t> usable_;
  std::size_t cursor_ = 0;
};

struct FolderScan {
  bool depth_dir = false, depth_exr = false, depth_png = false, depth_npy = false;
  bool metadata_json = false, odometry_csv = false, camera_matrix_csv = false, confidence_dir = false;
  bool frames_7s = false, markers_7s = false;
  bool polycam = false, arkitscenes = false, scanner3d = false;
};

bool ends_with(const std::string& s, std::string_view suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

void scan_7s_dir(const fs::path& dir, FolderScan& s) {
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    if (n.rfind("frame-", 0) != 0) continue;
    if (ends_with(n, ".depth.png")) s.frames_7s = true;
    if (ends_with(n, ".pose.txt") || ends_with(n, ".color.jpg") || ends_with(n, ".color.png")) s.markers_7s = true;
    if (s.frames_7s) return;
  }
}

// 3D Scanner App exports keep depth_NNNNN.png and frame_NNNNN.json in the folder itself.
void scan_scanner3d_dir(const fs::path& dir, FolderScan& s) {
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end && !s.scanner3d; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    s.scanner3d = (n.rfind("depth_", 0) == 0 && ends_with(n, ".png")) ||
                  (n.rfind("frame_", 0) == 0 && ends_with(n, ".json"));
  }
}

FolderScan scan_folder(const fs::path& folder) {
  FolderScan s;
  std::error_code ec;
  auto exists = [&](const char* name) { return fs::exists(folder / name, ec); };
  s.metadata_json = exists("metadata.json");
  s.odometry_csv = exists("odometry.csv");
  s.camera_matrix_csv = exists("camera_matrix.csv");
  s.confidence_dir = fs::is_directory(folder / "confidence", ec);
  s.markers_7s = exists("camera-intrinsics.txt");
  const fs::path depth = folder / "depth";
  s.depth_dir = fs::is_directory(depth, ec);
  if (s.depth_dir) {
    for (fs::directory_iterator it(depth, ec), end; !ec && it != end; it.increment(ec)) {
      const std::string n = it->path().filename().string();
      if (ends_with(n, ".exr")) s.depth_exr = true;
      else if (ends_with(n, ".png")) s.depth_png = true;
      else if (ends_with(n, ".npy")) s.depth_npy = true;
      if (s.depth_exr && s.depth_png) break;
    }
  }
  s.polycam = fs::is_directory(folder / "keyframes", ec);
  s.arkitscenes = fs::is_directory(folder / "lowres_depth", ec) || exists("lowres_wide.traj");
  scan_7s_dir(folder, s);
  scan_scanner3d_dir(folder, s);
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end && !s.frames_7s; it.increment(ec)) {
    std::error_code ec2;
    if (it->path().filename().string().rfind("seq-", 0) == 0 && it->is_directory(ec2)) {
      s.markers_7s = true;
      scan_7s_dir(it->path(), s);
    }
  }
  return s;
}

}  // namespace
}  // namespace capture_detail

namespace {

/// Why `path` (a file, not a folder) cannot be opened as a capture, and what to pass instead:
/// archives are recognised by their first bytes (a ZIP) and Record3D's .r3d by its name.
std::string not_a_folder_message(const std::filesystem::path& path) {
  const std::string expected =
      "expected the folder a capture app exported (Stray Scanner, Record3D EXR export, 7-Scenes/3DMatch, Redwood, "
      "Polycam, 3D Scanner App, ARKitScenes)";
  if (capture_detail::ascii_lower(path.extension().string()) == ".r3d")
    return path.string() +
           ": a Record3D .r3d archive, which ScanForge does not read (its depth maps are LZFSE-compressed); export "
           "the recording from Record3D as \"EXR + JPG\" and pass that folder (depth/*.exr and metadata.json)";
  char magic[4] = {0, 0, 0, 0};
  std::ifstream in(path, std::ios::binary);
  in.read(magic, 4);
  if (in.gcount() == 4 && magic[0] == 'P' && magic[1] == 'K' && magic[2] == 3 && magic[3] == 4)
    return path.string() + ": a ZIP archive, not a folder: unpack it and pass the capture folder inside; " + expected;
  return path.string() + ": not a folder: " + expected;
}

}  // namespace

std::unique_ptr<CaptureSource> open_capture(const std::filesystem::path& folder, const CaptureOptions& options) {
  namespace fs = std::filesystem;
  using namespace capture_detail;
  std::error_code ec;
  if (!fs::exists(folder, ec))
    throw Error(ErrorKind::invalid_input, folder.string() + ": capture folder not found");
  if (!fs::is_directory(folder, ec)) throw Error(ErrorKind::invalid_input, not_a_folder_message(folder));
  const Limits& limits = options.limits;
  const FolderScan s = scan_folder(folder);

  CaptureData d;
  // Polycam (keyframes/), ARKitScenes (lowres_depth/, lowres_wide.traj) and 3D Scanner App
  // (depth_*.png, frame_*.json) are told apart by names no other layout uses, and come first:
  // ARKitScenes' own confidence/ folder would otherwise read as a Stray capture. A folder that
  // also has depth/ is left to the older rules (and keeps their messages).
  if (s.polycam && !s.depth_dir) {
    d = open_polycam(folder, limits);
  } else if (s.arkitscenes && !s.depth_dir) {
    d = open_arkitscenes(folder, limits);
  } else if (s.scanner3d && !s.depth_dir) {
    d = open_scanner3d(folder, limits);
  } else if (s.depth_exr || (s.metadata_json && !s.odometry_csv && !s.camera_matrix_csv)) {
    d = open_record3d(folder, limits);
  } else if (s.odometry_csv || s.camera_matrix_csv || s.confidence_dir) {
    d = open_stray(folder, limits);
  } else if (s.frames_7s || s.markers_7s) {
    d = open_7scenes(folder, limits);
  } else if (auto log = s.depth_png ? find_redwood_log(folder) : std::nullopt) {
    d = open_redwood(folder, *log, limits);
  } else if (!s.depth_png && !s.depth_npy && has_colour_files(folder)) {
    throw_no_depth(folder);
  } else {
    throw Error(ErrorKind::invalid_input,
                folder.string() + ": unknown capture layout: expected Stray Scanner (depth/ + odometry.csv), "
                                  "Record3D (depth/*.exr + metadata.json), 7-Scenes/3DMatch (frame-*.depth.png), Redwood "
                                  "(depth/*.png + trajectory.log), Polycam (keyframes/), 3D Scanner App (depth_*.png + "
                                  "frame_*.json) or ARKitScenes (lowres_depth/ + lowres_wide.traj)");
  }
  finalize(d, limits);
  return std::make_unique<FolderSource>(std::move(d), options);
}

}  // namespace scanforge
