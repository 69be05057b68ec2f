#include "commands.h"

#include <fitmat/fit/simulate.h>
#include <fitmat/scan/dataset.h>

#include <iostream>
#include <memory>

namespace fitmat::cli {

Runner add_simulate(CLI::App &app) {
    auto *cmd = app.add_subcommand("simulate", "Scan a fitted material under an experiment description; write fitmat-scan/1");
    struct Args { std::string material, experiment, out, noise = "off", backend = "auto"; ScanOptions o; double threshold = NAN; };
    auto a = std::make_shared<Args>();
    cmd->add_option("--material", a->material, "material folder written by fitmat fit")->required();
    cmd->add_option("--experiment", a->experiment, "experiment.json: poses, scan raster, sensor (its clouds are not read)")->required();
    cmd->add_option("--out", a->out, "dataset folder to write (replaced whole if it exists)")->required();
    cmd->add_option("--noise", a->noise, "off: each return carries its expected value; on: speckle and range noise")->capture_default_str();
    cmd->add_option("--seed", a->o.seed, "random seed for --noise on")->capture_default_str();
    cmd->add_option("--threshold", a->threshold, "detection threshold in digits (default: every hit returns)");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->footer("The material's N x N cells are laid over the experiment's ROI. Only the sample is simulated: no holder,\n"
                "clamps or background.");
    return [a]() {
        if (a->noise != "on" && a->noise != "off") throw CLI::ValidationError("--noise", "on or off");
        a->o.noise = a->noise == "on";
        if (std::isfinite(a->threshold)) a->o.threshold_digits = a->threshold;
        Material m = read_material(a->material);
        Experiment e = read_experiment(a->experiment);
        std::string why;
        auto engine = make_engine(parse_backend(a->backend), &why);
        auto clouds = scan_material(*engine, m, e, a->o);
        write_dataset(a->out, e, clouds);
        std::size_t n = 0;
        for (const auto &c : clouds) n += c.size();
        std::cout << "wrote " << a->out << ": " << e.steps.size() << " steps, " << n << " returns of " << m.name << "\n";
        return kExitOk;
    };
}

} // namespace fitmat::cli
