// Bounded reads and atomic writes. Every output file of ScanForge goes through AtomicFile so
// a failed or interrupted run never leaves a partial file and never damages an existing one.
#include "io/file_io.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <csignal>
#include <cstring>
#include <fstream>
#include <random>

#include "scanforge/error.hpp"

namespace scanforge::io {
namespace fs = std::filesystem;

namespace {
// Registry of temporaries for signal handlers: fixed slots of C strings, lock-free.
constexpr int kSlots = 64;
std::array<std::atomic<char*>, kSlots> g_pending{};

void register_tmp(char* p) {
  for (auto& s : g_pending) {
    char* expected = nullptr;
    if (s.compare_exchange_strong(expected, p)) return;
  }
}
void unregister_tmp(char* p) {
  for (auto& s : g_pending) {
    char* expected = p;
    if (s.compare_exchange_strong(expected, nullptr)) return;
  }
}
std::string errno_text(int e) { return std::strerror(e); }
}  // namespace

void remove_pending_temporaries() noexcept {
  for (auto& s : g_pending) {
    char* p = s.exchange(nullptr);
    if (p) ::unlink(p);
  }
}

std::string read_file(const fs::path& path, std::size_t max_bytes) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw Error(ErrorKind::invalid_input, path.string() + ": file not found");
  if (fs::is_directory(path, ec))
    throw Error(ErrorKind::invalid_input, path.string() + ": is a folder, expected a file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw Error(ErrorKind::invalid_input, path.string() + ": cannot open for reading");
  in.seekg(0, std::ios::end);
  std::streamoff size = in.tellg();
  if (size < 0) throw Error(ErrorKind::invalid_input, path.string() + ": cannot determine file size");
  if (std::size_t(size) > max_bytes)
    throw Error(ErrorKind::limit_exceeded,
                path.string() + ": file is " + std::to_string(size) + " bytes, over the limit of " +
                    std::to_string(max_bytes) + " bytes for this kind of file");
  in.seekg(0);
  std::string data(std::size_t(size), '\0');
  if (size > 0 && !in.read(data.data(), size))
    throw Error(ErrorKind::invalid_input, path.string() + ": read failed");
  return data;
}

AtomicFile::AtomicFile(const fs::path& path) : path_(path) {
  fs::path dir = path.parent_path();
  if (dir.empty()) dir = ".";
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw Error(ErrorKind::io, path.string() + ": cannot write: folder " + dir.string() + " does not exist");
  if (fs::is_directory(path, ec))
    throw Error(ErrorKind::io, path.string() + ": cannot write: a folder of that name exists");
  std::random_device rd;
  for (int attempt = 0; attempt < 16 && fd_ < 0; ++attempt) {
    tmp_ = dir / ("." + path.filename().string() + ".tmp-" + std::to_string(::getpid()) + "-" +
                  std::to_string(rd() & 0xffffff));
    fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd_ < 0 && errno != EEXIST)
      throw Error(ErrorKind::io, path.string() + ": cannot create temporary file in " + dir.string() +
                                     ": " + errno_text(errno));
  }
  if (fd_ < 0) throw Error(ErrorKind::io, path.string() + ": cannot create a temporary file");
  char* p = ::strdup(tmp_.c_str());
  register_tmp(p);
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) ::close(fd_);
  if (!committed_) ::unlink(tmp_.c_str());
  for (auto& s : g_pending) {
    char* p = s.load();
    if (p && tmp_ == p) {
      unregister_tmp(p);
      ::free(p);
    }
  }
}

void AtomicFile::write(std::string_view bytes) {
  const char* p = bytes.data();
  std::size_t left = bytes.size();
  while (left > 0) {
    ssize_t n = ::write(fd_, p, left);
    if (n < 0) {
      if (errno == EINTR) continue;
      int e = errno;
      std::string why = e == ENOSPC   ? "the disk is full"
                        : e == EFBIG  ? "the file-size limit (ulimit -f) was reached"
                        : e == EDQUOT ? "the disk quota is exhausted"
                                      : errno_text(e);
      throw Error(ErrorKind::io, path_.string() + ": write failed: " + why +
                                     "; nothing was written and any existing file is untouched");
    }
    p += n;
    left -= std::size_t(n);
  }
}

void AtomicFile::commit() {
  if (::fsync(fd_) != 0 && errno != EINVAL)
    throw Error(ErrorKind::io, path_.string() + ": fsync failed: " + errno_text(errno));
  if (::close(fd_) != 0) {
    fd_ = -1;
    throw Error(ErrorKind::io, path_.string() + ": close failed: " + errno_text(errno));
  }
  fd_ = -1;
  if (::rename(tmp_.c_str(), path_.c_str()) != 0)
    throw Error(ErrorKind::io, path_.string() + ": rename failed: " + errno_text(errno));
  committed_ = true;
}

void write_file_atomic(const fs::path& path, std::string_view bytes) {
  AtomicFile f(path);
  f.write(bytes);
  f.commit();
}

}  // namespace scanforge::io
