// Saved TSDF volumes: a NumPy .npy array of shape (nz, ny, nx, 2) float32 (tsdf, weight), x
// fastest, plus a JSON sidecar holding the geometry (origin_m, voxel_size_m).
//
// .npy is chosen because anyone can open it (numpy.load) and because its layout is exactly our
// in-memory layout, so saving and loading stream the voxel array with no conversion. Loading
// treats the file as hostile: the header dict is parsed with a small literal parser (never
// eval'ed), dtype, order and shape are checked, the volume's size is checked against
// limits.max_volume_bytes and against the file's length before any allocation, and every
// voxel is validated after reading (finite tsdf, finite non-negative weight).
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <oneapi/tbb/blocked_range.h>
#include <oneapi/tbb/parallel_reduce.h>

#include "io/file_io.hpp"
#include "io/json_limited.hpp"
#include "volume/volume_npy_internal.hpp"
#include "scanforge/error.hpp"
#include "scanforge/volume.hpp"

namespace scanforge {
namespace {

namespace fs = std::filesystem;

constexpr char kMagic[] = "\x93NUMPY";
constexpr const char* kSidecarFormat = "scanforge-tsdf-1";

static_assert(std::endian::native == std::endian::little,
              "volume_npy.cpp writes the voxel array as stored in memory ('<f4'): little-endian hosts only");

[[noreturn]] void bad(const fs::path& p, const std::string& what) {
  throw Error(ErrorKind::invalid_input, p.string() + ": " + what);
}

fs::path sidecar_path(const fs::path& npy) {
  fs::path s = npy;
  s.replace_extension(".json");
  return s;
}

// --- The .npy header: a Python dict literal ---------------------------------------------------

struct NpyHeader {
  std::string descr;
  bool fortran_order = false;
  std::vector<long long> shape;
};

class DictParser {
 public:
  DictParser(std::string_view s, const fs::path& path) : s_(s), path_(path) {}

  NpyHeader parse() {
    NpyHeader h;
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (true) {
      skip_ws();
      if (peek() == '}') {
        ++i_;
        break;
      }
      std::string key = string_literal();
      expect(':');
      skip_ws();
      if (key == "descr") {
        if (have_descr) fail("key 'descr' appears twice");
        h.descr = string_literal();
        have_descr = true;
      } else if (key == "fortran_order") {
        if (have_order) fail("key 'fortran_order' appears twice");
        h.fortran_order = boolean();
        have_order = true;
      } else if (key == "shape") {
        if (have_shape) fail("key 'shape' appears twice");
        h.shape = int_tuple();
        have_shape = true;
      } else {
        fail("unexpected key '" + io::printable(key, 40) + "'");
      }
      skip_ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      if (peek() == '}') {
        ++i_;
        break;
      }
      fail("expected ',' or '}'");
    }
    skip_ws();
    if (i_ != s_.size()) fail("unexpected text after the dict");
    if (!have_descr || !have_order || !have_shape)
      fail("the dict needs the keys 'descr', 'fortran_order' and 'shape'");
    return h;
  }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    bad(path_, "bad .npy header dict: " + what + " (at character " + std::to_string(i_) + ")");
  }
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void skip_ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r')) ++i_;
  }
  void expect(char c) {
    skip_ws();
    if (peek() != c) fail(std::string("expected '") + c + "'");
    ++i_;
  }
  std::string string_literal() {
    skip_ws();
    char q = peek();
    if (q != '\'' && q != '"') fail("expected a quoted string");
    ++i_;
    std::size_t end = s_.find(q, i_);
    if (end == std::string_view::npos) fail("unterminated string");
    std::string out(s_.substr(i_, end - i_));
    i_ = end + 1;
    return out;
  }
  bool boolean() {
    if (s_.substr(i_, 4) == "True") {
      i_ += 4;
      return true;
    }
    if (s_.substr(i_, 5) == "False") {
      i_ += 5;
      return false;
    }
    fail("expected True or False");
  }
  long long integer() {
    skip_ws();
    std::size_t start = i_;
    if (peek() == '-' || peek() == '+') ++i_;
    while (i_ < s_.size() && s_[i_] >= '0' && s_[i_] <= '9') ++i_;
    if (i_ == start || (i_ == start + 1 && (s_[start] == '-' || s_[start] == '+'))) fail("expected an integer");
    std::string digits(s_.substr(start, i_ - start));
    if (peek() == 'L') ++i_;  // Python 2 longs, as in headers written by old NumPy: (2L, 3L)
    if (i_ - start > 18) fail("dimension " + io::printable(digits, 40) + " is too large");
    return std::stoll(digits);
  }
  std::vector<long long> int_tuple() {
    expect('(');
    std::vector<long long> out;
    while (true) {
      skip_ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      out.push_back(integer());
      if (out.size() > 32) fail("shape has too many dimensions");
      skip_ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      if (peek() == ')') {
        ++i_;
        break;
      }
      fail("expected ',' or ')' in the shape");
    }
    return out;
  }

