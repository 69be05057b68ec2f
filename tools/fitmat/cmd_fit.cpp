#include "commands.h"
#include <fitmat/core/error.h>
#include <fitmat/core/option_rules.h>
#include <fitmat/grid/grid_spec.h>
#include <fitmat/model/material.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

namespace fitmat::cli {

void add_fit_options(CLI::App *cmd, FitArgs &a) {
    cmd->add_option("--grid", a.grid, "grid size N, " + fitmat::grid_size_range())->capture_default_str();
    cmd->add_option("--encoding", a.encoding, "factor textures: u8 (PNG, the paper's), u16 (PNG), float (EXR)")->capture_default_str();
    cmd->add_option("--optimizer", a.optimizer, "NLopt refinement: neldermead, sbplx, bobyqa, cobyla, direct, crs2")->capture_default_str();
    cmd->add_option("--glossy", a.glossy, "glossy base family: simple_glossy, ggx, beckmann")->capture_default_str();
    cmd->add_option("--diffuse-model", a.diffuse, "fujii (MDL SDK 2024.1+) or classic (up to 2024.0)")->capture_default_str();
    cmd->add_option("--folds", a.folds, "k-fold over steps for the held-out error (0: skip)")->capture_default_str();
    cmd->add_option("--base", a.base,
                    "physical: the sample's physical model (a body of one family, GGX lobes where held-out steps need them, the per-cell "
                    "albedo), the factors its residual; single: the paper's one-family base by grid search and NLopt")
        ->capture_default_str();
    cmd->add_option("--smoothing", a.smoothing, "Gaussian smoothing of the factor curves: off, auto (the held-out best), or degrees")
        ->capture_default_str();
}

fm_fit_options fit_options(const FitArgs &a, bool correct) {
    fm_fit_options o = FM_FIT_OPTIONS_INIT;
    if (!fitmat::valid_grid_size(a.grid)) throw CLI::ValidationError("--grid", "must be " + fitmat::grid_size_range());
    o.grid = a.grid;
    fitmat::Encoding e;
    try {
        e = fitmat::parse_encoding(a.encoding);
    } catch (const fitmat::Error &ex) {
        throw CLI::ValidationError("--encoding", ex.what());
    }
    o.encoding = e == fitmat::Encoding::u8 ? FM_ENCODING_U8 : e == fitmat::Encoding::u16 ? FM_ENCODING_U16 : FM_ENCODING_FLOAT;
    o.optimizer = a.optimizer.c_str();
    o.glossy = a.glossy.c_str();
    if (a.diffuse != "fujii" && a.diffuse != "classic") throw CLI::ValidationError("--diffuse-model", "fujii or classic");
    o.classic_diffuse = a.diffuse == "classic";
    if (auto why = fitmat::rules::folds(a.folds, true); !why.empty()) throw CLI::ValidationError("--folds", why);
    o.folds = a.folds;
    if (a.smoothing == "off") o.smoothing_deg = 0;
    else if (a.smoothing == "auto") o.smoothing_deg = -1;
    else {
        try {
            o.smoothing_deg = std::stod(a.smoothing);
        } catch (const std::exception &) {
            throw CLI::ValidationError("--smoothing", "off, auto or a width in degrees");
        }
        if (!(o.smoothing_deg >= 0)) throw CLI::ValidationError("--smoothing", "off, auto or a width in degrees");
    }
    if (auto why = fitmat::rules::smoothing_deg(o.smoothing_deg, a.folds); !why.empty()) throw CLI::ValidationError("--smoothing", why);
    o.correct = correct ? 1 : 0;
    if (a.base != "physical" && a.base != "single") throw CLI::ValidationError("--base", "physical or single");
    o.single_base = a.base == "single" ? 1 : 0;
    return o;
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
                "DIR/diagnosis.json and DIR/diagnosis/report.html the diagnosis. A beam measured wider than the\n"
                "datasheet is recorded there but not applied: factors simulated under it deconvolve the scan's\n"
                "noise. --no-correct skips all of this.\n"
                "Writes DIR/<name>.mdl, DIR/textures/cell_<i>_<j>.png|exr (row 0 = bottom), DIR/material.json and\n"
                "DIR/fit.json: parameters, grid search and optimizer runs, in-sample metrics per encoding with\n"
                "their clipping and quantisation, and the held-out (k-fold over steps) error per smoothing width.\n"
                "DIR/report.html shows curves, error maps, reward maps and the optimizer and encoding tables.");
    return [a]() {
        const fm_fit_options o = fit_options(a->f, !a->no_correct);
        fm::Context ctx = open_context(a->backend);
        fm::Scan scan = fm::Scan::open(ctx, a->dataset);
        const nlohmann::json r = nlohmann::json::parse(fm::fit_folder(ctx, scan, o, a->out));
        const auto &c = r["corrections"];
        if (c.is_object() && !c.value("effects", nlohmann::json::array()).empty())
            std::fprintf(stderr, "fitmat: corrected for %s\n", c.dump().c_str());
        const auto &b = r["base"];
        const auto &m = r["metrics"]["in_sample"];
        std::printf("%s: %s base, value %.4f, roughness %.4f", r["material"].get<std::string>().c_str(), b["family"].get<std::string>().c_str(),
                    double(b["value"]), double(b["roughness"]));
        if (b.contains("lobe"))
            std::printf(", %s lobe %.4f at roughness %.4f", b["lobe"]["family"].get<std::string>().c_str(), double(b["lobe"]["weight"]),
                        double(b["lobe"]["roughness"]));
        if (b.contains("lobe2"))
            std::printf(" and %.4f at roughness %.4f", double(b["lobe2"]["weight"]), double(b["lobe2"]["roughness"]));
        std::printf(" (by %s); in-sample MRE %.2f%%, RMSE %.3g W", b["chosen_by"].get<std::string>().c_str(), 100 * double(m["mre"]),
                    double(m["rmse_w"]));
        if (!r["held_out"].is_null())
            std::printf("; held-out MRE %.2f%% (smoothing %.1f deg would gain %.0f%% RMSE)", 100 * double(r["held_out"]["unsmoothed_mre"]),
                        double(r["held_out"]["best_smoothing_deg"]), 100 * double(r["held_out"]["smoothing_gain"]));
        if (!r["reproduction"]["reproduces"].get<bool>()) std::printf("; DOES NOT REPRODUCE ITS SCAN (%s)", r["reproduction"]["why"].get<std::string>().c_str());
        std::printf(" -> %s\n", a->out.c_str());
        for (const auto &w : r.value("warnings", nlohmann::json::array())) warn(w.get<std::string>());
        return kExitOk;
    };
}

} // namespace fitmat::cli
