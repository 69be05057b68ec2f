#include "commands.h"

#include <fitmat/core/error.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/fit/fit.h>
#include <fitmat/report/diagnosis_report.h>
#include <fitmat/model/bsdf.h>
#include <fitmat/report/fit_report.h>

#include <cstdio>
#include <iostream>
#include <memory>

namespace fitmat::cli {

void add_fit_options(CLI::App *cmd, FitArgs &a) {
    cmd->add_option("--grid", a.o.grid, "grid size N, 1..64")->capture_default_str();
    cmd->add_option("--encoding", a.encoding, "factor textures: u8 (PNG, the paper's), u16 (PNG), float (EXR)")->capture_default_str();
    cmd->add_option("--optimizer", a.o.optimizer, "NLopt refinement: neldermead, sbplx, bobyqa, cobyla, direct, crs2")->capture_default_str();
    cmd->add_option("--glossy", a.o.glossy, "glossy base family: simple_glossy, ggx, beckmann")->capture_default_str();
    cmd->add_option("--diffuse-model", a.diffuse, "fujii (MDL SDK 2024.1+) or classic (up to 2024.0)")->capture_default_str();
    cmd->add_option("--folds", a.o.folds, "k-fold over steps for the held-out error (0: skip)")->capture_default_str();
    cmd->add_option("--smoothing", a.smoothing, "Gaussian smoothing of the factor curves: off, auto (the held-out best), or degrees")
        ->capture_default_str();
}

FitOptions fit_options(FitArgs &a) {
    if (a.o.grid < 1 || a.o.grid > 64) throw CLI::ValidationError("--grid", "must be 1..64");
    a.o.encoding = parse_encoding(a.encoding);
    nlopt_algorithm(a.o.optimizer);
    if (a.diffuse != "fujii" && a.diffuse != "classic") throw CLI::ValidationError("--diffuse-model", "fujii or classic");
    a.o.classic_diffuse = a.diffuse == "classic";
    if (a.smoothing == "off") a.o.smoothing_deg = 0;
    else if (a.smoothing == "auto") a.o.smoothing_deg = -1;
    else {
        try {
            a.o.smoothing_deg = std::stod(a.smoothing);
        } catch (const std::exception &) {
            throw CLI::ValidationError("--smoothing", "off, auto or a width in degrees");
        }
        if (!(a.o.smoothing_deg >= 0 && a.o.smoothing_deg <= 45)) throw CLI::ValidationError("--smoothing", "0..45 degrees");
    }
    if (a.smoothing == "auto" && a.o.folds < 2) throw CLI::ValidationError("--smoothing", "auto needs --folds of 2 or more");
    return a.o;
}

Runner add_fit(CLI::App &app) {
    auto *cmd = app.add_subcommand("fit", "Fit base parameters and measured factors; write an MDL material folder");
    struct Args { std::string dataset, out, backend = "auto"; bool no_correct = false; FitArgs f; };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->dataset, "fitmat-scan/1 folder")->required();
    cmd->add_option("--out", a->out, "material folder to write (replaced whole if it exists)")->required();
    add_fit_options(cmd, a->f);
    cmd->add_flag("--no-correct", a->no_correct, "fit without diagnosing first: the factors then absorb the sensor's and the holder's errors");
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    cmd->footer("First diagnoses the scan (as `fitmat diagnose` at the same grid) and computes the factors under\n"
                "the sensor and geometry it found (threshold, ceiling, turntable offset, holder tilt), so that the\n"
                "material describes the sample; material.json's metadata.corrections and fit.json record them, and\n"
                "DIR/diagnosis.json and DIR/diagnosis/report.html the diagnosis. --no-correct skips all of this.\n"
                "Writes DIR/<name>.mdl, DIR/textures/cell_<i>_<j>.png|exr (row 0 = bottom), DIR/material.json and\n"
                "DIR/fit.json: parameters, grid search and optimizer runs, in-sample metrics per encoding with\n"
                "their clipping and quantisation, and the held-out (k-fold over steps) error per smoothing width.\n"
                "DIR/report.html shows curves, error maps, reward maps and the optimizer and encoding tables.");
    return [a]() {
        FitOptions o = fit_options(a->f);
        Dataset d = load_dataset(a->dataset);
        auto engine = open_engine(a->backend);
        diagnose::ForFit dg;
        std::vector<std::pair<std::string, std::string>> files;
        if (!a->no_correct) {
            auto say = stage_printer();
            dg = diagnose::diagnose_for_fit(d, o.grid, *engine, [&](const std::string &s, double x) { say("diagnose: " + s, x); });
            o.corrections = diagnose::corrections(dg.diagnosis);
            files.emplace_back("diagnosis.json", dg.diagnosis.report.dump(1) + "\n");
        }
        FitResult r = fit_dataset(d, o, *engine, stage_printer());
        files.emplace_back("fit.json", r.report.dump(1) + "\n");
        write_material(a->out, r.material, files, [&](const std::filesystem::path &dir) {
            report::write_fit_report(dir, r);
            if (dg.problem) report::write_diagnosis_report(dir / "diagnosis", *dg.problem, dg.diagnosis);
        });
        if (o.corrections.any()) std::fprintf(stderr, "fitmat: corrected for %s\n", o.corrections.json().dump().c_str());
        const auto &m = r.report["metrics"]["in_sample"];
        std::printf("%s: %s base, value %.4f, roughness %.4f (by %s); in-sample MRE %.2f%%, RMSE %.3g W", r.material.name.c_str(),
                    bsdf_family(r.material.family).name.c_str(), r.material.value, r.material.roughness,
                    r.report["base"]["chosen_by"].get<std::string>().c_str(), 100 * double(m["mre"]), double(m["rmse_w"]));
        if (!r.report["held_out"].is_null())
            std::printf("; held-out MRE %.2f%% (smoothing %.1f deg would gain %.0f%% RMSE)", 100 * double(r.report["held_out"]["unsmoothed_mre"]),
                        double(r.report["held_out"]["best_smoothing_deg"]), 100 * double(r.report["held_out"]["smoothing_gain"]));
        std::printf(" -> %s\n", a->out.c_str());
        return kExitOk;
    };
}

} // namespace fitmat::cli
