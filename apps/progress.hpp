#pragma once
// Progress display for long commands: a redrawn bar on a terminal, plain lines otherwise.
#include <chrono>
#include <string>

namespace scanforge::cli {

class Progress {
 public:
  explicit Progress(bool quiet);
  ~Progress();
  void update(const std::string& stage, double fraction);
  void done();

 private:
  bool quiet_, tty_;
  std::string stage_;
  int last_decile_ = -1;
  double last_fraction_ = -1;
  std::chrono::steady_clock::time_point last_draw_{};
  bool drawn_ = false;
};

}  // namespace scanforge::cli
