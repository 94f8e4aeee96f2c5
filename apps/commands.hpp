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

// Registration functions, one per apps/cmd_*.cpp.
void register_reconstruct(CLI::App& app);
void register_simulate(CLI::App& app);
void register_check(CLI::App& app);
void register_mesh(CLI::App& app);
void register_scan(CLI::App& app);     // issue 7: apps/cmd_scan.cpp
void register_compare(CLI::App& app);  // issue 4: apps/cmd_compare.cpp

}  // namespace scanforge::cli
