// Mesh readers for STL, OBJ and OFF (PLY lives in mesh_read_ply.cpp).
//
// Mesh files arrive from anywhere, so every reader treats its input as hostile: each count is
// checked against the bytes that remain (a header cannot make us allocate what the file cannot
// hold) and against the Limits, every index is range-checked, every coordinate must be finite,
// and every failure names the file and, for text formats, the line.
//
// STL stores triangle soup; we weld corners with bitwise-equal coordinates (-0 and +0 count as
// equal) into shared vertices, as slicers do, so that topology can be checked. Vertices are
// numbered in order of first appearance, which makes write -> read an identity for meshes
// whose vertices are distinct and listed in first-use order.
#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <vector>

#include <oneapi/tbb/parallel_sort.h>

#include "io/file_io.hpp"
#include "mesh/mesh_io_internal.hpp"

namespace scanforge {
namespace meshio {
namespace {

std::string tok_str(std::string_view t) { return io::printable(t, 40); }

inline std::uint32_t canonical_bits(float v) {
  if (v == 0.0f) v = 0.0f;
  return std::bit_cast<std::uint32_t>(v);
}

/// Welds triangle-soup corners (3 per triangle) by exact coordinates.
Mesh weld(const std::vector<Vec3f>& corners, const std::string& name, const Limits& limits) {
  const std::size_t n = corners.size();
  struct Key {
    std::array<std::uint32_t, 3> bits;
    std::uint32_t corner;
  };
  std::vector<Key> keys(n);
  for (std::size_t i = 0; i < n; ++i)
    keys[i] = {{canonical_bits(corners[i].x), canonical_bits(corners[i].y), canonical_bits(corners[i].z)},
               std::uint32_t(i)};
  tbb::parallel_sort(keys.begin(), keys.end(), [](const Key& a, const Key& b) {
    return a.bits != b.bits ? a.bits < b.bits : a.corner < b.corner;
  });
  // Each group of equal coordinates: its first corner (smallest index) decides its number.
  std::vector<std::uint32_t> group_of_corner(n);
  std::vector<std::uint32_t> first_corner;  // per group
  for (std::size_t i = 0; i < n; ++i) {
    if (i == 0 || keys[i].bits != keys[i - 1].bits) first_corner.push_back(keys[i].corner);
    group_of_corner[keys[i].corner] = std::uint32_t(first_corner.size() - 1);
  }
  const std::size_t groups = first_corner.size();
  if (groups > limits.max_mesh_vertices)
    fail_limit(name, "STL holds " + std::to_string(groups) + " distinct vertices", limits.max_mesh_vertices,
               "max_mesh_vertices");
  std::vector<std::uint32_t> order(groups);
  for (std::size_t g = 0; g < groups; ++g) order[g] = std::uint32_t(g);
  std::sort(order.begin(), order.end(),
            [&](std::uint32_t a, std::uint32_t b) { return first_corner[a] < first_corner[b]; });
  std::vector<std::uint32_t> id_of_group(groups);
  Mesh m;
  m.positions.resize(groups);
  for (std::size_t k = 0; k < groups; ++k) {
    id_of_group[order[k]] = std::uint32_t(k);
    m.positions[k] = corners[first_corner[order[k]]];
  }
  m.triangles.resize(n / 3);
  for (std::size_t t = 0; t < n / 3; ++t)
    for (int c = 0; c < 3; ++c) m.triangles[t][c] = id_of_group[group_of_corner[3 * t + c]];
  return m;
}

// ---------------------------------------------------------------------------------------
// STL

Mesh decode_stl_binary(std::string_view bytes, const std::string& name, const Limits& limits) {
  const std::uint64_t n = load_le<std::uint32_t>(bytes.data() + 80);
  if (n > limits.max_mesh_triangles)
    fail_limit(name, "binary STL declares " + std::to_string(n) + " triangles", limits.max_mesh_triangles,
               "max_mesh_triangles");
  std::vector<Vec3f> corners(3 * n);
  const char* p = bytes.data() + 84;
  for (std::uint64_t t = 0; t < n; ++t, p += 50) {
    for (int c = 0; c < 3; ++c) {
      Vec3f v{load_le<float>(p + 12 + 12 * c), load_le<float>(p + 16 + 12 * c), load_le<float>(p + 20 + 12 * c)};
      if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z))
        fail(name, "binary STL triangle " + std::to_string(t) + " has a non-finite coordinate");
      corners[3 * t + c] = v;
    }
  }
  return weld(corners, name, limits);
}

Mesh decode_stl_ascii(std::string_view bytes, const std::string& name, const Limits& limits) {
  LineReader lines(bytes);
  std::string_view line, rest, tok;
  std::size_t line_no = 0;
  // Token stream over lines, remembering the line of the current token.
  auto next = [&](std::string_view& t) -> bool {
    while (!next_token(rest, t)) {
      if (!lines.next(line)) return false;
      rest = line;
      line_no = lines.line();
    }
    return true;
  };
  auto skip_line = [&] { rest = {}; };
  auto expect = [&](const char* word, const char* context) {
    if (!next(tok)) fail_line(name, line_no, std::string("file ends inside ") + context + ": truncated");
    if (tok != word)
      fail_line(name, line_no, "expected '" + std::string(word) + "' " + context + ", found '" + tok_str(tok) + "'");
  };
  std::vector<Vec3f> corners;
  bool in_solid = false, seen_solid = false;
  while (true) {
    if (!next(tok)) break;
    if (!in_solid) {
      if (tok != "solid") fail_line(name, line_no, "expected 'solid', found '" + tok_str(tok) + "'");
      in_solid = seen_solid = true;
      skip_line();  // the solid's name
      continue;
    }
    if (tok == "endsolid") {
      in_solid = false;
      skip_line();
      continue;
    }
    if (tok != "facet") fail_line(name, line_no, "expected 'facet' or 'endsolid', found '" + tok_str(tok) + "'");
    expect("normal", "after 'facet'");
    for (int i = 0; i < 3; ++i) {
      float f;
      if (!next(tok)) fail_line(name, line_no, "file ends inside a facet normal: truncated");
      if (!parse_float(tok, f)) fail_line(name, line_no, "facet normal '" + tok_str(tok) + "' is not a number");
    }
    expect("outer", "to open the facet's loop");
    expect("loop", "after 'outer'");
    for (int c = 0; c < 3; ++c) {
      expect("vertex", "(a facet needs exactly three vertices)");
      float xyz[3];
      for (float& f : xyz) {
        if (!next(tok)) fail_line(name, line_no, "file ends inside a vertex: truncated");
        if (!parse_float(tok, f)) fail_line(name, line_no, "vertex coordinate '" + tok_str(tok) + "' is not a number");
        if (!std::isfinite(f)) fail_line(name, line_no, "vertex coordinate '" + tok_str(tok) + "' is not finite");
      }
      corners.push_back({xyz[0], xyz[1], xyz[2]});
    }
    expect("endloop", "(a facet needs exactly three vertices)");
    expect("endfacet", "after 'endloop'");
    if (corners.size() / 3 > limits.max_mesh_triangles)
      fail_limit(name, "ASCII STL holds more than " + std::to_string(limits.max_mesh_triangles) + " triangles",
                 limits.max_mesh_triangles, "max_mesh_triangles");
  }
  if (!seen_solid) fail(name, "empty file: not an STL");
  if (in_solid) fail_line(name, line_no, "file ends without 'endsolid': truncated");
  return weld(corners, name, limits);
}

}  // namespace

