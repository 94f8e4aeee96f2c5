#include "common/test_util.hpp"

#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <random>

namespace sftest {
namespace fs = std::filesystem;

fs::path shared_data() {
  if (const char* env = std::getenv("SCANFORGE_SHARED_DATA")) {
    if (fs::exists(env)) return fs::path(env);
  }
  fs::path p = SCANFORGE_SHARED_DATA;
  std::error_code ec;
  if (fs::exists(p, ec)) return fs::weakly_canonical(p, ec);
  return {};
}

TempDir::TempDir(const std::string& tag) {
  std::random_device rd;
  for (int i = 0; i < 100; ++i) {
    fs::path p = fs::temp_directory_path() /
                 (tag + "-" + std::to_string(::getpid()) + "-" + std::to_string(rd() % 1000000));
    std::error_code ec;
    if (fs::create_directory(p, ec)) {
      path_ = p;
      return;
    }
  }
  throw std::runtime_error("cannot create temp dir");
}
std::size_t entry_count(const std::filesystem::path& dir) {
  std::size_t n = 0;
  for (auto it = std::filesystem::directory_iterator(dir); it != std::filesystem::directory_iterator(); ++it) ++n;
  return n;
}

TempDir::~TempDir() {
  std::error_code ec;
  if (!path_.empty()) fs::remove_all(path_, ec);
}

// Both can be overridden from the environment, for binaries run away from their build tree
// (the GPU machine).
fs::path source_dir() {
  if (const char* env = std::getenv("SCANFORGE_SOURCE_DIR")) return env;
  return SCANFORGE_SOURCE_DIR;
}
fs::path cli_path() {
  if (const char* env = std::getenv("SCANFORGE_CLI")) return env;
  return SCANFORGE_CLI;
}

int run_command(const std::string& command, std::string* output) {
  std::string cmd = command + " 2>&1";
  FILE* pipe = ::popen(cmd.c_str(), "r");
  if (!pipe) return -1;
  std::array<char, 4096> buf{};
  std::string out;
  std::size_t n;
  while ((n = std::fread(buf.data(), 1, buf.size(), pipe)) > 0) out.append(buf.data(), n);
  int status = ::pclose(pipe);
  if (output) *output = out;
  if (WIFEXITED(status)) return WEXITSTATUS(status);
  if (WIFSIGNALED(status)) return 128 + WTERMSIG(status);
  return -1;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "";
}

}  // namespace sftest
