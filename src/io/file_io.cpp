// Bounded reads and atomic writes. Every output file of ScanForge goes through AtomicFile so
// a failed or interrupted run never leaves a partial file and never damages an existing one.
#include "io/file_io.hpp"

#include <fcntl.h>
#include <dirent.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cerrno>
#include <cstdint>
#include <csignal>
#include <cstring>
#include <fstream>
#include <mutex>
#include <pthread.h>
#include <sched.h>
#include <random>
#include <vector>

#include "scanforge/error.hpp"

namespace scanforge::io {
namespace fs = std::filesystem;

namespace {
// The record getdents64(2) fills (glibc's struct dirent64 has the same layout).
struct linux_dirent64_view {
  std::uint64_t d_ino;
  std::int64_t d_off;
  unsigned short d_reclen;
  unsigned char d_type;
  char d_name[1];
};

// Registry of temporaries for signal handlers: fixed slots of C strings, lock-free.
constexpr int kSlots = 64;
std::array<std::atomic<char*>, kSlots> g_pending{};

void register_tmp(char* p) {
  for (auto& s : g_pending) {
    char* expected = nullptr;
    if (s.compare_exchange_strong(expected, p)) return;
  }
}
/// False when a signal handler took `p` out of the registry first (and may still be using it).
bool unregister_tmp(char* p) {
  for (auto& s : g_pending) {
    char* expected = p;
    if (s.compare_exchange_strong(expected, nullptr)) return true;
  }
  return false;
}

// Set by the first signal handler before it removes anything: a temporary created after that
// (by a thread still running until the re-raised signal ends the process) removes itself.
// Temporaries are registered before they are created, so that each one is removed either by
// the handler (created before its unlink) or by its creator (created after, sees the flag).
std::atomic<bool> g_terminating{false};
std::string errno_text(int e) { return std::strerror(e); }

// Temporary folders (simulate's capture under construction), removed whole by the handlers.
constexpr int kFolderSlots = 8;
std::array<std::atomic<char*>, kFolderSlots> g_pending_folders{};

/// Removes everything inside the open folder `dir` (async-signal-safe; bounded depth). Entries
/// are re-listed from the start after each pass, since removing while listing may skip some.
void remove_tree_at(int dir, int depth) noexcept {
  alignas(8) char buf[4096];
  for (int pass = 0; pass < 64; ++pass) {
    bool removed = false;
    if (::lseek(dir, 0, SEEK_SET) < 0) return;
    for (;;) {
      const long n = ::syscall(SYS_getdents64, dir, buf, sizeof buf);
      if (n <= 0) break;
      for (long off = 0; off < n;) {
        auto* d = reinterpret_cast<struct linux_dirent64_view*>(buf + off);
        off += d->d_reclen;
        const char* name = d->d_name;
        if (name[0] == '.' && (name[1] == 0 || (name[1] == '.' && name[2] == 0))) continue;
        if (d->d_type != DT_DIR && ::unlinkat(dir, name, 0) == 0) {
          removed = true;
          continue;
        }
        if (depth > 0) {  // a folder (or DT_UNKNOWN that unlinkat refused)
          const int sub = ::openat(dir, name, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
          if (sub >= 0) {
            remove_tree_at(sub, depth - 1);
            ::close(sub);
          }
          if (::unlinkat(dir, name, AT_REMOVEDIR) == 0) removed = true;
        }
      }
    }
    if (!removed) return;
  }
}

void remove_tree(const char* path) noexcept {
  const int dir = ::open(path, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
  if (dir < 0) return;
  remove_tree_at(dir, 8);
  ::close(dir);
  ::rmdir(path);
}

// Who is working on the registered temporaries: a transaction's commit renaming them, or a
// signal handler removing them. Lock-free, so that the handlers may use it.
constexpr int kIdle = 0, kCommitting = 1, kRemoving = 2;
std::atomic<int> g_commit_state{kIdle};
static_assert(std::atomic<int>::is_always_lock_free);

/// Holds g_commit_state at kCommitting for its lifetime (renames of registered temporaries),
/// waiting while a signal handler removes them; the caller has SIGINT and SIGTERM blocked.
class CommitGuard {
 public:
  CommitGuard() {
    int idle = kIdle;
    while (!g_commit_state.compare_exchange_weak(idle, kCommitting)) {
      idle = kIdle;  // a handler is removing the temporaries: the renames then fail, none done
      ::sched_yield();
    }
  }
  ~CommitGuard() { g_commit_state.store(kIdle); }
  CommitGuard(const CommitGuard&) = delete;
  CommitGuard& operator=(const CommitGuard&) = delete;
};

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
  if (unregister_tmp(registered)) ::free(registered);  // else a handler has it: the process is ending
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
  // All or none, also when a rename fails half-way (or a staged temporary is gone): each
  // existing output is first hard-linked to a backup beside it, so that the renames already done
  // can be undone. Everything that allocates happens before and after the renames, none while
  // a signal handler on another thread may be waiting for them (see remove_pending_temporaries).
  const std::size_t n = g_staged.size();
  std::vector<std::string> backup(n);
  for (std::size_t i = 0; i < n; ++i) backup[i] = g_staged[i].tmp.string() + "-old";
  std::vector<char> had_backup(n, 0);
  std::size_t failed_at = n;
  int failed_errno = 0;
  {
    SignalsBlocked blocked;  // this thread; handlers on other threads wait for g_commit_state
    CommitGuard guard;
    for (std::size_t i = 0; i < n; ++i) {
      // 1: backed up; 0: no such file before; 2: exists, but cannot be linked (no hard links
      // on this file system): not restorable, and then not removed on undo either.
      if (::link(g_staged[i].final.c_str(), backup[i].c_str()) == 0) had_backup[i] = 1;
      else if (errno != ENOENT) had_backup[i] = 2;
    }
    for (std::size_t i = 0; i < n && failed_at == n; ++i) {
      if (::rename(g_staged[i].tmp.c_str(), g_staged[i].final.c_str()) != 0) {
        failed_errno = errno;
        failed_at = i;
      }
    }
    if (failed_at < n) {  // undo: every output as it was before the commit
      for (std::size_t i = 0; i < failed_at; ++i) {
        if (had_backup[i] == 0) {
          ::unlink(g_staged[i].final.c_str());  // did not exist before
        } else if (had_backup[i] == 1) {
          // Put back; should that fail, the old content stays under its backup name, not lost.
          ::rename(backup[i].c_str(), g_staged[i].final.c_str());
          had_backup[i] = 0;
        }
      }
      for (std::size_t i = failed_at; i < n; ++i) ::unlink(g_staged[i].tmp.c_str());
    }
    for (std::size_t i = 0; i < n; ++i) {
      if (had_backup[i] == 1) ::unlink(backup[i].c_str());  // the old file's second name
    }
  }
  std::string failure;
  if (failed_at < n)
    failure = g_staged[failed_at].final.string() + ": rename failed: " + errno_text(failed_errno) +
              "; none of this run's " + std::to_string(n) + " output" + (n == 1 ? " was" : "s were") +
              " replaced";
  for (Staged& s : g_staged) release(s.registered);
  g_staged.clear();
  if (!failure.empty()) throw Error(ErrorKind::io, failure);
}

void remove_pending_temporaries() noexcept {
  // A transaction committing on another thread (whose SIGINT/SIGTERM are blocked, so it is
  // never this one) is only renaming files: wait for it, so that the run has replaced all of its
  // outputs or none. A commit that starts while this runs finds its temporaries gone and renames
  // none of them.
  g_terminating.store(true);
  int idle = kIdle;
  while (!g_commit_state.compare_exchange_weak(idle, kRemoving)) {
    if (idle == kRemoving) break;  // another handler (a second signal on another thread)
    idle = kIdle;
    ::sched_yield();
  }
  for (auto& s : g_pending) {
    char* p = s.exchange(nullptr);
    if (p) ::unlink(p);
  }
  for (auto& s : g_pending_folders) {
    char* p = s.exchange(nullptr);
    if (!p) continue;
    // Moved aside first, so that threads still writing into it (this handler runs on one
    // thread; the others go on until the re-raised signal ends the process) cannot add files
    // once it is being emptied: their paths no longer resolve.
    const char* aside = p + std::strlen(p) + 1;
    remove_tree(::rename(p, aside) == 0 ? aside : p);
  }
  g_commit_state.store(kIdle);
}

TemporaryFolder::TemporaryFolder(const fs::path& path) : path_(path) {
  // "PATH\0PATH-rm\0": the folder, and the name a handler moves it to before emptying it.
  const std::string& p = path.native();
  registered_ = static_cast<char*>(::malloc(2 * p.size() + 5));
  if (!registered_) {
    errno_ = ENOMEM;
    return;
  }
  std::memcpy(registered_, p.c_str(), p.size() + 1);
  std::memcpy(registered_ + p.size() + 1, p.c_str(), p.size());
  std::memcpy(registered_ + 2 * p.size() + 1, "-rm", 4);
  for (auto& s : g_pending_folders) {
    char* expected = nullptr;
    if (s.compare_exchange_strong(expected, registered_)) {
      in_registry_ = true;
      break;
    }
  }
  if (!in_registry_) {  // more temporary folders at once than there are slots
    errno_ = EMFILE;
    return;
  }
  // Registered first, created second (see g_terminating).
  if (::mkdir(path_.c_str(), 0755) != 0) {
    errno_ = errno;
    return;
  }
  if (g_terminating.load()) {  // a handler may have run before the folder existed
    ::rmdir(path_.c_str());
    errno_ = EINTR;
  }
}

namespace {
/// False when a signal handler took `p` out of the registry first (and may still be using it).
bool unregister_folder(char* p) {
  if (!p) return true;
  for (auto& s : g_pending_folders) {
    char* expected = p;
    if (s.compare_exchange_strong(expected, nullptr)) return true;
  }
  return false;
}
}  // namespace

TemporaryFolder::~TemporaryFolder() {
  // Still registered and a handler took it: it may be using the name, and the process is ending.
  if (!in_registry_ || unregister_folder(registered_)) ::free(registered_);
}

bool TemporaryFolder::rename_into_place(const fs::path& target, std::error_code& ec) {
  int failed = 0;
  {
    SignalsBlocked blocked;
    CommitGuard guard;
    if (::rename(path_.c_str(), target.c_str()) != 0) {
      failed = errno;
    } else {
      if (unregister_folder(registered_)) in_registry_ = false;  // in place: no longer a temporary
    }
  }
  ec = failed ? std::error_code(failed, std::generic_category()) : std::error_code();
  return failed == 0;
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
    // Registered first, created second (see g_terminating).
    registered_ = ::strdup(tmp_.c_str());
    if (!registered_) throw Error(ErrorKind::io, path.string() + ": cannot create a temporary file: out of memory");
    register_tmp(registered_);
    fd_ = ::open(tmp_.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
    if (fd_ >= 0) break;
    const int e = errno;
    release(registered_);  // not ours: another file of that name
    registered_ = nullptr;
    if (e != EEXIST)
      throw Error(ErrorKind::io,
                  path.string() + ": cannot create temporary file in " + dir.string() + ": " + errno_text(e));
  }
  if (fd_ < 0) throw Error(ErrorKind::io, path.string() + ": cannot create a temporary file");
  if (g_terminating.load()) {  // a handler may have run before the file existed
    ::close(fd_);
    fd_ = -1;
    ::unlink(tmp_.c_str());
    release(registered_);
    registered_ = nullptr;
    throw Error(ErrorKind::io, path.string() + ": not written: the run is being interrupted");
  }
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
