// The fitmat command line: one small file per command, each only parsing its options
// and calling the core.
#pragma once

#include <CLI/CLI.hpp>

#include <functional>

namespace fitmat::cli {

// Exit codes (README): 0 ok, 1 bad input or failure, 2 usage.
inline constexpr int kExitOk = 0, kExitBadInput = 1, kExitUsage = 2;

using Runner = std::function<int()>;

// Each adds its subcommand to `app` and returns what runs it once parsed.
Runner add_synth(CLI::App &app);
Runner add_grids(CLI::App &app);
Runner add_bench(CLI::App &app);
Runner add_fit(CLI::App &app);
Runner add_simulate(CLI::App &app);
Runner add_diagnose(CLI::App &app);

// Prints a library warning to stderr the one way every command does.
void warn(const std::string &message);

} // namespace fitmat::cli