Mesh decode_stl(std::string_view bytes, const std::string& name, const Limits& limits) {
  if (bytes.size() >= 84) {
    const std::uint64_t n = load_le<std::uint32_t>(bytes.data() + 80);
    if (84 + 50 * n == bytes.size()) return decode_stl_binary(bytes, name, limits);
  }
  std::size_t i = 0;
  while (i < bytes.size() && (is_space(bytes[i]) || bytes[i] == '\n')) ++i;
  if (bytes.substr(i, 5) == "solid" && (i + 5 == bytes.size() || is_space(bytes[i + 5]) || bytes[i + 5] == '\n')) {
    // Text only: a binary file beginning with "solid" whose size does not match is damaged.
    bool text = bytes.find('\0') == std::string_view::npos;
    if (text) return decode_stl_ascii(bytes, name, limits);
  }
  if (bytes.size() < 84)
    fail(name, "file is " + std::to_string(bytes.size()) +
                   " bytes: too short for a binary STL (84-byte header) and not an ASCII STL ('solid ...')");
  const std::uint64_t n = load_le<std::uint32_t>(bytes.data() + 80);
  fail(name, "binary STL header declares " + std::to_string(n) + " triangles, which need " +
                 std::to_string(84 + 50 * n) + " bytes, but the file has " + std::to_string(bytes.size()) +
                 " bytes (truncated, or not an STL file)");
}