  std::string_view s_;
  std::size_t i_ = 0;
  const fs::path& path_;
};

std::string shape_text(const std::vector<long long>& s) {
  std::string t = "(";
  for (std::size_t i = 0; i < s.size(); ++i) t += (i ? ", " : "") + std::to_string(s[i]);
  return t + (s.size() == 1 ? ",)" : ")");
}

// --- The sidecar -------------------------------------------------------------------------------

struct Sidecar {
  Vec3d origin_m;
  double voxel_size_m = 0;
  // Optional block maps (TsdfVolume::touched_blocks / free_blocks) as hex bitmaps: nibble k
  // holds blocks 4k..4k+3, lowest bit first. Without them every block counts as touched and
  // none as seen empty.
  std::string touched_hex, free_hex;
};

std::string blocks_to_hex(const std::vector<std::uint8_t>& b) {
  static const char* digits = "0123456789abcdef";
  std::string out((b.size() + 3) / 4, '0');
  for (std::size_t i = 0; i < b.size(); ++i)
    if (b[i]) out[i / 4] = digits[(std::strchr(digits, out[i / 4]) - digits) | (1 << (i % 4))];
  return out;
}

void hex_to_blocks(const std::string& hex, std::vector<std::uint8_t>& b, const fs::path& p, const char* key) {
  if (hex.size() != (b.size() + 3) / 4)
    bad(p, std::string("\"") + key + "\" has " + std::to_string(hex.size()) + " hex digits, expected " +
               std::to_string((b.size() + 3) / 4) + " for this volume's blocks");
  for (std::size_t i = 0; i < b.size(); ++i) {
    const char c = hex[i / 4];
    int v;
    if (c >= '0' && c <= '9') v = c - '0';
    else if (c >= 'a' && c <= 'f') v = c - 'a' + 10;
    else bad(p, std::string("\"") + key + "\" must be a string of hex digits 0-9a-f");
    b[i] = std::uint8_t((v >> (i % 4)) & 1);
  }
}

Sidecar parse_sidecar(std::string_view text, const fs::path& p, const Limits& limits) {
  nlohmann::json j;
  try {
    j = io::parse_json_limited(text, p, limits);
  } catch (const nlohmann::json::exception& e) {
    bad(p, std::string("not valid JSON: ") + io::printable(e.what(), 200));
  }
  if (!j.is_object()) bad(p, "expected a JSON object with origin_m and voxel_size_m");
  if (j.contains("format") && (!j["format"].is_string() || j["format"].get<std::string>() != kSidecarFormat))
    bad(p, std::string("\"format\" must be \"") + kSidecarFormat + "\"");
  if (!j.contains("origin_m")) bad(p, "missing key \"origin_m\" ([x, y, z] in metres)");
  if (!j.contains("voxel_size_m")) bad(p, "missing key \"voxel_size_m\" (metres)");
  const auto& o = j["origin_m"];
  if (!o.is_array() || o.size() != 3) bad(p, "\"origin_m\" must be an array of three numbers");
  Sidecar s;
  for (int a = 0; a < 3; ++a) {
    if (!o[a].is_number()) bad(p, "\"origin_m\" must be an array of three numbers");
    s.origin_m[a] = o[a].get<double>();
    if (!std::isfinite(s.origin_m[a])) bad(p, "\"origin_m\" must be finite");
  }
  const auto& v = j["voxel_size_m"];
  if (!v.is_number()) bad(p, "\"voxel_size_m\" must be a number");
  s.voxel_size_m = v.get<double>();
  if (!std::isfinite(s.voxel_size_m) || !(s.voxel_size_m > 0))
    bad(p, "\"voxel_size_m\" must be a positive finite number of metres");
  for (const char* key : {"touched_blocks_hex", "free_blocks_hex"}) {
    if (!j.contains(key)) continue;
    if (!j[key].is_string()) bad(p, std::string("\"") + key + "\" must be a string of hex digits");
    (std::string(key) == "touched_blocks_hex" ? s.touched_hex : s.free_hex) = j[key].get<std::string>();
  }
  return s;
}

