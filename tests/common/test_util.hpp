#pragma once
// Helpers shared by every test executable.
#include <gtest/gtest.h>

#include <cstddef>
#include <filesystem>
#include <functional>
#include <string>

namespace sftest {

/// ../shared/data beside the checkout (real captures and meshes), or empty when absent.
std::filesystem::path shared_data();
/// Path under shared data, or GTEST_SKIP()s visibly when the shared data is absent.
#define SF_REQUIRE_SHARED(var, rel)                                                        \
  std::filesystem::path var = sftest::shared_data() / (rel);                               \
  if (sftest::shared_data().empty() || !std::filesystem::exists(var))                      \
  GTEST_SKIP() << "shared data not present: " << (rel)                                     \
               << " (tests on real captures read ../shared/data; skipped)"

/// A fresh empty folder under the system temp dir, removed when the object dies.
class TempDir {
 public:
  explicit TempDir(const std::string& tag = "sf");
  ~TempDir();
  const std::filesystem::path& path() const { return path_; }
  std::filesystem::path operator/(const std::string& rel) const { return path_ / rel; }

 private:
  std::filesystem::path path_;
};

/// Number of entries (files, folders, anything) directly in `dir`: a failed write must leave
/// no temporary beside its target.
std::size_t entry_count(const std::filesystem::path& dir);

/// The project's source folder and the built CLI.
std::filesystem::path source_dir();
std::filesystem::path cli_path();

/// Runs a shell command, returns its exit status; stdout+stderr captured into *output.
int run_command(const std::string& command, std::string* output = nullptr);

/// The message of the exception `f` throws, or "" when it returns normally.
std::string error_of(const std::function<void()>& f);

}  // namespace sftest
