#include "commands.h"

#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/model/bsdf.h>
#include <fitmat/report/diagnosis_report.h>

#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

namespace fitmat::cli {

Runner add_diagnose(CLI::App &app) {
    auto *cmd = app.add_subcommand("diagnose", "Say what the simulation gets wrong: fit a physical model, name the effects it misses");
    struct Args { std::string dataset, json, report, backend = "auto"; std::vector<std::string> effects, families; diagnose::Options o; };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->dataset, "fitmat-scan/1 folder")->required();
    cmd->add_option("--grid", a->o.grid, "grid size N, 1..64")->capture_default_str();
    cmd->add_option("--json", a->json, "write the findings as JSON to FILE ('-' for standard output)");
    cmd->add_option("--report", a->report, "write report.html with residual plots to this folder (replaced whole)");
    cmd->add_option("--folds", a->o.folds, "k-fold over steps for the held-out error, 2 or more")->capture_default_str();
    cmd->add_option("--effects", a->effects, "candidate effects to try (default: all)")->delimiter(',');
    cmd->add_option("--families", a->families, "base families the baseline tries (default: all five)")->delimiter(',');
    cmd->add_option("--min-gain", a->o.min_gain, "smallest held-out gain a finding needs, 0..1")->capture_default_str();
    cmd->add_option("--backend", a->backend, "auto, cpu, vulkan")->capture_default_str();
    std::string list;
    for (const auto &e : diagnose::effects()) {
        list += "    " + e.name + " (";
        for (std::size_t i = 0; i < e.parameters.size(); ++i)
            list += (i ? ", " : "") + e.parameters[i].name + " " + e.parameters[i].unit;
        list += "): " + e.meaning + "\n";
    }
    list += std::string("    ") + diagnose::kSubcellFeature +
            " (u_m m, v_m m, width_m m, contrast 1): structure smaller than a grid cell, found in the returns\n"
            "        that land on it; the finding gives its place and the grid that would resolve it\n";
    cmd->footer("Fits one base BSDF family with shared roughness and a per-cell albedo under the datasheet's sensor\n"
                "and the nominal poses, then adds, one at a time, the candidate effect with the largest significant\n"
                "held-out gain (k-fold over steps: paired z > 3 on held-out residuals, quasi-BIC down by more than 10).\n"
                "Then tests the final model's residuals against incidence angle, u, v, range, time_s, intensity level,\n"
                "missing fraction and number of returns (binned means, permutation p-value, Holm over the eight);\n"
                "each that still explains them is an 'unexplained' entry, in words.\n"
                "Effects:\n" + list);
    return [a]() {
        if (a->o.grid < 1 || a->o.grid > 64) throw CLI::ValidationError("--grid", "must be 1..64");
        if (a->o.folds < 2 || a->o.folds > 30) throw CLI::ValidationError("--folds", "must be 2..30");
        if (!(a->o.min_gain >= 0 && a->o.min_gain < 1)) throw CLI::ValidationError("--min-gain", "must be 0..1");
        for (const auto &e : a->effects)
            if (e != diagnose::kSubcellFeature) diagnose::find_effect(e);
        a->o.candidates = a->effects;
        for (const auto &f : a->families) a->o.families.push_back(bsdf_family(f).id);
        Dataset d = load_dataset(a->dataset);
        auto engine = open_engine(a->backend);
        diagnose::Problem problem(d, a->o.grid, *engine, a->o.simulation);
        auto r = diagnose::diagnose(problem, a->o, stage_printer());
        std::string text = r.report.dump(1) + "\n";
        if (a->json == "-") std::cout << text;
        else if (!a->json.empty()) write_file_atomically(a->json, text);
        if (!a->report.empty()) report::write_diagnosis_report(a->report, problem, r);
        const auto &b = r.report["baseline"];
        std::FILE *o = a->json == "-" ? stderr : stdout;
        std::fprintf(o, "%s: baseline %s, roughness %.3f, held-out RMS %.2f (noise units)\n", d.experiment.material.c_str(),
                     b["family"].get<std::string>().c_str(), double(b["roughness"]), double(b["heldout_rmse"]));
        for (const auto &f : r.report["findings"]) {
            std::string ps;
            for (auto it = f["parameters"].begin(); it != f["parameters"].end(); ++it) {
                char buf[96];
                std::snprintf(buf, sizeof buf, "%s%s %.4g +- %.2g", ps.empty() ? "" : ", ", it.key().c_str(), double(it.value()),
                              double(f["uncertainty"][it.key()]));
                ps += buf;
            }
            std::fprintf(o, "  found %s: %s; held-out %.2f -> %.2f (gain %.0f%%)\n", f["effect"].get<std::string>().c_str(), ps.c_str(),
                         double(f["heldout_rmse_before"]), double(f["heldout_rmse_after"]), 100 * double(f["gain"]));
        }
        for (const auto &v : r.report["base_revisions"])
            std::fprintf(o, "  base revised (not a finding): %s roughness %.3f -> %s roughness %.3f; held-out %.2f -> %.2f\n",
                         v["from"]["family"].get<std::string>().c_str(), double(v["from"]["roughness"]),
                         v["to"]["family"].get<std::string>().c_str(), double(v["to"]["roughness"]), double(v["heldout_rmse_before"]),
                         double(v["heldout_rmse_after"]));
        if (r.report["findings"].empty()) std::fprintf(o, "  no finding: the baseline explains the data\n");
        for (const auto &u : r.report["unexplained"])
            std::fprintf(o, "  unexplained along %s (p = %.2g): %s\n", u["covariate"].get<std::string>().c_str(), double(u["p_value"]),
                         u["description"].get<std::string>().c_str());
        return kExitOk;
    };
}

} // namespace fitmat::cli
