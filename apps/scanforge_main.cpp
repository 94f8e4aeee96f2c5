// scanforge: the command-line front end. Each subcommand lives in its own cmd_*.cpp; this file
// parses, installs the signal handlers that keep a cancelled run from leaving partial output,
// and turns scanforge::Error into a one-line message and an exit code.
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <csignal>
#include <malloc.h>
#include <cstdio>
#include <cstring>
#include <algorithm>
#include <map>
#include <vector>

#include "apps/commands.hpp"
#include "io/file_io.hpp"
#include "scanforge/error.hpp"

namespace scanforge::cli {

std::vector<std::pair<int, void (*)(CLI::App&)>>& factories();
namespace {
std::map<CLI::App*, RunFn>& registry() {
  static std::map<CLI::App*, RunFn> r;
  return r;
}

extern "C" void on_signal(int sig) {
  scanforge::io::remove_pending_temporaries();
  const char* msg = sig == SIGINT ? "\nscanforge: interrupted (SIGINT): no output was written\n"
                                  : "\nscanforge: terminated (SIGTERM): no output was written\n";
  ssize_t ignored = ::write(2, msg, std::strlen(msg));
  (void)ignored;
  std::signal(sig, SIG_DFL);
  std::raise(sig);
}
}  // namespace

std::vector<std::pair<int, void (*)(CLI::App&)>>& factories() {
  static std::vector<std::pair<int, void (*)(CLI::App&)>> f;
  return f;
}

CommandRegistrar::CommandRegistrar(int order, void (*register_fn)(CLI::App&)) {
  factories().emplace_back(order, register_fn);
}

void add_command(CLI::App* sub, RunFn run) { registry()[sub] = std::move(run); }

bool stderr_is_terminal() { return ::isatty(2) == 1; }

void print_error(const std::string& message) { std::fprintf(stderr, "scanforge: error: %s\n", message.c_str()); }

}  // namespace scanforge::cli

int main(int argc, char** argv) {
  using namespace scanforge;
  // One run, a few large arrays freed and allocated again stage after stage (volume, cell
  // samples, mesh, check): keep freed memory in the heap for reuse instead of unmapping it and
  // faulting fresh pages in again (measured: ~10% of `scanforge mesh V.npy -o out.stl`).
  mallopt(M_MMAP_THRESHOLD, 1 << 30);
  mallopt(M_TRIM_THRESHOLD, 1 << 30);
  std::signal(SIGINT, cli::on_signal);
  std::signal(SIGTERM, cli::on_signal);
  std::signal(SIGXFSZ, SIG_IGN);  // a file-size limit must surface as EFBIG, not kill us mid-write
  std::signal(SIGPIPE, SIG_IGN);

  CLI::App app{"ScanForge: depth captures to watertight, printable meshes"};
  app.require_subcommand(1);
  app.set_version_flag("--version", "scanforge 0.1.0");
  auto& fs = cli::factories();
  std::sort(fs.begin(), fs.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  for (auto& f : fs) f.second(app);
  if (argc > 1 && argv[1][0] != '-') {
    std::string names;
    bool known = false;
    for (const CLI::App* sub : app.get_subcommands({})) {
      known = known || sub->check_name(argv[1]);
      names += (names.empty() ? "" : ", ") + sub->get_name();
    }
    if (!known) {  // CLI11 would only say that a subcommand is required
      cli::print_error(std::string("unknown command '") + argv[1] + "' (commands: " + names + "; see scanforge --help)");
      return 2;
    }
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help, --help-all, --version
    // A command line that does not parse is bad input like any other (exit code 2, one
    // `scanforge: error:` line), not CLI11's own exit codes (100 and up).
    std::string where = "scanforge";
    for (const CLI::App* sub : app.get_subcommands()) where += " " + sub->get_name();
    cli::print_error(std::string(e.what()) + " (see " + where + " --help)");
    return 2;
  }
  try {
    for (CLI::App* sub : app.get_subcommands()) {
      auto it = cli::registry().find(sub);
      if (it != cli::registry().end()) return it->second();
    }
    cli::print_error("no subcommand given; see scanforge --help");
    return 2;
  } catch (const Error& e) {
    cli::print_error(e.what());
    return exit_code_for(e.kind());
  } catch (const std::bad_alloc&) {
    cli::print_error("out of memory; try a coarser --voxel or a smaller --box");
    return 3;
  } catch (const std::exception& e) {
    cli::print_error(std::string("unexpected failure: ") + e.what());
    return 70;
  }
}
