#include "commands.h"

#include <fitmat/core/atomic_output.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <iostream>
#include <memory>

namespace fitmat::cli {

Runner add_simulate(CLI::App &app) {
    auto *cmd = app.add_subcommand("simulate", "Scan a fitted material under an experiment description; write fitmat-scan/1");
    struct Args { std::string material, experiment, out, noise = "off", backend = "auto", compare, json; std::uint64_t seed = 1; double threshold = NAN; };
    auto a = std::make_shared<Args>();
    cmd->add_option("--material", a->material, "material folder written by fitmat fit")->required();
    cmd->add_option("--experiment", a->experiment, "experiment.json: poses, scan raster, sensor (its clouds are not read)")->required();
    cmd->add_option("--out", a->out, "dataset folder to write (replaced whole if it exists)")->required();
    cmd->add_option("--noise", a->noise, "off: each return carries its expected value; on: speckle and range noise")->capture_default_str();
    cmd->add_option("--seed", a->seed, "random seed for --noise on")->capture_default_str();
    cmd->add_option("--threshold", a->threshold, "detection threshold in digits (default: every hit returns)");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->add_option("--compare", a->compare, "a measured dataset of the same experiment: print how well the simulation predicts it");
    cmd->add_option("--json", a->json, "with --compare: write the comparison here as JSON");
    cmd->footer("The material's N x N cells are laid over the experiment's ROI. Only the sample is simulated: no holder,\n"
                "clamps or background. --compare grids the simulated and the measured scan alike (eqs. 2-3, the\n"
                "material's grid) and reports the paper's metrics over the measured scan's step limit: the prediction\n"
                "error of a material on a scan it was not fitted on (a second scan of the same sample). An experiment\n"
                "without sensor.radiometric_constant is scanned at the K the material's reflectances are relative to\n"
                "(material.json's metadata.sensor).");
    return [a]() {
        if (a->noise != "on" && a->noise != "off") throw CLI::ValidationError("--noise", "on or off");
        if (!std::isnan(a->threshold) && !(a->threshold >= 0 && std::isfinite(a->threshold)))
            throw CLI::ValidationError("--threshold", "must be 0 or more digits");
        fm_simulate_options o = FM_SIMULATE_OPTIONS_INIT;
        o.noise = a->noise == "on";
        o.seed = a->seed;
        o.threshold_digits = std::isnan(a->threshold) ? -1 : a->threshold;
        o.experiment_name = a->experiment.c_str();
        fm::Material m = fm::Material::load(a->material);
        const std::string experiment = read_text(a->experiment);
        fm::Context ctx = open_context(a->backend, true);
        const std::size_t n = fm::simulate(ctx, m, experiment, a->out, o);
        // The library has read and checked the experiment; its step count is all this needs.
        const std::size_t steps = nlohmann::json::parse(experiment)["steps"].size();
        std::cout << "wrote " << a->out << ": " << steps << " steps, " << n << " returns of " << m.name() << "\n";
        if (!a->compare.empty()) {
            const fm::Context silent(FM_BACKEND_CPU);   // the scan just written: its warnings are not the user's input's
            fm::Scan simulated = fm::Scan::open(silent, a->out);
            fm::Scan measured = fm::Scan::open(ctx, a->compare);
            nlohmann::json j = nlohmann::json::parse(fm::compare(m, measured, simulated));
            j["material"] = a->material;
            j["measured"] = a->compare;
            std::printf("prediction of %s: MRE %.2f%%, RMSE %.3g W over %d steps\n", a->compare.c_str(), 100 * double(j["mre"]),
                        double(j["rmse_w"]), j["step_limit"].get<int>());
            if (!a->json.empty()) write_file_atomically(a->json, j.dump(1) + "\n");
        }
        return kExitOk;
    };
}

} // namespace fitmat::cli
