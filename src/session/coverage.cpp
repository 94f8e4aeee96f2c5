// Coverage arithmetic of the scan session and the finish gate.
//
// The paper tracks which directions around the object the camera has seen and allows "finish"
// only when every sector is covered. Sectors are numbered from the first frame that counted
// (sector 1 is centred on it), so "sectors 7-9 not yet seen" reads as "the far side from where
// you started" whatever the box's yaw; the wrap-around at 360 degrees is handled by reducing
// the bearing difference into [0, 2 pi) before the division, never by comparing raw angles.
// Elevation bands are an addition: an orbit at one height leaves the top or the underside of
// overhangs unseen, and the session reports that (the gate requires it only when asked).
// The box helpers (world bounds, --box conversion) live here too: plain geometry of ScanBox.
#include <algorithm>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "scanforge/error.hpp"
#include "scanforge/session.hpp"
#include "session/session_internal.hpp"

namespace scanforge {
namespace {
constexpr double kPi = 3.14159265358979323846;

std::string fmt_deg(double d) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", d);
  return buf;
}
}  // namespace

Box3d world_bounds(const ScanBox& box) {
  const double inf = std::numeric_limits<double>::infinity();
  Box3d b{{inf, inf, inf}, {-inf, -inf, -inf}};
  for (int c = 0; c < 8; ++c) {
    Vec3d p{(c & 1 ? 0.5 : -0.5) * box.size_m.x, (c & 2 ? 0.5 : -0.5) * box.size_m.y, c & 4 ? box.size_m.z : 0.0};
    Vec3d w = box.T_world_box * p;
    for (int a = 0; a < 3; ++a) {
      b.min[a] = std::min(b.min[a], w[a]);
      b.max[a] = std::max(b.max[a], w[a]);
    }
  }
  return b;
}

ScanBox scan_box_from_world_aabb(const Box3d& b, const Vec3d& up_world) {
  for (int a = 0; a < 3; ++a)
    if (!std::isfinite(b.min[a]) || !std::isfinite(b.max[a]) || !(b.max[a] > b.min[a]))
      throw Error(ErrorKind::invalid_input, "--box: the box is empty or not finite (each max must exceed its min)");
  int a = 0;
  for (int k = 1; k < 3; ++k)
    if (std::fabs(up_world[k]) > std::fabs(up_world[a])) a = k;
  const double s = up_world[a] >= 0 ? 1.0 : -1.0;
  const int ax = (a + 1) % 3, ay = (a + 2) % 3;
  Vec3d ez, ex, ey;
  ez[a] = s;
  ex[ax] = 1;
  ey = cross(ez, ex);  // = s * e_ay
  ScanBox box;
  box.T_world_box.R = session_detail::from_columns(ex, ey, ez);
  Vec3d origin;
  origin[ax] = 0.5 * (b.min[ax] + b.max[ax]);
  origin[ay] = 0.5 * (b.min[ay] + b.max[ay]);
  origin[a] = s > 0 ? b.min[a] : b.max[a];
  box.T_world_box.t = origin;
  const Vec3d size = b.size();
  box.size_m = {size[ax], size[ay], size[a]};
  return box;
}

bool contains(const ScanBox& box, const Vec3d& p_world, double tol) {
  const Vec3d p = box.T_world_box.inverse() * p_world;
  return std::fabs(p.x) <= 0.5 * box.size_m.x + tol && std::fabs(p.y) <= 0.5 * box.size_m.y + tol &&
         p.z >= -tol && p.z <= box.size_m.z + tol;
}

int sector_of_bearing(double bearing_rad, double origin_rad, int sectors) {
  if (sectors < 1) return 0;
  const double width = 2 * kPi / sectors;
  double x = std::fmod(bearing_rad - origin_rad + 0.5 * width, 2 * kPi);
  if (x < 0) x += 2 * kPi;
  int k = int(std::floor(x / width));
  return std::clamp(k, 0, sectors - 1);
}

int band_of_elevation(double elevation_deg, const std::vector<double>& edges_deg) {
  int b = 0;
  for (double e : edges_deg)
    if (elevation_deg >= e) ++b;
  return b;
}

std::string format_sector_runs(const std::vector<int>& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size();) {
    std::size_t j = i;
    while (j + 1 < s.size() && s[j + 1] == s[j] + 1) ++j;
    if (!out.empty()) out += ", ";
    out += std::to_string(s[i]);
    if (j > i) {
      out += '-';
      out += std::to_string(s[j]);
    }
    i = j + 1;
  }
  return out;
}

std::string band_name(int band, const std::vector<double>& e) {
  if (e.empty()) return "any elevation";
  if (band <= 0) return "below " + fmt_deg(e.front()) + " deg";
  if (band >= int(e.size())) return "above " + fmt_deg(e.back()) + " deg";
  return fmt_deg(e[std::size_t(band) - 1]) + "-" + fmt_deg(e[std::size_t(band)]) + " deg";
}

