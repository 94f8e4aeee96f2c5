// PLY reader: ascii, binary_little_endian and binary_big_endian.
//
// PLY is self-describing: the header lists elements with counts and typed properties, and the
// body is read by walking that description. We keep vertex x, y, z (any numeric type; nx, ny,
// nz too when all three exist) and the face list "vertex_indices" (or "vertex_index", any
// integer count and index types, polygons fan-triangulated); every other property and element
// is skipped by its declared type. One body walker serves the three encodings through a small
// value-source interface, so validation is written once.
//
// Before anything is allocated, the declared counts are checked against the bytes that follow
// the header (each item needs a minimum number of bytes) and then against the Limits.
#include <array>
#include <vector>

#include "io/file_io.hpp"
#include "mesh/mesh_io_internal.hpp"

namespace scanforge::meshio {
namespace {

enum class PlyType { i8, u8, i16, u16, i32, u32, f32, f64 };

bool ply_type_from_name(std::string_view s, PlyType& t) {
  static const std::pair<std::string_view, PlyType> names[] = {
      {"char", PlyType::i8},    {"int8", PlyType::i8},     {"uchar", PlyType::u8},   {"uint8", PlyType::u8},
      {"short", PlyType::i16},  {"int16", PlyType::i16},   {"ushort", PlyType::u16}, {"uint16", PlyType::u16},
      {"int", PlyType::i32},    {"int32", PlyType::i32},   {"uint", PlyType::u32},   {"uint32", PlyType::u32},
      {"float", PlyType::f32},  {"float32", PlyType::f32}, {"double", PlyType::f64}, {"float64", PlyType::f64}};
  for (const auto& [n, ty] : names)
    if (n == s) {
      t = ty;
      return true;
    }
  return false;
}
std::size_t ply_size(PlyType t) {
  switch (t) {
    case PlyType::i8: case PlyType::u8: return 1;
    case PlyType::i16: case PlyType::u16: return 2;
    case PlyType::i32: case PlyType::u32: case PlyType::f32: return 4;
    case PlyType::f64: return 8;
  }
  return 1;
}
bool ply_is_integer(PlyType t) { return t != PlyType::f32 && t != PlyType::f64; }

struct PlyProperty {
  std::string name;
  bool is_list = false;
  PlyType type = PlyType::f32;        // item type
  PlyType count_type = PlyType::u8;   // lists only
};
struct PlyElement {
  std::string name;
  std::uint64_t count = 0;
  std::vector<PlyProperty> props;
  std::size_t line = 0;
};

enum class Encoding { ascii, little, big };

/// Binary value source: bounds-checked reads in the file's byte order.
class BinarySource {
 public:
  BinarySource(std::string_view body, bool big, const std::string& name) : p_(body.data()), end_(body.data() + body.size()), big_(big), name_(name) {}
  void at(const char* element, std::uint64_t index) {
    element_ = element;
    index_ = index;
  }
  double real(PlyType t) {
    switch (t) {
      case PlyType::i8: return get<std::int8_t>();
      case PlyType::u8: return get<std::uint8_t>();
      case PlyType::i16: return get<std::int16_t>();
      case PlyType::u16: return get<std::uint16_t>();
      case PlyType::i32: return get<std::int32_t>();
      case PlyType::u32: return get<std::uint32_t>();
      case PlyType::f32: return get<float>();
      case PlyType::f64: return get<double>();
    }
    return 0;
  }
  long long integer(PlyType t) { return (long long)real(t); }  // integer types only (checked in the header)
  void skip(PlyType t) {
    need(ply_size(t));
    p_ += ply_size(t);
  }
  [[noreturn]] void error(const std::string& what) const {
    fail(name_, io::printable(element_, 40) + " " + std::to_string(index_) + ": " + what);
  }
  std::string_view rest() const { return {p_, std::size_t(end_ - p_)}; }