/// Largest sidecar accepted (four numbers, a name and two block bitmaps of a quarter byte a block).
std::size_t max_sidecar_bytes(const Limits& limits) {
  return std::min<std::size_t>(limits.max_text_bytes, std::size_t(64) << 20);
}

Sidecar read_sidecar(const fs::path& npy, const Limits& limits) {
  const fs::path p = sidecar_path(npy);
  std::error_code ec;
  if (!fs::exists(p, ec))
    bad(p, "missing: a saved volume needs its sidecar JSON beside " + npy.filename().string() +
               " (origin_m, voxel_size_m)");
  return parse_sidecar(io::read_file(p, max_sidecar_bytes(limits)), p, limits);
}

/// What the .npy header says, checked against the limits and the file's size.
struct NpyLayout {
  std::uint64_t nx = 0, ny = 0, nz = 0;
  std::uint64_t data_start = 0, data_bytes = 0;
};

/// Largest prefix parse_npy_header can need: magic, version, length and the longest dict.
constexpr std::size_t kMaxNpyPrefix = 12 + (std::size_t(1) << 20);

/// `head` holds the file's first min(file_size, kMaxNpyPrefix) bytes.
NpyLayout parse_npy_header(std::string_view head, std::uint64_t file_size, const fs::path& p, const Limits& limits) {
  if (file_size < 10 || head.size() < 10) bad(p, "too short for a .npy file");
  const char* pre = head.data();
  if (std::memcmp(pre, kMagic, 6) != 0) bad(p, "not a .npy file (bad magic; expected \\x93NUMPY)");
  const int major = (unsigned char)pre[6], minor = (unsigned char)pre[7];
  std::uint64_t header_len = 0, prefix = 0;
  if (major == 1) {
    header_len = (unsigned char)pre[8] | (std::uint64_t((unsigned char)pre[9]) << 8);
    prefix = 10;
  } else if (major == 2 || major == 3) {
    if (file_size < 12 || head.size() < 12) bad(p, "too short for a .npy version 2/3 header");
    header_len = std::uint64_t((unsigned char)pre[8]) | std::uint64_t((unsigned char)pre[9]) << 8 |
                 std::uint64_t((unsigned char)pre[10]) << 16 | std::uint64_t((unsigned char)pre[11]) << 24;
    prefix = 12;
  } else {
    bad(p, "unsupported .npy version " + std::to_string(major) + "." + std::to_string(minor));
  }
  if (minor != 0) bad(p, "unsupported .npy version " + std::to_string(major) + "." + std::to_string(minor));
  if (header_len > (std::uint64_t(1) << 20)) bad(p, "bad .npy header: length " + std::to_string(header_len) + " is absurd");
  if (prefix + header_len > file_size || prefix + header_len > head.size())
    bad(p, "truncated: the file ends inside the .npy header");
  std::string_view dict = head.substr(prefix, header_len);
  if (dict.find('\0') != std::string_view::npos) bad(p, "bad .npy header: contains a NUL byte");

  NpyHeader h = DictParser(dict, p).parse();
  if (h.descr != "<f4")
    bad(p, "dtype '" + io::printable(h.descr, 20) + "' is not supported: a saved volume is little-endian float32 ('<f4')");
  if (h.fortran_order) bad(p, "fortran_order True is not supported: a saved volume is C order (x fastest)");
  if (h.shape.size() != 4 || h.shape[3] != 2)
    bad(p, "shape " + shape_text(h.shape) + " is not (nz, ny, nx, 2)");
  for (int a = 0; a < 3; ++a)
    if (h.shape[a] <= 0) bad(p, "shape " + shape_text(h.shape) + " has a non-positive dimension");
  for (int a = 0; a < 3; ++a)
    if (h.shape[a] > std::numeric_limits<int>::max())
      bad(p, "shape " + shape_text(h.shape) + " has a dimension too large to index");
  NpyLayout out;
  out.nz = h.shape[0], out.ny = h.shape[1], out.nx = h.shape[2];
  // Size in bytes without overflow: each factor < 2^31, so check step by step.
  constexpr std::uint64_t kMax = std::numeric_limits<std::uint64_t>::max();
  std::uint64_t voxels = out.nx;
  if (out.ny > kMax / voxels) bad(p, "shape " + shape_text(h.shape) + " overflows");
  voxels *= out.ny;
  if (out.nz > kMax / voxels) bad(p, "shape " + shape_text(h.shape) + " overflows");
  voxels *= out.nz;
  if (voxels > kMax / sizeof(Voxel) || voxels > std::numeric_limits<std::size_t>::max() / sizeof(Voxel))
    bad(p, "shape " + shape_text(h.shape) + " overflows");
  const std::uint64_t bytes = voxels * sizeof(Voxel);
  const std::size_t budget = limits.max_volume_bytes ? limits.max_volume_bytes : default_limits().max_volume_bytes;
  if (bytes > budget)
    throw Error(ErrorKind::limit_exceeded,
                p.string() + ": the volume " + shape_text(h.shape) + " needs " + std::to_string(bytes) +
                    " bytes, over the memory budget of " + std::to_string(budget) + " bytes; raise --max-memory");
  out.data_start = prefix + header_len;
  if (file_size - out.data_start != bytes)
    bad(p, std::string(file_size - out.data_start < bytes ? "truncated" : "trailing bytes") + ": shape " +
               shape_text(h.shape) + " needs " + std::to_string(bytes) + " data bytes but the file holds " +
               std::to_string(file_size - out.data_start));
  out.data_bytes = bytes;
  return out;
}

