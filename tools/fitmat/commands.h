// The fitmat command line: one small file per command, each only parsing its options
// and calling the library. Every command that works on scans and materials goes through
// the C API (fitmat.h) by its C++ wrapper (fitmat.hpp), as an embedding simulator does;
// `synth` and `bench` are the developers' tools and call the core directly.
#pragma once

#include <fitmat/fitmat.hpp>

#include <CLI/CLI.hpp>

#include <functional>
#include <memory>
#include <string>

namespace fitmat::cli {

// Exit codes (docs/cli.md): 0 ok, 1 bad input or failure, 2 usage.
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
Runner add_calibrate(CLI::App &app);

// The fitting options `fit` and `batch` share, as the command line gives them; the
// strings live here while the C API reads the struct.
struct FitArgs {
    int grid = 16, folds = 5;
    std::string encoding = "float", optimizer = "neldermead", glossy = "simple_glossy", diffuse = "fujii", smoothing = "off";
    std::string base = "physical";
};
void add_fit_options(CLI::App *cmd, FitArgs &args);
// Validates them (CLI::ValidationError naming the option) into the C API's options; the
// library checks the names it knows (optimizer, glossy family) and says which is wrong.
fm_fit_options fit_options(const FitArgs &args, bool correct);

// Prints a library warning to stderr the one way every command does.
void warn(const std::string &message);
// The backend a --backend option names (CLI::ValidationError otherwise).
fm_backend backend_option(const std::string &name);
// The context a --backend option names. It says on stderr which backend runs and why
// (unless `quiet`), prints warnings and each new stage of the long calls, and relays
// `progress` (which may be empty) to the long calls.
fm::Context open_context(const std::string &backend, bool quiet = false, fm::Context::Progress progress = {});
// The text of a file, or fm::Error (FM_ERR_BAD_INPUT) naming it.
std::string read_text(const std::string &file);

} // namespace fitmat::cli