 private:
  void need(std::size_t n) {
    if (std::size_t(end_ - p_) < n)
      fail(name_, "file ends inside " + io::printable(element_, 40) + " " + std::to_string(index_) + ": truncated");
  }
  template <class T>
  T get() {
    need(sizeof(T));
    T v = big_ ? load_be<T>(p_) : load_le<T>(p_);
    p_ += sizeof(T);
    return v;
  }
  const char* p_;
  const char* end_;
  bool big_;
  const std::string& name_;
  const char* element_ = "";
  std::uint64_t index_ = 0;
};

/// ASCII value source: whitespace-separated tokens, with line numbers for errors.
class AsciiSource {
 public:
  AsciiSource(std::string_view data, std::size_t start, std::size_t first_line, const std::string& name)
      : lines_(data, start, first_line), name_(name) {}
  void at(const char* element, std::uint64_t index) {
    element_ = element;
    index_ = index;
  }
  double real(PlyType t) {
    std::string_view tok = token();
    if (ply_is_integer(t)) return double(integer_token(tok, t));
    float f;
    if (!parse_float(tok, f)) error("value '" + io::printable(tok, 40) + "' is not a number");
    return f;
  }
  long long integer(PlyType t) { return integer_token(token(), t); }
  void skip(PlyType) { token(); }
  [[noreturn]] void error(const std::string& what) const {
    fail_line(name_, line_no_, io::printable(element_, 40) + " " + std::to_string(index_) + ": " + what);
  }
  /// True when only whitespace is left.
  bool at_end() {
    std::string_view tok;
    if (next_token(rest_, tok)) return false;
    std::string_view line;
    while (lines_.next(line)) {
      line_no_ = lines_.line();
      rest_ = line;
      if (next_token(rest_, tok)) return false;
    }
    return true;
  }
  std::size_t line() const { return line_no_; }