std::vector<int> Coverage::missing_sectors(int min_frames_per_sector) const {
  std::vector<int> m;
  for (int k = 0; k < sectors; ++k) {
    int n = k < int(sector_frames.size()) ? sector_frames[std::size_t(k)] : 0;
    if (n < std::max(1, min_frames_per_sector)) m.push_back(k + 1);
  }
  return m;
}

int Coverage::bands_seen() const {
  return int(std::count_if(band_frames.begin(), band_frames.end(), [](int n) { return n > 0; }));
}

GateStatus evaluate_gate(const Coverage& c, int frames, const GateOptions& o) {
  GateStatus g;
  g.missing_sectors = c.missing_sectors(o.min_frames_per_sector);
  g.frames = frames;
  g.frames_needed = o.min_frames;
  g.bands_seen = c.bands_seen();
  g.bands_needed = o.min_bands;
  const bool sectors_ok = g.missing_sectors.empty();
  const bool frames_ok = frames >= o.min_frames;
  const bool bands_ok = o.min_bands <= 1 || g.bands_seen >= o.min_bands;  // 1: any height
  g.open = sectors_ok && frames_ok && bands_ok;

  std::vector<int> seen_bands;
  for (std::size_t b = 0; b < c.band_frames.size(); ++b)
    if (c.band_frames[b] > 0) seen_bands.push_back(int(b));
  std::string heights;
  for (int b : seen_bands) heights += (heights.empty() ? "" : ", ") + band_name(b, c.band_edges_deg);

  if (!g.open) {
    std::string msg;
    if (!sectors_ok) {
      msg = (g.missing_sectors.size() == 1 ? "sector " : "sectors ") + format_sector_runs(g.missing_sectors) +
            " of " + std::to_string(c.sectors) + " not yet seen";
      if (o.min_frames_per_sector > 1)
        msg += " (by " + std::to_string(o.min_frames_per_sector) + " frames each)";
    } else {
      msg = "all " + std::to_string(c.sectors) + " sectors seen";
    }
    msg += "; " + std::to_string(frames) + " of " + std::to_string(o.min_frames) + " frames";
    if (!bands_ok)
      msg += "; " + std::to_string(g.bands_seen) + " of " + std::to_string(o.min_bands) + " elevation bands seen" +
             (heights.empty() ? std::string() : " (" + heights + ")");
    g.message = msg;
  }
  if (bands_ok && g.bands_seen == 1 && c.band_frames.size() > 1)
    g.note = "seen from one height only (" + heights + "): the top or undersides may be incomplete";
  return g;
}

const char* to_string(ScanPhase p) {
  switch (p) {
    case ScanPhase::idle: return "idle";
    case ScanPhase::placing_box: return "placing_box";
    case ScanPhase::scanning: return "scanning";
    case ScanPhase::processing: return "processing";
    case ScanPhase::complete: return "complete";
    case ScanPhase::failed: return "failed";
  }
  return "?";
}

const char* to_string(FrameOutcome o) {
  switch (o) {
    case FrameOutcome::ignored: return "ignored";
    case FrameOutcome::thinned: return "thinned";
    case FrameOutcome::fit: return "fit";
    case FrameOutcome::integrated: return "integrated";
    case FrameOutcome::too_little_of_box: return "too_little_of_box";
  }
  return "?";
}

namespace session_detail {
nlohmann::ordered_json box_json(const ScanBox& b) {
  const auto& R = b.T_world_box.R.m;
  const auto& t = b.T_world_box.t;
  nlohmann::ordered_json j;
  j["T_world_box"] = {{R[0][0], R[0][1], R[0][2], t.x},
                      {R[1][0], R[1][1], R[1][2], t.y},
                      {R[2][0], R[2][1], R[2][2], t.z},
                      {0.0, 0.0, 0.0, 1.0}};
  j["size_m"] = {b.size_m.x, b.size_m.y, b.size_m.z};
  return j;
}
}  // namespace session_detail

std::string to_json(const SessionEvent& e) {
  nlohmann::ordered_json j;
  j["seq"] = e.sequence;
  j["t"] = e.time_s;
  j["from"] = to_string(e.from);
  j["phase"] = to_string(e.state.phase);
  if (e.state.phase == ScanPhase::processing || e.state.phase == ScanPhase::complete)
    j["progress"] = e.state.progress;
  if (e.state.phase == ScanPhase::complete) j["output"] = e.state.output.string();
  if (!e.state.message.empty()) j["message"] = e.state.message;
  if (e.state.box) j["box"] = session_detail::box_json(*e.state.box);
  return j.dump();
}

}  // namespace scanforge