TsdfVolume make_volume(const NpyLayout& L, const Sidecar& side) {
  VolumeGeometry g;
  g.nx = int(L.nx);
  g.ny = int(L.ny);
  g.nz = int(L.nz);
  g.origin_m = side.origin_m;
  g.voxel_size_m = side.voxel_size_m;
  return TsdfVolume(g, TsdfVolume::Uninitialized{});  // every voxel is read next
}

/// Restores the block maps from the sidecar (after validate_voxels marked every block touched).
void apply_block_maps(TsdfVolume& vol, const Sidecar& side, const fs::path& sidecar) {
  if (!side.touched_hex.empty()) hex_to_blocks(side.touched_hex, vol.touched_blocks(), sidecar, "touched_blocks_hex");
  if (!side.free_hex.empty()) hex_to_blocks(side.free_hex, vol.free_blocks(), sidecar, "free_blocks_hex");
}

/// Every voxel must hold a finite tsdf and a finite, non-negative weight. Checked in parallel;
/// the message names the first bad voxel in storage order whatever the thread count.
void validate_voxels(TsdfVolume& vol, const NpyLayout& L, const fs::path& p) {
  const Voxel* v = vol.data();
  auto ok = [](const Voxel& x) { return std::isfinite(x.tsdf) && std::isfinite(x.weight) && x.weight >= 0.0f; };
  const std::size_t first_bad = tbb::parallel_reduce(
      tbb::blocked_range<std::size_t>(0, vol.size(), std::size_t(1) << 16), vol.size(),
      [&](const tbb::blocked_range<std::size_t>& r, std::size_t found) {
        for (std::size_t i = r.begin(); i != r.end() && i < found; ++i)
          if (!ok(v[i])) return i;
        return found;
      },
      [](std::size_t a, std::size_t b) { return std::min(a, b); });
  if (first_bad < vol.size()) {
    const std::size_t i = first_bad;
    const std::uint64_t nx = L.nx, ny = L.ny;
    const bool tsdf_ok = std::isfinite(v[i].tsdf);
    const std::size_t x = i % nx, y = (i / nx) % ny, z = i / (nx * ny);
    bad(p, std::string(!tsdf_ok ? "tsdf is not finite" : "weight is negative or not finite") + " at voxel (x " +
               std::to_string(x) + ", y " + std::to_string(y) + ", z " + std::to_string(z) + ")");
  }
  vol.mark_all_touched();
}

}  // namespace

