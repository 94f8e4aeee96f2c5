#pragma once
// Shared by the libFuzzer targets. A target feeds one input to one parser and accepts exactly
// two outcomes: a parsed value, or scanforge::Error whose message names the file (the message
// starts with the name the target passed, and is one line free of control characters). Anything else is a finding and aborts, so that
// libFuzzer saves the input: another exception type (std::out_of_range, std::bad_alloc, a
// library's own exception leaking out), an Error that does not name its file, or an Error of
// kind `internal` (a broken invariant). Crashes, leaks, UB and hangs are caught by ASan, UBSan
// and libFuzzer's -timeout / -rss_limit_mb / -malloc_limit_mb.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <string>
#include <string_view>

#include "scanforge/error.hpp"

namespace sffuzz {

[[noreturn]] inline void finding(const char* what, const std::string& detail) {
  std::fprintf(stderr, "FUZZ FINDING: %s: %s\n", what, detail.c_str());
  std::abort();
}

inline void check_error(const scanforge::Error& e, const std::string& name) {
  const std::string msg = e.what();
  if (msg.rfind(name, 0) != 0) finding("error message does not name the file", msg);
  // One line, and nothing a terminal would interpret: file content is quoted through
  // io::printable, so no control character may reach a message.
  for (char ch : msg)
    if ((static_cast<unsigned char>(ch) < 0x20 && ch != '\t') || ch == 0x7f)
      finding("error message holds a control character (not one clean line)", msg);
  if (e.kind() == scanforge::ErrorKind::internal) finding("internal error (broken invariant)", msg);
}

/// Runs `fn`; returns true when it returned normally, false after a clean Error.
template <class F>
bool run_parser(const std::string& name, F&& fn) {
  try {
    fn();
    return true;
  } catch (const scanforge::Error& e) {
    check_error(e, name);
    return false;
  } catch (const std::exception& e) {
    finding("exception other than scanforge::Error", e.what());
  } catch (...) {
    finding("unknown exception", "");
  }
}

inline std::string_view as_text(const std::uint8_t* data, std::size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace sffuzz
