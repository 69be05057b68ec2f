#include "commands.h"

#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/fit/simulate.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/scan/dataset.h>

#include <cstdio>
#include <iostream>
#include <memory>

namespace fitmat::cli {

Runner add_simulate(CLI::App &app) {
    auto *cmd = app.add_subcommand("simulate", "Scan a fitted material under an experiment description; write fitmat-scan/1");
    struct Args { std::string material, experiment, out, noise = "off", backend = "auto", compare, json; ScanOptions o; double threshold = NAN; };
    auto a = std::make_shared<Args>();
    cmd->add_option("--material", a->material, "material folder written by fitmat fit")->required();
    cmd->add_option("--experiment", a->experiment, "experiment.json: poses, scan raster, sensor (its clouds are not read)")->required();
    cmd->add_option("--out", a->out, "dataset folder to write (replaced whole if it exists)")->required();
    cmd->add_option("--noise", a->noise, "off: each return carries its expected value; on: speckle and range noise")->capture_default_str();
    cmd->add_option("--seed", a->o.seed, "random seed for --noise on")->capture_default_str();
    cmd->add_option("--threshold", a->threshold, "detection threshold in digits (default: every hit returns)");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->add_option("--compare", a->compare, "a measured dataset of the same experiment: print how well the simulation predicts it");
    cmd->add_option("--json", a->json, "with --compare: write the comparison here as JSON");
    cmd->footer("The material's N x N cells are laid over the experiment's ROI. Only the sample is simulated: no holder,\n"
                "clamps or background. --compare grids the simulated and the measured scan alike (eqs. 2-3, the\n"
                "material's grid) and reports the paper's metrics over the measured scan's step limit: the prediction\n"
                "error of a material on a scan it was not fitted on (issue 6: a second scan of the same sample).");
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
        if (!a->compare.empty()) {
            Dataset measured = load_dataset(a->compare);
            GridSet ref = compute_grids(measured, m.grid), sim = compute_grids(read_dataset(a->out), m.grid);
            GridMetrics gm = compare_power(ref.power, std::span<const double>(sim.power), ref.cells(), ref.step_limit);
            nlohmann::json j = {{"material", a->material}, {"measured", a->compare}, {"grid", m.grid}, {"step_limit", gm.step_limit},
                                {"mre", gm.mean_mre}, {"rmse_w", gm.mean_rmse}, {"mae_w", gm.mean_mae},
                                {"corrections", m.metadata.value("corrections", nlohmann::json::object())}};
            std::printf("prediction of %s: MRE %.2f%%, RMSE %.3g W over %d steps\n", a->compare.c_str(), 100 * gm.mean_mre, gm.mean_rmse,
                        gm.step_limit);
            if (!a->json.empty()) write_file_atomically(a->json, j.dump(1) + "\n");
        }
        return kExitOk;
    };
}

} // namespace fitmat::cli
