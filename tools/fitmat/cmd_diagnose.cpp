#include "commands.h"
#include <fitmat/grid/grid_spec.h>

#include <fitmat/core/atomic_output.h>
#include <fitmat/core/option_rules.h>

#include <nlohmann/json.hpp>

#include <cstdio>
#include <iostream>
#include <memory>

namespace fitmat::cli {

namespace {

std::string joined(const std::vector<std::string> &names) {
    std::string s;
    for (const auto &n : names) s += (s.empty() ? "" : ",") + n;
    return s;
}

} // namespace

Runner add_diagnose(CLI::App &app) {
    auto *cmd = app.add_subcommand("diagnose", "Say what the simulation gets wrong: fit a physical model, name the effects it misses");
    struct Args {
        std::string dataset, json, report, backend = "auto", effect_list, family_list;
        std::vector<std::string> effects, families;
        fm_diagnose_options o = FM_DIAGNOSE_OPTIONS_INIT;
    };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->dataset, "fitmat-scan/1 folder")->required();
    cmd->add_option("--grid", a->o.grid, "grid size N, " + fitmat::grid_size_range())->capture_default_str();
    cmd->add_option("--json", a->json, "write the findings as JSON to FILE ('-' for standard output)");
    cmd->add_option("--report", a->report, "write report.html with residual plots to this folder (replaced whole)");
    cmd->add_option("--folds", a->o.folds, "k-fold over steps for the held-out error, 2 or more")->capture_default_str();
    cmd->add_option("--effects", a->effects, "candidate effects to try, comma-separated (default: all)")->delimiter(',')->allow_extra_args(false);
    cmd->add_option("--families", a->families, "base families the baseline tries, comma-separated (default: all five)")->delimiter(',')->allow_extra_args(false);
    cmd->add_option("--min-gain", a->o.min_gain, "smallest held-out gain a finding needs, 0..1")->capture_default_str();
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    const nlohmann::json known = nlohmann::json::parse(fm::diagnose_effects());
    std::string list;
    for (const auto &e : known) {
        list += "    " + e["name"].get<std::string>() + " (";
        for (std::size_t i = 0; i < e["parameters"].size(); ++i)
            list += (i ? ", " : "") + e["parameters"][i]["name"].get<std::string>() + " " + e["parameters"][i]["unit"].get<std::string>();
        list += "): " + e["meaning"].get<std::string>() + "\n";
    }
    cmd->footer("Fits one base BSDF family with shared roughness and a per-cell albedo under the datasheet's sensor\n"
                "and the nominal poses, then adds, one at a time, the candidate effect with the largest significant\n"
                "held-out gain (k-fold over steps: paired z > 3 on held-out residuals, quasi-BIC down by more than 10,\n"
                "held-out gain at most twice the in-sample gain).\n"
                "A ceiling or geometry effect must also explain what no curve along the angle can: under a free angular\n"
                "shape of the sample (a Lambertian base times one 360-row curve shared by every cell, times the albedo\n"
                "map, fitted per fold) it must predict the held-out steps better (paired z > 3), and its 95% interval\n"
                "must leave out the value without it (offset and tilt 0, max_digits).\n"
                "angle_offset and holder_tilt are searched under that shape itself ('free_shape' in the JSON), with a\n"
                "linear receiver (a detection threshold in the model is left out), and may pass where the base family's\n"
                "quasi-BIC at their value also falls by 10 (and they gain 0.2% of the free shape's likelihood), or on a\n"
                "free-shape gain of 15% alone.\n"
                "A detection_threshold, once named, is searched again under that shape; the finding keeps the family's\n"
                "value and counts the two models' difference into its uncertainty.\n"
                "The residuals are every window's power and missing fraction, and every return's range against the\n"
                "range at which its ray meets the model's plane (up to 70 deg), so a wrong pose shows where the plate is.\n"
                "beam_divergence is measured on the plate's edges (knife edge: the returns across them, 'beam_width' in\n"
                "the JSON, plotted in the report) wherever the scan reaches them, and is never fitted to the grids (a scan\n"
                "with no measurable edge names no beam); it is named when its 95% interval lies above 1.5 times the\n"
                "datasheet's divergence.\n"
                "saturation is read from the readings where they pile onto one reading below max_digits (50 returns or\n"
                "more, 10 times each of the five readings below): the ceiling is that reading, named before the stages.\n"
                "Then tests the final model's residuals against incidence angle, u, v, range, time_s, intensity level,\n"
                "missing fraction and number of returns (binned means, permutation p-value, Holm over the eight);\n"
                "each that still explains them is an 'unexplained' entry, in words.\n"
                "Effects:\n" + list);
    return [a, known]() {
        if (!fitmat::valid_grid_size(a->o.grid)) throw CLI::ValidationError("--grid", "must be " + fitmat::grid_size_range());
        if (auto e = fitmat::rules::folds(a->o.folds, false); !e.empty()) throw CLI::ValidationError("--folds", e);
        if (auto e = fitmat::rules::min_gain(a->o.min_gain); !e.empty()) throw CLI::ValidationError("--min-gain", e);
        // Named before the scan is read, which may take a while.
        for (const auto &e : a->effects) {
            bool found = false;
            for (const auto &k : known) found = found || k["name"] == e;
            if (!found) throw fm::Error(FM_ERR_BAD_INPUT, "--effects: unknown effect '" + e + "' (fitmat diagnose --help lists them)");
        }
        a->effect_list = joined(a->effects);
        a->family_list = joined(a->families);
        a->o.effects = a->effects.empty() ? nullptr : a->effect_list.c_str();
        a->o.families = a->families.empty() ? nullptr : a->family_list.c_str();
        a->o.report_folder = a->report.empty() ? nullptr : a->report.c_str();
        fm::Context ctx = open_context(a->backend);
        fm::Scan scan = fm::Scan::open(ctx, a->dataset);
        const std::string text = fm::diagnose(ctx, scan, a->o) + "\n";
        const nlohmann::json report = nlohmann::json::parse(text);
        if (a->json == "-") std::cout << text;
        else if (!a->json.empty()) write_file_atomically(a->json, text);
        const auto &b = report["baseline"];
        std::FILE *o = a->json == "-" ? stderr : stdout;
        std::fprintf(o, "%s: baseline %s, roughness %.3f, held-out RMS %.2f (noise units)\n", scan.material().c_str(),
                     b["family"].get<std::string>().c_str(), double(b["roughness"]), double(b["heldout_rmse"]));
        for (const auto &f : report["findings"]) {
            std::string ps;
            for (auto it = f["parameters"].begin(); it != f["parameters"].end(); ++it) {
                char buf[96];
                std::snprintf(buf, sizeof buf, "%s%s %.4g +- %.2g", ps.empty() ? "" : ", ", it.key().c_str(), double(it.value()),
                              double(f["uncertainty"][it.key()]));
                ps += buf;
            }
            std::fprintf(o, "  found %s: %s; held-out %.2f -> %.2f (gain %.0f%%)\n", f["effect"].get<std::string>().c_str(), ps.c_str(),
                         double(f["heldout_rmse_before"]), double(f["heldout_rmse_after"]), 100 * double(f["gain"]));
            if (f.contains("note")) std::fprintf(o, "    (%s)\n", f["note"].get<std::string>().c_str());
        }
        for (const auto &v : report["base_revisions"])
            std::fprintf(o, "  base revised (not a finding): %s roughness %.3f -> %s roughness %.3f; held-out %.2f -> %.2f\n",
                         v["from"]["family"].get<std::string>().c_str(), double(v["from"]["roughness"]),
                         v["to"]["family"].get<std::string>().c_str(), double(v["to"]["roughness"]), double(v["heldout_rmse_before"]),
                         double(v["heldout_rmse_after"]));
        if (!report["base_revisions"].empty()) {
            // A revision refits the findings' parameters too: the final model's values.
            const auto &m = report["model"];
            char base[128];
            std::snprintf(base, sizeof base, "%s roughness %.3f", m["family"].get<std::string>().c_str(), double(m["roughness"]));
            std::string ps = base;
            if (m.contains("effects"))
                for (auto e = m["effects"].begin(); e != m["effects"].end(); ++e)
                    for (auto it = e.value().begin(); it != e.value().end(); ++it) {
                        char buf[128];
                        std::snprintf(buf, sizeof buf, "; %s.%s %.4g", e.key().c_str(), it.key().c_str(), double(it.value()));
                        ps += buf;
                    }
            std::fprintf(o, "  final model: %s\n", ps.c_str());
        }
        if (report["findings"].empty()) std::fprintf(o, "  no finding: the baseline explains the data\n");
        for (const auto &u : report["unexplained"])
            std::fprintf(o, "  unexplained along %s (p = %.2g): %s\n", u["covariate"].get<std::string>().c_str(), double(u["p_value"]),
                         u["description"].get<std::string>().c_str());
        return kExitOk;
    };
}

} // namespace fitmat::cli
