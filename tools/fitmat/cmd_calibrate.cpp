#include "commands.h"

#include <fitmat/core/atomic_output.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <memory>

namespace fitmat::cli {

Runner add_calibrate(CLI::App &app) {
    auto *cmd = app.add_subcommand("calibrate", "Estimate the radiometric constant K from a scan of a calibration panel");
    struct Args { std::string panel, write, json, backend = "auto"; };
    auto a = std::make_shared<Args>();
    cmd->add_option("PANEL_DATASET", a->panel, "fitmat-scan/1 folder of a Lambertian panel with sample.reference_reflectance")->required();
    cmd->add_option("--write", a->write, "dataset whose experiment.json gets sensor.radiometric_constant (atomically)");
    cmd->add_option("--json", a->json, "write the calibration (K, its 1-sigma uncertainty, what was used) to this file");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->footer("K is the constant of P = K f cos(theta) / R^2 (W m^2 sr) that makes fitted reflectances absolute.\n"
                "The panel is simulated as a Lambertian of its reflectance (f = rho / pi) with K = 1 under its own\n"
                "experiment; K is the least-squares scale of those grids onto the measured ones within the step limit,\n"
                "readings at the receiver's ceiling left out. Its uncertainty is a bootstrap over whole steps.\n"
                "A scan taken with the same sensor at the same settings can then be given K with --write.");
    return [a]() {
        fm::Context ctx = open_context(a->backend);
        fm::Scan panel = fm::Scan::open(ctx, a->panel);
        const std::string text = fm::calibrate(ctx, panel);
        const nlohmann::json r = nlohmann::json::parse(text);
        if (!a->json.empty()) write_file_atomically(a->json, text + "\n");
        if (!a->write.empty()) fm::set_radiometric_constant(a->write, r["radiometric_constant"]);
        std::printf("%s: K = %.6g +- %.2g W m^2 sr (1 sigma, %d steps, panel reflectance %.3g)%s%s\n", a->panel.c_str(),
                    double(r["radiometric_constant"]), double(r["uncertainty"]), int(r["steps_used"]), double(r["reference_reflectance"]),
                    a->write.empty() ? "" : " -> ", a->write.empty() ? "" : (a->write + "/experiment.json").c_str());
        return kExitOk;
    };
}

} // namespace fitmat::cli
