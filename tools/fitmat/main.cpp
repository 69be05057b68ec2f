#include "commands.h"

#include <fitmat/core/error.h>
#include <fitmat_version.h>

#include <fstream>
#include <iostream>
#include <sstream>
#include <vector>

using namespace fitmat::cli;

void fitmat::cli::warn(const std::string &message) { std::cerr << "fitmat: warning: " << message << "\n"; }

fm_backend fitmat::cli::backend_option(const std::string &name) {
    if (name == "auto") return FM_BACKEND_AUTO;
    if (name == "cpu") return FM_BACKEND_CPU;
    if (name == "vulkan") return FM_BACKEND_VULKAN;
    throw CLI::ValidationError("--backend", "auto, cpu or vulkan");
}

fm::Context fitmat::cli::open_context(const std::string &backend, bool quiet, fm::Context::Progress progress) {
    const fm_backend b = backend_option(backend);
    auto log = [quiet](int level, const std::string &message) {
        if (level == 2) warn(message);
        else if (!quiet) std::cerr << "fitmat: " << message << "\n";
    };
    return fm::Context(b, -1, log, std::move(progress));
}

std::string fitmat::cli::read_text(const std::string &file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) throw fm::Error(FM_ERR_BAD_INPUT, file + ": cannot open file");
    std::ostringstream ss;
    ss << in.rdbuf();
    if (in.bad()) throw fm::Error(FM_ERR_BAD_INPUT, file + ": cannot read file");
    return ss.str();
}

int main(int argc, char **argv) {
    CLI::App app{"fitmat " FITMAT_VERSION_STRING ": LiDAR scans of material samples into simulated (MDL) materials"};
    app.set_version_flag("--version", FITMAT_VERSION_STRING);
    app.require_subcommand(1);
    std::vector<std::pair<CLI::App *, Runner>> commands;
    auto add = [&](Runner (*f)(CLI::App &)) {
        Runner r = f(app);
        commands.emplace_back(app.get_subcommands({}).back(), std::move(r));
    };
    add(add_synth);
    add(add_grids);
    add(add_fit);
    add(add_simulate);
    add(add_diagnose);
    add(add_batch);
    add(add_calibrate);
    add(add_bench);
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError &e) {
        int code = app.exit(e);
        return code == 0 ? kExitOk : kExitUsage;
    }
    try {
        for (auto &[sub, run] : commands)
            if (sub->parsed()) return run();
    } catch (const CLI::Error &e) {
        std::cerr << "fitmat: usage: " << e.what() << "\n";
        return kExitUsage;
    } catch (const fm::Error &e) {
        // A C API call failed; its message names the file or argument at fault.
        if (e.status() == FM_ERR_INTERNAL) std::cerr << "fitmat: internal error: " << e.what() << "\n";
        else std::cerr << "fitmat: error: " << e.what() << "\n";
        return kExitBadInput;
    } catch (const fitmat::Error &e) {
        std::cerr << "fitmat: error: " << e.what() << "\n";
        return kExitBadInput;
    } catch (const std::exception &e) {
        std::cerr << "fitmat: internal error: " << e.what() << "\n";
        return kExitBadInput;
    }
    return kExitUsage;
}