void save_volume(const fs::path& npy_path, const TsdfVolume& volume) {
  const VolumeGeometry& g = volume.geometry();
  if (g.nx <= 0 || g.ny <= 0 || g.nz <= 0 || volume.size() != g.voxel_count())
    throw Error(ErrorKind::invalid_input, npy_path.string() + ": cannot save an empty volume");
  if (!std::isfinite(g.voxel_size_m) || !(g.voxel_size_m > 0) || !std::isfinite(g.origin_m.x) ||
      !std::isfinite(g.origin_m.y) || !std::isfinite(g.origin_m.z))
    throw Error(ErrorKind::invalid_input, npy_path.string() + ": cannot save a volume with a non-finite geometry");

  std::string dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (" + std::to_string(g.nz) + ", " +
                     std::to_string(g.ny) + ", " + std::to_string(g.nx) + ", 2), }";
  // Version 1.0: magic (6) + version (2) + uint16 length (2) + dict padded to a multiple of 64.
  std::size_t total = 10 + dict.size() + 1;
  dict.append((64 - total % 64) % 64, ' ');
  dict += '\n';
  std::string header(kMagic, 6);
  header += char(1);
  header += char(0);
  header += char(dict.size() & 0xff);
  header += char((dict.size() >> 8) & 0xff);
  header += dict;

  nlohmann::json side = {{"origin_m", {g.origin_m.x, g.origin_m.y, g.origin_m.z}},
                         {"voxel_size_m", g.voxel_size_m},
                         {"format", kSidecarFormat},
                         {"touched_blocks_hex", blocks_to_hex(volume.touched_blocks())},
                         {"free_blocks_hex", blocks_to_hex(volume.free_blocks())}};
  // One unit: an interrupted or failed save never leaves a new .npy beside an old .json.
  io::OutputTransaction both;
  {
    io::AtomicFile f(npy_path);
    f.write(header);
    f.write(std::string_view(reinterpret_cast<const char*>(volume.data()), volume.size() * sizeof(Voxel)));
    f.commit();
  }
  io::write_file_atomic(sidecar_path(npy_path), side.dump(2) + "\n");
  both.commit();
}

TsdfVolume load_volume(const fs::path& npy_path, const Limits& limits) {
  const fs::path& p = npy_path;
  std::error_code ec;
  if (!fs::exists(p, ec)) bad(p, "file not found");
  if (fs::is_directory(p, ec)) bad(p, "is a folder, expected a .npy file");
  const std::uintmax_t file_size = fs::file_size(p, ec);
  if (ec) bad(p, "cannot determine the file size: " + ec.message());
  std::ifstream in(p, std::ios::binary);
  if (!in) bad(p, "cannot open for reading");

  // The header (bounded), then the data, whose size the header fixed and the limits allowed.
  std::string head(std::size_t(std::min<std::uintmax_t>(file_size, kMaxNpyPrefix)), '\0');
  if (!in.read(head.data(), std::streamsize(head.size()))) bad(p, "read failed (truncated?)");
  const NpyLayout L = parse_npy_header(head, file_size, p, limits);
  const Sidecar side = read_sidecar(p, limits);
  TsdfVolume vol = make_volume(L, side);
  in.clear();
  in.seekg(std::streamoff(L.data_start));
  if (!in.read(reinterpret_cast<char*>(vol.data()), std::streamsize(L.data_bytes))) bad(p, "read failed (truncated?)");
  validate_voxels(vol, L, p);
  apply_block_maps(vol, side, sidecar_path(p));
  return vol;
}

namespace volume_detail {

TsdfVolume decode_volume(std::string_view npy, std::string_view sidecar_json, const fs::path& npy_path,
                         const Limits& limits) {
  const NpyLayout L = parse_npy_header(npy.substr(0, kMaxNpyPrefix), npy.size(), npy_path, limits);
  const fs::path sp = sidecar_path(npy_path);
  if (sidecar_json.size() > max_sidecar_bytes(limits))
    throw Error(ErrorKind::limit_exceeded, sp.string() + ": file is " + std::to_string(sidecar_json.size()) +
                                               " bytes, over the limit of " +
                                               std::to_string(max_sidecar_bytes(limits)) + " bytes for this kind of file");
  const Sidecar side = parse_sidecar(sidecar_json, sp, limits);
  TsdfVolume vol = make_volume(L, side);
  std::memcpy(vol.data(), npy.data() + L.data_start, L.data_bytes);
  validate_voxels(vol, L, npy_path);
  apply_block_maps(vol, side, sp);
  return vol;
}

}  // namespace volume_detail

}  // namespace scanforge