// ---------------------------------------------------------------------------------------
// OBJ

Mesh decode_obj(std::string_view bytes, const std::string& name, const Limits& limits) {
  Mesh m;
  std::vector<Vec3f> normals;
  // "v x y z r g b" (components 0-1, the colour extension): kept only when every vertex has one.
  std::vector<std::array<std::uint8_t, 3>> colors;
  bool all_vertices_have_colors = true;
  // Per corner, the normal index it names (or -1), to map "vn" onto vertices afterwards.
  std::vector<long long> corner_normal;
  bool all_corners_have_normals = true;
  std::uint64_t max_v = 0, max_vn = 0;  // largest positive index used (1-based), checked at the end
  std::size_t max_v_line = 0, max_vn_line = 0;
  LineReader lines(bytes);
  std::string_view line, tok;
  std::vector<std::uint32_t> poly;
  std::vector<long long> poly_n;
  while (lines.next(line)) {
    const std::size_t ln = lines.line();
    std::string_view rest = strip_comment(line);
    if (!next_token(rest, tok)) continue;
    if (tok == "v" || tok == "vn") {
      float xyz[3];
      for (float& f : xyz) {
        std::string_view t;
        if (!next_token(rest, t)) fail_line(name, ln, "'" + std::string(tok) + "' needs three coordinates");
        if (!parse_float(t, f)) fail_line(name, ln, "coordinate '" + tok_str(t) + "' is not a number");
        if (!std::isfinite(f)) fail_line(name, ln, "coordinate '" + tok_str(t) + "' is not finite");
      }
      if (tok == "v") {
        if (m.positions.size() >= limits.max_mesh_vertices)
          fail_limit(name, "OBJ holds more than " + std::to_string(limits.max_mesh_vertices) + " vertices",
                     limits.max_mesh_vertices, "max_mesh_vertices");
        m.positions.push_back({xyz[0], xyz[1], xyz[2]});
        if (all_vertices_have_colors) {
          float rgb[3];
          int n = 0;
          std::string_view t;
          while (n < 4 && next_token(rest, t)) {
            if (n < 3 && !(parse_float(t, rgb[n]) && rgb[n] >= 0.0f && rgb[n] <= 1.0f)) n = 4;  // not a colour
            ++n;
          }
          if (n == 3) {
            colors.push_back({std::uint8_t(std::lround(rgb[0] * 255.0f)), std::uint8_t(std::lround(rgb[1] * 255.0f)),
                              std::uint8_t(std::lround(rgb[2] * 255.0f))});
          } else {
            all_vertices_have_colors = false;
            colors = {};
          }
        }
      } else {
        if (normals.size() >= limits.max_mesh_vertices)
          fail_limit(name, "OBJ holds more than " + std::to_string(limits.max_mesh_vertices) + " normals",
                     limits.max_mesh_vertices, "max_mesh_vertices");
        normals.push_back({xyz[0], xyz[1], xyz[2]});
      }
      continue;
    }
    if (tok != "f") continue;  // vt, g, o, s, usemtl, mtllib, l, p ...: not geometry we keep
    poly.clear();
    poly_n.clear();
    while (next_token(rest, tok)) {
      // v, v/vt, v//vn, v/vt/vn
      std::string_view parts[3];
      int np = 0;
      std::string_view s = tok;
      while (np < 3) {
        std::size_t slash = s.find('/');
        parts[np++] = s.substr(0, slash);
        if (slash == std::string_view::npos) break;
        s.remove_prefix(slash + 1);
        if (np == 3) fail_line(name, ln, "face corner '" + tok_str(tok) + "' has too many '/'");
      }
      auto resolve = [&](std::string_view t, std::size_t count, const char* what, std::uint64_t& max_pos,
                         std::size_t& max_line) -> long long {
        long long idx;
        if (!parse_int(t, idx)) fail_line(name, ln, std::string(what) + " index '" + tok_str(t) + "' is not an integer");
        if (idx == 0) fail_line(name, ln, std::string(what) + " index 0 is invalid (OBJ counts from 1)");
        if (idx < 0) {
          // 0 - unsigned: -idx itself overflows for the most negative long long.
          if (std::uint64_t(0) - std::uint64_t(idx) > count)
            fail_line(name, ln, std::string(what) + " index " + std::to_string(idx) + " reaches before the first " +
                                    what + " (only " + std::to_string(count) + " so far)");
          return (long long)count + idx;
        }
        if (std::uint64_t(idx) > max_pos) {
          max_pos = std::uint64_t(idx);
          max_line = ln;
        }
        return idx - 1;
      };
      long long v = resolve(parts[0], m.positions.size(), "vertex", max_v, max_v_line);
      if (v > (long long)std::numeric_limits<std::uint32_t>::max())
        fail_line(name, ln, "vertex index " + std::to_string(v + 1) + " is out of range");
      poly.push_back(std::uint32_t(v));
      if (np == 3 && !parts[2].empty())
        poly_n.push_back(resolve(parts[2], normals.size(), "normal", max_vn, max_vn_line));
      else
        poly_n.push_back(-1);
    }
    if (poly.size() < 3)
      fail_line(name, ln, "face has " + std::to_string(poly.size()) + " vertices; a face needs at least 3");
    for (std::size_t k = 1; k + 1 < poly.size(); ++k) {
      if (m.triangles.size() >= limits.max_mesh_triangles)
        fail_limit(name, "OBJ holds more than " + std::to_string(limits.max_mesh_triangles) + " triangles",
                   limits.max_mesh_triangles, "max_mesh_triangles");
      m.triangles.push_back({poly[0], poly[k], poly[k + 1]});
      if (all_corners_have_normals) {
        for (std::size_t c : {std::size_t(0), k, k + 1}) {
          corner_normal.push_back(poly_n[c]);
          if (poly_n[c] < 0) all_corners_have_normals = false;
        }
        if (!all_corners_have_normals) corner_normal = {};
      }
    }
  }
  if (max_v > m.positions.size())
    fail_line(name, max_v_line, "vertex index " + std::to_string(max_v) + " is out of range (the file has " +
                                    std::to_string(m.positions.size()) + " vertices)");
  if (max_vn > normals.size())
    fail_line(name, max_vn_line, "normal index " + std::to_string(max_vn) + " is out of range (the file has " +
                                     std::to_string(normals.size()) + " normals)");
  if (all_vertices_have_colors) m.colors = std::move(colors);
  // Keep normals only when they map one-to-one onto vertices ("f a//a" as our writer emits, or
  // any indexing where each vertex always gets the same normal and every vertex gets one).
  if (!normals.empty() && all_corners_have_normals && !m.triangles.empty()) {
    constexpr long long kUnset = -1;
    std::vector<long long> normal_of_vertex(m.positions.size(), kUnset);
    bool consistent = true;
    for (std::size_t i = 0; i < corner_normal.size() && consistent; ++i) {
      long long& slot = normal_of_vertex[m.triangles[i / 3][i % 3]];
      if (slot == kUnset)
        slot = corner_normal[i];
      else if (slot != corner_normal[i])
        consistent = false;
    }
    for (std::size_t v = 0; v < normal_of_vertex.size() && consistent; ++v) {
      if (normal_of_vertex[v] == kUnset) {
        if (normals.size() == m.positions.size())
          normal_of_vertex[v] = (long long)v;  // unreferenced vertex: same-index normal
        else
          consistent = false;
      }
    }
    if (consistent) {
      m.normals.resize(m.positions.size());
      for (std::size_t v = 0; v < m.positions.size(); ++v) m.normals[v] = normals[normal_of_vertex[v]];
    }
  }
  return m;
}

