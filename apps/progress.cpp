#include "apps/progress.hpp"

#include <cstdio>

#include "apps/commands.hpp"

namespace scanforge::cli {

Progress::Progress(bool quiet) : quiet_(quiet), tty_(stderr_is_terminal()) {}
Progress::~Progress() { done(); }

void Progress::update(const std::string& stage, double fraction) {
  if (quiet_) return;
  if (fraction < 0) fraction = 0;
  if (fraction > 1) fraction = 1;
  if (stage != stage_) {
    if (tty_ && drawn_) std::fputc('\n', stderr);
    stage_ = stage;
    last_decile_ = -1;
    drawn_ = false;
  }
  if (tty_) {
    auto now = std::chrono::steady_clock::now();
    if (drawn_ && fraction < 1 && now - last_draw_ < std::chrono::milliseconds(50)) return;
    last_draw_ = now;
    const int width = 30;
    int filled = int(fraction * width + 0.5);
    std::fprintf(stderr, "\r%-10s [%.*s%*s] %3d%%", stage.c_str(), filled, "##############################",
                 width - filled, "", int(fraction * 100 + 0.5));
    std::fflush(stderr);
    drawn_ = true;
  } else {
    int decile = int(fraction * 10);
    if (decile != last_decile_) {
      std::fprintf(stderr, "%s: %d%%\n", stage.c_str(), decile * 10);
      last_decile_ = decile;
    }
  }
}

void Progress::done() {
  if (tty_ && drawn_) std::fputc('\n', stderr);
  drawn_ = false;
}

}  // namespace scanforge::cli
