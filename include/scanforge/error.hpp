#pragma once
/// \file error.hpp
/// The one error mechanism of ScanForge: every failure the library reports is a
/// scanforge::Error carrying a category and an actionable, one-line message that
/// names the file (and frame) involved. The library never calls exit().
#include <stdexcept>
#include <string>

namespace scanforge {

/// Why an operation failed. The CLI maps these to exit codes.
enum class ErrorKind {
  invalid_input,   ///< a file or argument is malformed, missing or unsupported
  limit_exceeded,  ///< a resource limit (image size, volume memory, mesh size...) would be exceeded
  io,              ///< the operating system refused a read or write (disk full, permissions...)
  no_surface,      ///< the volume holds no surface (all inside or all outside)
  interrupted,     ///< the run was cancelled (SIGINT/SIGTERM or a session cancel)
  invalid_state,   ///< an operation was called in the wrong state (e.g. scan session transitions)
  device,          ///< the compute device (CUDA) failed or is absent
  internal         ///< a broken invariant: a bug in ScanForge
};

/// Exception type thrown by every ScanForge API.
class Error : public std::runtime_error {
 public:
  Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
  ErrorKind kind() const noexcept { return kind_; }

 private:
  ErrorKind kind_;
};

/// Process exit code the CLI uses for an error kind (documented in the README).
inline int exit_code_for(ErrorKind k) {
  switch (k) {
    case ErrorKind::invalid_input: return 2;
    case ErrorKind::limit_exceeded: return 3;
    case ErrorKind::io: return 4;
    case ErrorKind::no_surface: return 5;
    case ErrorKind::interrupted: return 130;
    case ErrorKind::invalid_state: return 6;
    case ErrorKind::device: return 7;
    case ErrorKind::internal: return 70;
  }
  return 1;
}

}  // namespace scanforge
