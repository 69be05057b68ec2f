#include "commands.h"

#include <fitmat/core/error.h>
#include <fitmat_version.h>

#include <iostream>
#include <vector>

using namespace fitmat::cli;

void fitmat::cli::warn(const std::string &message) { std::cerr << "fitmat: warning: " << message << "\n"; }

fitmat::Dataset fitmat::cli::load_dataset(const std::string &folder) {
    Dataset d = read_dataset(folder);
    for (const auto &w : d.warnings) warn(w);
    return d;
}

std::unique_ptr<fitmat::Engine> fitmat::cli::open_engine(const std::string &backend) {
    std::string why;
    auto engine = make_engine(parse_backend(backend), &why);
    std::cerr << "fitmat: backend " << engine->name() << " (" << why << ")\n";
    return engine;
}

std::function<void(const std::string &, double)> fitmat::cli::stage_printer() {
    auto last = std::make_shared<std::string>();
    return [last](const std::string &stage, double) {
        if (stage != *last) std::cerr << "fitmat: " << stage << "\n";
        *last = stage;
    };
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
    } catch (const fitmat::Error &e) {
        std::cerr << "fitmat: error: " << e.what() << "\n";
        return kExitBadInput;
    } catch (const std::exception &e) {
        std::cerr << "fitmat: internal error: " << e.what() << "\n";
        return kExitBadInput;
    }
    return kExitUsage;
}
