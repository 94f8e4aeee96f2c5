#pragma once
// Internals shared by the mesh readers and writers: in-memory decoding (also the fuzzing entry
// point), text scanning with line numbers, number parsing and byte order.
#include <bit>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <string_view>

#include "scanforge/error.hpp"
#include "scanforge/mesh.hpp"

namespace scanforge::meshio {

/// Decodes a whole mesh file held in memory. `name` is the file name used in error messages.
Mesh decode_mesh(std::string_view bytes, MeshFormat format, const std::string& name, const Limits& limits);

Mesh decode_stl(std::string_view bytes, const std::string& name, const Limits& limits);
Mesh decode_obj(std::string_view bytes, const std::string& name, const Limits& limits);
Mesh decode_ply(std::string_view bytes, const std::string& name, const Limits& limits);
Mesh decode_off(std::string_view bytes, const std::string& name, const Limits& limits);

[[noreturn]] inline void fail(const std::string& name, const std::string& what) {
  throw Error(ErrorKind::invalid_input, name + ": " + what);
}
[[noreturn]] inline void fail_line(const std::string& name, std::size_t line, const std::string& what) {
  throw Error(ErrorKind::invalid_input, name + ":" + std::to_string(line) + ": " + what);
}
[[noreturn]] inline void fail_limit(const std::string& name, const std::string& what, std::size_t limit,
                                    const char* limit_name) {
  std::string flag = limit_name;
  for (char& c : flag)
    if (c == '_') c = '-';
  throw Error(ErrorKind::limit_exceeded, name + ": " + what + ", over the limit of " + std::to_string(limit) +
                                             " (Limits::" + limit_name + "; raise it with --" + flag + ")");
}

inline bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }

/// Splits text into lines (LF or CRLF), counting them from 1.
class LineReader {
 public:
  explicit LineReader(std::string_view data, std::size_t start = 0, std::size_t first_line = 1)
      : data_(data), pos_(start), line_(first_line - 1) {}
  bool next(std::string_view& line) {
    if (pos_ >= data_.size()) return false;
    std::size_t end = data_.find('\n', pos_);
    if (end == std::string_view::npos) end = data_.size();
    line = data_.substr(pos_, end - pos_);
    pos_ = end + 1;
    ++line_;
    return true;
  }
  std::size_t line() const { return line_; }
  std::size_t offset() const { return pos_ < data_.size() ? pos_ : data_.size(); }

 private:
  std::string_view data_;
  std::size_t pos_;
  std::size_t line_;
};

/// Takes the next whitespace-separated token off the front of `s`; false when none is left.
inline bool next_token(std::string_view& s, std::string_view& tok) {
  std::size_t i = 0;
  while (i < s.size() && is_space(s[i])) ++i;
  if (i == s.size()) {
    s = {};
    return false;
  }
  std::size_t j = i;
  while (j < s.size() && !is_space(s[j])) ++j;
  tok = s.substr(i, j - i);
  s.remove_prefix(j);
  return true;
}

inline std::string_view strip_comment(std::string_view line, char mark = '#') {
  std::size_t p = line.find(mark);
  return p == std::string_view::npos ? line : line.substr(0, p);
}

/// Parses a whole token as a float (correctly rounded; underflow gives 0 or a subnormal,
/// overflow gives infinity). False on a syntax error. Callers check std::isfinite.
inline bool parse_float(std::string_view tok, float& out) {
  if (!tok.empty() && tok[0] == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  const char* b = tok.data();
  const char* e = b + tok.size();
  auto [p, ec] = std::from_chars(b, e, out);
  if (ec == std::errc() && p == e) return true;
  if (ec == std::errc::result_out_of_range) {
    double d = 0;
    auto [p2, ec2] = std::from_chars(b, e, d);
    if (p2 != e) return false;
    if (ec2 == std::errc::result_out_of_range) {  // beyond double too: tiny or huge by exponent
      std::size_t epos = tok.find_first_of("eE");
      bool tiny = epos != std::string_view::npos && epos + 1 < tok.size() && tok[epos + 1] == '-';
      d = tiny ? 0.0 : HUGE_VAL;
      if (tok[0] == '-') d = -d;
    }
    out = float(d);  // tiny -> 0 or a subnormal, huge -> infinity
    return true;
  }
  return false;
}

inline bool parse_int(std::string_view tok, long long& out) {
  if (!tok.empty() && tok[0] == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  auto [p, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), out);
  return ec == std::errc() && p == tok.data() + tok.size();
}

inline bool parse_uint64(std::string_view tok, std::uint64_t& out) {
  if (!tok.empty() && tok[0] == '+') tok.remove_prefix(1);
  if (tok.empty()) return false;
  auto [p, ec] = std::from_chars(tok.data(), tok.data() + tok.size(), out);
  return ec == std::errc() && p == tok.data() + tok.size();
}

template <class T>
inline T byteswap_value(T v) {
  unsigned char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  for (std::size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  std::memcpy(&v, b, sizeof(T));
  return v;
}

/// Reads a T stored little endian (or big endian) at p.
template <class T>
inline T load_le(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if constexpr (std::endian::native == std::endian::big) v = byteswap_value(v);
  return v;
}
template <class T>
inline T load_be(const char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  if constexpr (std::endian::native == std::endian::little) v = byteswap_value(v);
  return v;
}
template <class T>
inline void store_le(char* out, T v) {
  if constexpr (std::endian::native == std::endian::big) v = byteswap_value(v);
  std::memcpy(out, &v, sizeof(T));
}
template <class T>
inline void append_le(std::string& out, T v) {
  char b[sizeof(T)];
  store_le(b, v);
  out.append(b, sizeof(T));
}

/// Largest file read_mesh accepts: what the mesh limits could plausibly need.
inline std::size_t max_mesh_file_bytes(const Limits& l) {
  const std::size_t per_element = 256;  // generous bytes per vertex or triangle in any format
  std::size_t n = l.max_mesh_vertices + l.max_mesh_triangles;
  if (n > std::numeric_limits<std::size_t>::max() / per_element - 4096)
    return std::numeric_limits<std::size_t>::max();
  return n * per_element + 4096;
}

}  // namespace scanforge::meshio
