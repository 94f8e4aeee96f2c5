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
#include <mutex>
#include <pthread.h>
#include <random>
#include <vector>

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

// The open OutputTransaction (if any): nesting depth and the files staged for it.
struct Staged {
  fs::path tmp, final;
  char* registered;
};
std::mutex g_tx_mutex;
int g_tx_depth = 0;
bool g_tx_abandoned = false;
std::vector<Staged> g_staged;

void release(char* registered) {
  if (!registered) return;
  unregister_tmp(registered);
  ::free(registered);
}

void discard_staged_locked() {
  for (Staged& s : g_staged) {
    ::unlink(s.tmp.c_str());
    release(s.registered);
  }
  g_staged.clear();
}

/// Blocks SIGINT and SIGTERM for this thread while alive (the handlers run after).
struct SignalsBlocked {
  sigset_t old;
  SignalsBlocked() {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGINT);
    sigaddset(&set, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &set, &old);
  }
  ~SignalsBlocked() { pthread_sigmask(SIG_SETMASK, &old, nullptr); }
};
}  // namespace

OutputTransaction::OutputTransaction() {
  std::lock_guard<std::mutex> lock(g_tx_mutex);
  if (g_tx_depth++ == 0) g_tx_abandoned = false;
}

OutputTransaction::~OutputTransaction() {
  if (done_) return;
  std::lock_guard<std::mutex> lock(g_tx_mutex);
  g_tx_abandoned = true;
  discard_staged_locked();
  --g_tx_depth;
}

void OutputTransaction::commit() {
  std::lock_guard<std::mutex> lock(g_tx_mutex);
  done_ = true;
  if (--g_tx_depth > 0) return;  // the outermost transaction renames
  if (g_tx_abandoned) {
    discard_staged_locked();
    throw Error(ErrorKind::internal, "output transaction committed after a part of it was abandoned");
  }
  std::string failure;
  {
    SignalsBlocked blocked;
    for (Staged& s : g_staged) {
      if (failure.empty() && ::rename(s.tmp.c_str(), s.final.c_str()) != 0)
        failure = s.final.string() + ": rename failed: " + errno_text(errno);
      if (!failure.empty()) ::unlink(s.tmp.c_str());
      release(s.registered);
    }
    g_staged.clear();
  }
  if (!failure.empty()) throw Error(ErrorKind::io, failure);
}

void remove_pending_temporaries() noexcept {
  for (auto& s : g_pending) {
    char* p = s.exchange(nullptr);
    if (p) ::unlink(p);
  }
}

std::string printable(std::string_view text, std::size_t max_chars) {
  static const char* hex = "0123456789abcdef";
  std::string out;
  std::size_t shown = 0;
  for (char ch : text) {
    if (shown == max_chars) return out + "...";
    const unsigned char c = static_cast<unsigned char>(ch);
    if (c >= 0x20 && c < 0x7f) {
      out += ch;
    } else {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
    ++shown;
  }
  return out;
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
  registered_ = ::strdup(tmp_.c_str());
  if (registered_) register_tmp(registered_);
}

AtomicFile::~AtomicFile() {
  if (fd_ >= 0) ::close(fd_);
  if (!committed_) ::unlink(tmp_.c_str());
  release(registered_);  // null once an open transaction took it over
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
  {
    std::lock_guard<std::mutex> lock(g_tx_mutex);
    if (g_tx_depth > 0) {  // staged: the transaction renames it, or removes it
      g_staged.push_back({tmp_, path_, registered_});
      registered_ = nullptr;
      committed_ = true;
      return;
    }
  }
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
