// Small, strict text and folder helpers for the capture readers. Capture metadata is written
// by many app versions; parsing is therefore explicit about what it accepts, and every failure
// names the file and line so a user can open the file and see the problem.
#include <algorithm>
#include <charconv>
#include <cstdlib>
#include <system_error>

#include "capture/capture_internal.hpp"
#include "io/file_io.hpp"

namespace scanforge::capture_detail {

std::string at_line(const fs::path& path, std::size_t line) {
  return path.string() + ":" + std::to_string(line) + ": ";
}

std::string read_text(const fs::path& path, const Limits& limits) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(ErrorKind::invalid_input, path.string() + ": file not found");
  if (fs::is_regular_file(path, ec)) {
    auto size = fs::file_size(path, ec);
    if (!ec && size > limits.max_text_bytes)
      throw Error(ErrorKind::limit_exceeded,
                  path.string() + ": file is " + std::to_string(size) + " bytes, over the limit max_text_bytes = " +
                      std::to_string(limits.max_text_bytes) + " (Limits::max_text_bytes; raise it with --max-text-bytes)");
  }
  return io::read_file(path, limits.max_text_bytes);
}

std::vector<std::string_view> split_lines(std::string_view text) {
  std::vector<std::string_view> lines;
  // A UTF-8 byte-order mark (spreadsheet exports) is not part of the first line.
  if (text.size() >= 3 && text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.remove_prefix(3);
  std::size_t start = 0;
  while (start <= text.size()) {
    std::size_t end = text.find('\n', start);
    if (end == std::string_view::npos) end = text.size();
    std::string_view line = text.substr(start, end - start);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    lines.push_back(line);
    if (end == text.size()) break;
    start = end + 1;
  }
  // A final newline does not start a line.
  if (!lines.empty() && lines.back().empty() && !text.empty() && text.back() == '\n') lines.pop_back();
  return lines;
}

std::string_view trim(std::string_view s) {
  auto blank = [](char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n' || c == '\f' || c == '\v'; };
  while (!s.empty() && blank(s.front())) s.remove_prefix(1);
  while (!s.empty() && blank(s.back())) s.remove_suffix(1);
  return s;
}

bool parse_double(std::string_view token, double& out) {
  token = trim(token);
  if (!token.empty() && token.front() == '+') token.remove_prefix(1);
  if (token.empty()) return false;
  const char* first = token.data();
  const char* last = token.data() + token.size();
  auto [ptr, ec] = std::from_chars(first, last, out, std::chars_format::general);
  if (ec == std::errc::result_out_of_range && ptr == last) {
    // Underflow (denormals) or overflow: take strtod's value (a denormal, 0 or +-inf).
    std::string copy(token);
    out = std::strtod(copy.c_str(), nullptr);
    return true;
  }
  return ec == std::errc() && ptr == last;
}

std::vector<std::string_view> split_fields(std::string_view line, char sep) {
  std::vector<std::string_view> out;
  if (sep == ' ') {
    std::size_t i = 0;
    while (i < line.size()) {
      while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
      if (i >= line.size()) break;
      std::size_t j = i;
      while (j < line.size() && line[j] != ' ' && line[j] != '\t') ++j;
      out.push_back(line.substr(i, j - i));
      i = j;
    }
    return out;
  }
  std::size_t start = 0;
  while (true) {
    std::size_t end = line.find(sep, start);
    if (end == std::string_view::npos) {
      out.push_back(trim(line.substr(start)));
      break;
    }
    out.push_back(trim(line.substr(start, end - start)));
    start = end + 1;
  }
  return out;
}

std::vector<NumberedFile> list_numbered(const fs::path& dir, std::string_view prefix, std::string_view suffix,
                                        const Limits& limits, std::size_t already, const fs::path& root) {
  std::vector<NumberedFile> out;
  std::error_code ec;
  fs::directory_iterator it(dir, ec), end;
  if (ec) throw Error(ErrorKind::invalid_input, dir.string() + ": cannot list folder: " + ec.message());
  for (; it != end; it.increment(ec)) {
    if (ec) throw Error(ErrorKind::invalid_input, dir.string() + ": cannot list folder: " + ec.message());
    const std::string fname = it->path().filename().string();
    if (fname.size() <= prefix.size() + suffix.size()) continue;
    if (fname.compare(0, prefix.size(), prefix) != 0) continue;
    if (fname.compare(fname.size() - suffix.size(), suffix.size(), suffix) != 0) continue;
    std::string_view digits(fname.data() + prefix.size(), fname.size() - prefix.size() - suffix.size());
    if (digits.empty() || digits.size() > 18 ||
        !std::all_of(digits.begin(), digits.end(), [](char c) { return c >= '0' && c <= '9'; }))
      continue;
    std::error_code ec2;
    if (!it->is_regular_file(ec2)) continue;
    long long id = 0;
    std::from_chars(digits.data(), digits.data() + digits.size(), id);
    out.push_back({id, fname.substr(0, fname.size() - suffix.size()), it->path()});
    if (already + out.size() > limits.max_frames)
      throw Error(ErrorKind::limit_exceeded,
                  root.string() + ": the capture lists more than " + std::to_string(limits.max_frames) +
                      " frames, over the limit max_frames (Limits::max_frames; raise it with --max-frames)");
  }
  std::sort(out.begin(), out.end(), [](const NumberedFile& a, const NumberedFile& b) {
    return a.id != b.id ? a.id < b.id : a.stem < b.stem;
  });
  return out;
}

void throw_no_depth(const fs::path& folder) {
  throw Error(ErrorKind::invalid_input,
              folder.string() + ": this capture has no depth maps: ScanForge needs a LiDAR or depth camera");
}

bool has_colour_files(const fs::path& folder) {
  std::error_code ec;
  auto is_colour_name = [](const std::string& name) {
    const std::string n = ascii_lower(name);
    auto ends = [&](std::string_view s) { return n.size() >= s.size() && n.compare(n.size() - s.size(), s.size(), s) == 0; };
    return ends(".jpg") || ends(".jpeg") || ends(".heic") || ends(".mp4") || ends(".mov") ||
           ends(".color.png") || n == "rgb" || n == "color" || n == "colour" || n == "images";
  };
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string name = it->path().filename().string();
    if (is_colour_name(name)) return true;
    std::error_code ec2;
    if (name.rfind("seq-", 0) == 0 && it->is_directory(ec2)) {
      for (fs::directory_iterator jt(it->path(), ec2), jend; !ec2 && jt != jend; jt.increment(ec2))
        if (is_colour_name(jt->path().filename().string())) return true;
    }
  }
  return false;
}

}  // namespace scanforge::capture_detail
