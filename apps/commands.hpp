#pragma once
// Each CLI subcommand lives in its own apps/cmd_*.cpp and registers itself here.
#include <CLI/CLI.hpp>
#include <functional>
#include <string>

namespace scanforge::cli {

/// A subcommand's run function, called after parsing. Returns the process exit code.
using RunFn = std::function<int()>;

/// Registers `sub` on `app`; the returned function is stored and called when `sub` is chosen.
void add_command(CLI::App* sub, RunFn run);

/// True when stderr is a terminal (progress bars) rather than a file or pipe.
bool stderr_is_terminal();

/// Prints "scanforge: error: <msg>" to stderr.
void print_error(const std::string& message);

/// Each apps/cmd_*.cpp declares one static CommandRegistrar; main() registers the commands
/// in ascending `order` (the order of --help).
struct CommandRegistrar {
  CommandRegistrar(int order, void (*register_fn)(CLI::App&));
};

}  // namespace scanforge::cli