// ---------------------------------------------------------------------------------------
// OFF

Mesh decode_off(std::string_view bytes, const std::string& name, const Limits& limits) {
  LineReader lines(bytes);
  std::string_view line, rest, tok;
  // Next line with content after removing '#' comments.
  auto next_content = [&](std::string_view& out) -> bool {
    while (lines.next(line)) {
      out = strip_comment(line);
      std::string_view probe = out, t;
      if (next_token(probe, t)) return true;
    }
    return false;
  };
  if (!next_content(rest)) fail(name, "empty file: expected an 'OFF' header");
  next_token(rest, tok);
  // OFF and its per-vertex-attribute variants (COFF, NOFF, STOFF...): extra values per vertex
  // line are ignored. Dimensioned variants (4OFF, nOFF) are not supported.
  bool magic = tok.size() >= 3 && tok.substr(tok.size() - 3) == "OFF" &&
               tok.substr(0, tok.size() - 3).find_first_not_of("STCN") == std::string_view::npos;
  if (!magic) fail_line(name, lines.line(), "expected an 'OFF' header, found '" + tok_str(tok) + "'");
  if (!next_token(rest, tok)) {  // counts on the next content line
    if (!next_content(rest)) fail(name, "file ends before the vertex and face counts");
    next_token(rest, tok);
  }
  const std::size_t count_line = lines.line();
  std::uint64_t nv = 0, nf = 0;
  if (!parse_uint64(tok, nv)) fail_line(name, count_line, "vertex count '" + tok_str(tok) + "' is not a non-negative integer");
  if (!next_token(rest, tok) || !parse_uint64(tok, nf))
    fail_line(name, count_line, "expected 'vertices faces edges' counts");
  // Every vertex line holds at least "0 0 0" and a separator, every face line "3 0 0 0".
  const std::uint64_t remaining = bytes.size() - lines.offset();
  if (nv > remaining / 6 + 1 || nf > remaining / 8 + 1 || nv * 6 + nf * 8 > remaining + 2)
    fail_line(name, count_line, "header declares " + std::to_string(nv) + " vertices and " + std::to_string(nf) +
                                    " faces, more than the remaining " + std::to_string(remaining) +
                                    " bytes can hold (bad counts or truncated file)");
  if (nv > limits.max_mesh_vertices)
    fail_limit(name, "OFF declares " + std::to_string(nv) + " vertices", limits.max_mesh_vertices, "max_mesh_vertices");
  if (nf > limits.max_mesh_triangles)
    fail_limit(name, "OFF declares " + std::to_string(nf) + " faces", limits.max_mesh_triangles, "max_mesh_triangles");
  Mesh m;
  m.positions.reserve(nv);
  m.triangles.reserve(nf);
  for (std::uint64_t i = 0; i < nv; ++i) {
    if (!next_content(rest))
      fail(name, "file ends after " + std::to_string(i) + " of " + std::to_string(nv) + " vertices: truncated");
    float xyz[3];
    for (float& f : xyz) {
      if (!next_token(rest, tok)) fail_line(name, lines.line(), "vertex needs three coordinates");
      if (!parse_float(tok, f)) fail_line(name, lines.line(), "coordinate '" + tok_str(tok) + "' is not a number");
      if (!std::isfinite(f)) fail_line(name, lines.line(), "coordinate '" + tok_str(tok) + "' is not finite");
    }
    m.positions.push_back({xyz[0], xyz[1], xyz[2]});
  }
  std::vector<std::uint32_t> poly;
  for (std::uint64_t i = 0; i < nf; ++i) {
    if (!next_content(rest))
      fail(name, "file ends after " + std::to_string(i) + " of " + std::to_string(nf) + " faces: truncated");
    const std::size_t ln = lines.line();
    std::uint64_t n = 0;
    next_token(rest, tok);
    if (!parse_uint64(tok, n)) fail_line(name, ln, "face vertex count '" + tok_str(tok) + "' is not an integer");
    if (n < 3) fail_line(name, ln, "face has " + std::to_string(n) + " vertices; a face needs at least 3");
    if (n > nv) fail_line(name, ln, "face has " + std::to_string(n) + " vertices, more than the mesh has");
    poly.clear();
    for (std::uint64_t k = 0; k < n; ++k) {
      std::uint64_t idx;
      if (!next_token(rest, tok))
        fail_line(name, ln, "face lists fewer than the " + std::to_string(n) + " vertex indices it announces");
      if (!parse_uint64(tok, idx)) fail_line(name, ln, "vertex index '" + tok_str(tok) + "' is not a non-negative integer");
      if (idx >= nv)
        fail_line(name, ln, "vertex index " + std::to_string(idx) + " is out of range (the file has " +
                                std::to_string(nv) + " vertices)");
      poly.push_back(std::uint32_t(idx));
    }
    for (std::size_t k = 1; k + 1 < poly.size(); ++k) {
      if (m.triangles.size() >= limits.max_mesh_triangles)
        fail_limit(name, "OFF holds more than " + std::to_string(limits.max_mesh_triangles) + " triangles",
                   limits.max_mesh_triangles, "max_mesh_triangles");
      m.triangles.push_back({poly[0], poly[k], poly[k + 1]});
    }
  }
  if (next_content(rest))
    fail_line(name, lines.line(), "unexpected data after the " + std::to_string(nf) +
                                      " faces the header declares (wrong counts?)");
  return m;
}

