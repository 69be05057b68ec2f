// The fitmat command line: one small file per command, each only parsing its options
// and calling the core.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/fit.h>
#include <fitmat/scan/dataset.h>

#include <CLI/CLI.hpp>

#include <memory>
#include <string>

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
Runner add_batch(CLI::App &app);

// The fitting options `fit` and `batch` share.
struct FitArgs {
    std::string encoding = "float", diffuse = "fujii", smoothing = "off";
    FitOptions o;
};
void add_fit_options(CLI::App *cmd, FitArgs &args);
// Validates them (CLI::ValidationError naming the option) into the library's options.
FitOptions fit_options(FitArgs &args);

// Prints a library warning to stderr the one way every command does.
void warn(const std::string &message);
// Reads a dataset and prints its warnings.
Dataset load_dataset(const std::string &folder);
// The engine a --backend option names, saying on stderr which one runs and why.
std::unique_ptr<Engine> open_engine(const std::string &backend);
// A progress callback that prints each new stage's name on stderr.
std::function<void(const std::string &, double)> stage_printer();

} // namespace fitmat::cli
