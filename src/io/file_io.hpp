#pragma once
// File helpers shared by every module: bounded reads and atomic writes.
#include <cstdint>
#include <filesystem>
#include <string>
#include <string_view>
#include <system_error>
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
  char* registered_ = nullptr;  // tmp_ in the signal handlers' registry
};

/// Makes several outputs one unit: while an OutputTransaction is alive (on any thread), each
/// AtomicFile::commit() only stages its file (written, fsync'ed, closed, still a temporary);
/// commit() then renames every staged file into place in one go with SIGINT and SIGTERM
/// blocked, so that an interrupted or failed run replaces either all of its outputs or none
/// (a saved volume's .npy never goes without its .json). Destroying it uncommitted removes the
/// staged temporaries and leaves every existing file as it was. Nested transactions join the
/// outermost one: only its commit() renames, and abandoning any level abandons them all.
class OutputTransaction {
 public:
  OutputTransaction();
  ~OutputTransaction();
  OutputTransaction(const OutputTransaction&) = delete;
  OutputTransaction& operator=(const OutputTransaction&) = delete;
  void commit();

 private:
  bool done_ = false;
};

/// Text taken from a file, made safe to quote in a one-line error message: bytes outside
/// printable ASCII (control characters such as newlines and terminal escapes, and bytes >= 0x80)
/// become \xNN, and the result is cut to `max_chars` characters followed by "...".
std::string printable(std::string_view text, std::size_t max_chars = 60);

/// Removes every temporary file still registered and every registered temporary folder with
/// all it holds (async-signal-safe: rename, open, getdents64, unlinkat, close only). Called by the
/// SIGINT/SIGTERM handlers; waits for a transaction's or a folder's rename in progress on another
/// thread, so that an output is either in place or gone, never half of it.
void remove_pending_temporaries() noexcept;

/// A hidden temporary folder that a signal handler must remove (simulate's capture under
/// construction). The constructor registers `path` and then creates it (mkdir(2), so that a
/// signal at any moment leaves no folder behind); created() says whether that worked, and
/// error() gives the errno when not (EEXIST: the name is taken, try another). rename_into_place()
/// moves it onto `target` (rename(2), with SIGINT/SIGTERM held off) and unregisters it. The
/// destructor only unregisters: removing it on failure remains the owner's job (a normal return
/// path can use std::filesystem).
class TemporaryFolder {
 public:
  explicit TemporaryFolder(const std::filesystem::path& path);
  ~TemporaryFolder();
  TemporaryFolder(const TemporaryFolder&) = delete;
  TemporaryFolder& operator=(const TemporaryFolder&) = delete;
  bool created() const { return errno_ == 0; }
  int error() const { return errno_; }
  const std::filesystem::path& path() const { return path_; }
  /// rename(path, target); false (and errno-derived `ec`) on failure, the folder still registered.
  bool rename_into_place(const std::filesystem::path& target, std::error_code& ec);

 private:
  std::filesystem::path path_;
  char* registered_ = nullptr;
  bool in_registry_ = false;  ///< registered_ is in the handlers' registry
  int errno_ = 0;
};

}  // namespace scanforge::io