Mesh decode_mesh(std::string_view bytes, MeshFormat format, const std::string& name, const Limits& limits) {
  switch (format) {
    case MeshFormat::stl: return decode_stl(bytes, name, limits);
    case MeshFormat::obj: return decode_obj(bytes, name, limits);
    case MeshFormat::ply: return decode_ply(bytes, name, limits);
    case MeshFormat::off: return decode_off(bytes, name, limits);
  }
  throw Error(ErrorKind::internal, name + ": unknown mesh format");
}

}  // namespace meshio

Mesh read_mesh(const std::filesystem::path& path, const Limits& limits) {
  MeshFormat format = mesh_format_from_path(path);
  const std::size_t max_bytes = meshio::max_mesh_file_bytes(limits);
  std::error_code ec;
  const auto size = std::filesystem::file_size(path, ec);
  if (!ec && size > max_bytes)
    throw Error(ErrorKind::limit_exceeded,
                path.string() + ": file is " + std::to_string(size) + " bytes, more than a mesh within the limits (" +
                    std::to_string(limits.max_mesh_vertices) + " vertices, " + std::to_string(limits.max_mesh_triangles) +
                    " triangles) can need (Limits::max_mesh_vertices, max_mesh_triangles; raise them with "
                    "--max-mesh-vertices and --max-mesh-triangles)");
  std::string bytes = io::read_file(path, max_bytes);
  return meshio::decode_mesh(bytes, format, path.string(), limits);
}

}  // namespace scanforge
