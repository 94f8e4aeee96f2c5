#pragma once
// File helpers shared by every module: bounded reads and atomic writes.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <vector>

namespace scanforge::io {

/// Whole file as bytes; throws Error(invalid_input) naming the file if it is missing or
/// unreadable, Error(limit_exceeded) if larger than max_bytes.
std::string read_file(const std::filesystem::path& path, std::size_t max_bytes);

/// Writes `bytes` to `path` atomically: a temporary file in the same folder, written, flushed
/// and fsync'ed, then renamed over `path`. On failure (disk full, file-size limit, signal) the
/// temporary is removed, any existing `path` is untouched, and Error(io) names the file and
/// the cause. Registers the temporary so that SIGINT/SIGTERM handlers can remove it.
void write_file_atomic(const std::filesystem::path& path, std::string_view bytes);

/// Streaming variant: writer callback receives chunks through `sink`.
class AtomicFile {
 public:
  explicit AtomicFile(const std::filesystem::path& path);
  ~AtomicFile();  // removes the temporary unless committed
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  void write(std::string_view bytes);
  void commit();  // flush, fsync, rename
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_, tmp_;
  int fd_ = -1;
  bool committed_ = false;
};

/// Removes every temporary file still registered (async-signal-safe: uses unlink only).
void remove_pending_temporaries() noexcept;

}  // namespace scanforge::io