 private:
  std::string_view token() {
    std::string_view tok, line;
    while (!next_token(rest_, tok)) {
      if (!lines_.next(line))
        fail(name_, "file ends inside " + io::printable(element_, 40) + " " + std::to_string(index_) + ": truncated");
      rest_ = line;
      line_no_ = lines_.line();
    }
    return tok;
  }
  long long integer_token(std::string_view tok, PlyType t) {
    long long v;
    if (!parse_int(tok, v)) error("value '" + io::printable(tok, 40) + "' is not an integer");
    long long lo = 0, hi = 0;
    switch (t) {
      case PlyType::i8: lo = -128; hi = 127; break;
      case PlyType::u8: lo = 0; hi = 255; break;
      case PlyType::i16: lo = -32768; hi = 32767; break;
      case PlyType::u16: lo = 0; hi = 65535; break;
      case PlyType::i32: lo = -2147483648LL; hi = 2147483647LL; break;
      case PlyType::u32: lo = 0; hi = 4294967295LL; break;
      default: return v;
    }
    if (v < lo || v > hi) error("value " + std::to_string(v) + " does not fit its declared type");
    return v;
  }
  LineReader lines_;
  std::string_view rest_;
  std::size_t line_no_ = 0;
  const std::string& name_;
  const char* element_ = "";
  std::uint64_t index_ = 0;
};

bool is_face_list(const PlyProperty& p) { return p.is_list && (p.name == "vertex_indices" || p.name == "vertex_index"); }

template <class Source>
void read_body(Source& src, const std::vector<PlyElement>& elements, std::uint64_t nv, Mesh& m,
               const std::string& name, const Limits& limits) {
  std::vector<std::uint32_t> poly;
  for (const PlyElement& el : elements) {
    const bool is_vertex = el.name == "vertex", is_face = el.name == "face";
    // Property index -> x y z nx ny nz red green blue (colours only as uchar, as written here).
    int slot[9] = {-1, -1, -1, -1, -1, -1, -1, -1, -1};
    if (is_vertex) {
      static const char* want[9] = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"};
      for (std::size_t k = 0; k < el.props.size(); ++k)
        for (int w = 0; w < 9; ++w)
          if (!el.props[k].is_list && el.props[k].name == want[w] && (w < 6 || el.props[k].type == PlyType::u8))
            slot[w] = int(k);
    }
    const bool normals = is_vertex && slot[3] >= 0 && slot[4] >= 0 && slot[5] >= 0;
    const bool colors = is_vertex && slot[6] >= 0 && slot[7] >= 0 && slot[8] >= 0;
    if (normals) m.normals.resize(nv);
    if (colors) m.colors.resize(nv);
    for (std::uint64_t i = 0; i < el.count; ++i) {
      src.at(el.name.c_str(), i);
      double v[9] = {0, 0, 0, 0, 0, 0, 0, 0, 0};
      for (std::size_t k = 0; k < el.props.size(); ++k) {
        const PlyProperty& p = el.props[k];
        if (p.is_list) {
          long long n = src.integer(p.count_type);
          if (n < 0) src.error("list '" + io::printable(p.name, 40) + "' has a negative length");
          if (is_face && is_face_list(p)) {
            if (n < 3) src.error("face has " + std::to_string(n) + " vertices; a face needs at least 3");
            poly.clear();
            for (long long c = 0; c < n; ++c) {
              long long idx = src.integer(p.type);
              if (idx < 0 || std::uint64_t(idx) >= nv)
                src.error("vertex index " + std::to_string(idx) + " is out of range (the file has " +
                          std::to_string(nv) + " vertices)");
              poly.push_back(std::uint32_t(idx));
            }
            for (std::size_t c = 1; c + 1 < poly.size(); ++c) {
              if (m.triangles.size() >= limits.max_mesh_triangles)
                fail_limit(name, "PLY holds more than " + std::to_string(limits.max_mesh_triangles) + " triangles",
                           limits.max_mesh_triangles, "max_mesh_triangles");
              m.triangles.push_back({poly[0], poly[c], poly[c + 1]});
            }
          } else {
            for (long long c = 0; c < n; ++c) src.skip(p.type);
          }
          continue;
        }
        int w = -1;
        for (int s = 0; s < 9; ++s)
          if (slot[s] == int(k)) w = s;
        if (w >= 0)
          v[w] = src.real(p.type);
        else
          src.skip(p.type);
      }
      if (is_vertex) {
        Vec3f pos{float(v[0]), float(v[1]), float(v[2])};
        if (!std::isfinite(pos.x) || !std::isfinite(pos.y) || !std::isfinite(pos.z))
          src.error("coordinate is not finite (or out of float range)");
        m.positions[i] = pos;
        if (normals) {
          Vec3f n{float(v[3]), float(v[4]), float(v[5])};
          if (!std::isfinite(n.x) || !std::isfinite(n.y) || !std::isfinite(n.z)) src.error("normal is not finite");
          m.normals[i] = n;
        }
        if (colors) m.colors[i] = {std::uint8_t(v[6]), std::uint8_t(v[7]), std::uint8_t(v[8])};
      }
    }
  }
}

}  // namespace

Mesh decode_ply(std::string_view bytes, const std::string& name, const Limits& limits) {
  LineReader lines(bytes);
  std::string_view line, rest, tok;
  auto trim_cr = [](std::string_view s) {
    while (!s.empty() && (s.back() == '\r' || s.back() == ' ')) s.remove_suffix(1);
    return s;
  };
  if (!lines.next(line) || trim_cr(line) != "ply") fail(name, "not a PLY file: the first line is not 'ply'");
  Encoding enc = Encoding::ascii;
  bool have_format = false, have_end = false;
  std::vector<PlyElement> elements;
  while (lines.next(line)) {
    const std::size_t ln = lines.line();
    rest = line;
    if (!next_token(rest, tok)) continue;
    if (tok == "comment" || tok == "obj_info") continue;
    if (tok == "end_header") {
      have_end = true;
      break;
    }
    if (tok == "format") {
      std::string_view f, version;
      next_token(rest, f);
      next_token(rest, version);
      if (f == "ascii") enc = Encoding::ascii;
      else if (f == "binary_little_endian") enc = Encoding::little;
      else if (f == "binary_big_endian") enc = Encoding::big;
      else fail_line(name, ln, "unknown PLY format '" + io::printable(f, 40) + "'");
      if (version != "1.0") fail_line(name, ln, "unsupported PLY version '" + io::printable(version, 40) + "'");
      have_format = true;
      continue;
    }
    if (tok == "element") {
      PlyElement el;
      std::string_view en, count;
      if (!next_token(rest, en) || !next_token(rest, count))
        fail_line(name, ln, "'element' needs a name and a count");
      el.name = std::string(en);
      if (!parse_uint64(count, el.count))
        fail_line(name, ln, "element count '" + io::printable(count, 40) + "' is not a non-negative integer");
      el.line = ln;
      for (const auto& e : elements)
        if (e.name == el.name) fail_line(name, ln, "element '" + io::printable(el.name, 40) + "' declared twice");
      elements.push_back(std::move(el));
      continue;
    }
    if (tok == "property") {
      if (elements.empty()) fail_line(name, ln, "'property' before any 'element'");
      PlyProperty p;
      std::string_view t1;
      if (!next_token(rest, t1)) fail_line(name, ln, "'property' needs a type and a name");
      if (t1 == "list") {
        std::string_view ct, it;
        p.is_list = true;
        if (!next_token(rest, ct) || !next_token(rest, it))
          fail_line(name, ln, "'property list' needs a count type and an item type");
        if (!ply_type_from_name(ct, p.count_type) || !ply_type_from_name(it, p.type))
          fail_line(name, ln, "unknown PLY type in '" + io::printable(line, 80) + "'");
        if (!ply_is_integer(p.count_type)) fail_line(name, ln, "list count type must be an integer type");
      } else if (!ply_type_from_name(t1, p.type)) {
        fail_line(name, ln, "unknown PLY type '" + io::printable(t1, 40) + "'");
      }
      std::string_view pn;
      if (!next_token(rest, pn)) fail_line(name, ln, "'property' needs a name");
      p.name = std::string(pn);
      if (elements.back().name == "face" && is_face_list(p) && !ply_is_integer(p.type))
        fail_line(name, ln, "face vertex indices must have an integer type");
      elements.back().props.push_back(std::move(p));
      continue;
    }
    fail_line(name, ln, "unknown PLY header line '" + io::printable(trim_cr(line), 60) + "'");
  }
  if (!have_end) fail(name, "PLY header has no 'end_header' line: truncated or not a PLY file");
  if (!have_format) fail(name, "PLY header has no 'format' line");
  const std::size_t header_lines = lines.line();
  const std::size_t body_start = lines.offset();

  const PlyElement* vertex = nullptr;
  for (const auto& e : elements) {
    if (e.name == "vertex") vertex = &e;
    if (e.name == "face") {
      bool has = false;
      for (const auto& p : e.props) has |= is_face_list(p);
      if (!has && e.count > 0) fail_line(name, e.line, "face element has no 'vertex_indices' list");
    }
  }
  if (!vertex) fail(name, "PLY header declares no 'vertex' element");
  {
    bool x = false, y = false, z = false;
    for (const auto& p : vertex->props) {
      x |= !p.is_list && p.name == "x";
      y |= !p.is_list && p.name == "y";
      z |= !p.is_list && p.name == "z";
    }
    if (!(x && y && z)) fail_line(name, vertex->line, "vertex element lacks an x, y or z property");
  }

  // Counts against the bytes that follow the header: every item needs a minimum size.
  const std::uint64_t remaining = bytes.size() - body_start;
  std::uint64_t need = 0;
  for (const auto& e : elements) {
    std::uint64_t item = 0;
    for (const auto& p : e.props) {
      if (enc == Encoding::ascii)
        item += p.is_list ? (e.name == "face" && is_face_list(p) ? 8 : 2) : 2;
      else
        item += p.is_list ? ply_size(p.count_type) + (e.name == "face" && is_face_list(p) ? 3 * ply_size(p.type) : 0)
                          : ply_size(p.type);
    }
    // An element with items but no properties holds nothing, yet reading it would loop
    // `count` times (up to 2^64: a 60-byte file that never finishes).
    if (item == 0) {
      if (e.count > 0)
        fail_line(name, e.line, "element '" + io::printable(e.name, 40) + "' declares " + std::to_string(e.count) +
                                    " items but no properties");
      continue;
    }
    // Ascii: the last item may lack its trailing separator.
    const std::uint64_t slack = enc == Encoding::ascii ? 1 : 0;
    if (e.count > (remaining + slack) / item || need + e.count * item > remaining + slack)
      fail_line(name, e.line, "header declares " + std::to_string(e.count) + " " + io::printable(e.name, 40) + " items, more than the " +
                                  std::to_string(remaining) + " bytes after the header can hold (bad count or truncated file)");
    need += e.count * item;
  }
  if (vertex->count > limits.max_mesh_vertices)
    fail_limit(name, "PLY declares " + std::to_string(vertex->count) + " vertices", limits.max_mesh_vertices,
               "max_mesh_vertices");
  for (const auto& e : elements)
    if (e.name == "face" && e.count > limits.max_mesh_triangles)
      fail_limit(name, "PLY declares " + std::to_string(e.count) + " faces", limits.max_mesh_triangles,
                 "max_mesh_triangles");

  Mesh m;
  const std::uint64_t nv = vertex->count;
  m.positions.resize(nv);
  for (const auto& e : elements)
    if (e.name == "face") m.triangles.reserve(e.count);

  auto trailing_ok = [](std::string_view s) {
    for (char c : s)
      if (!is_space(c) && c != '\n') return false;
    return true;
  };
  if (enc == Encoding::ascii) {
    AsciiSource src(bytes, body_start, header_lines + 1, name);
    read_body(src, elements, nv, m, name, limits);
    if (!src.at_end())
      fail_line(name, src.line(), "unexpected data after the last element the header declares (wrong counts?)");
  } else {
    BinarySource src(bytes.substr(body_start), enc == Encoding::big, name);
    read_body(src, elements, nv, m, name, limits);
    if (!trailing_ok(src.rest()))
      fail(name, std::to_string(src.rest().size()) +
                     " bytes follow the last element the header declares (wrong counts or wrong format?)");
  }
  return m;
}

}  // namespace scanforge::meshio
