#include "commands.h"

#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/grid_json.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/report/grid_figures.h>
#include <fitmat/scan/dataset.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

namespace fitmat::cli {

namespace {

void print_summary(const GridSet &g, std::ostream &os) {
    os << "step  angle  returns/cell  mean power (W)  missing\n";
    for (int s = 0; s < g.steps(); ++s) {
        double sum = 0, hits = 0;
        int n = 0;
        for (int k = 0; k < g.cells(); ++k) {
            hits += g.hits[g.at(s, k)];
            double p = g.power[g.at(s, k)];
            if (!std::isnan(p)) { sum += p; ++n; }
        }
        char line[128];
        std::snprintf(line, sizeof line, "%4d %6.1f %13.1f %15.4g %7.1f%%%s\n", s, g.angle_deg[s], hits / g.cells(),
                      n ? sum / n : NAN, 100 * g.roi_missing_fraction[s], s == g.step_limit ? "  <- step limit" : "");
        os << line;
    }
}

} // namespace

Runner add_grids(CLI::App &app) {
    auto *cmd = app.add_subcommand("grids", "Compute the intensity grids of a scan (paper eqs. 1-3)");
    struct Args { std::string dataset, json, png; int n = 16; bool quiet = false; };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->dataset, "fitmat-scan/1 folder")->required();
    cmd->add_option("--grid", a->n, "grid size N (N x N positions over the ROI), 1..64")->capture_default_str();
    cmd->add_option("--json", a->json, "write the grids as JSON to FILE");
    cmd->add_option("--png", a->png, "write heat maps and curves as PNG into folder DIR");
    cmd->add_flag("--quiet", a->quiet, "no per-step summary on stdout");
    cmd->footer("JSON: {\"grid\": N, \"step_limit\": k, \"steps\": [{\"angle_deg\", \"time_s\", \"power\" (W), \"theta_deg\",\n"
                "\"hits\", \"missing_fraction\", \"roi_missing_fraction\"}]}; arrays are N rows along +v (row 0 at the\n"
                "lowest v) by N columns along +u, null for no value. The step limit is the first step whose ROI\n"
                "misses more than 40% of its beams; it and all later steps are ignored by the metrics.");
    return [a]() {
        if (a->n < 1 || a->n > 64) throw CLI::ValidationError("--grid", "must be 1..64");
        Dataset d = read_dataset(a->dataset);
        for (const auto &w : d.warnings) warn(w);
        GridSet g = compute_grids(d, a->n);
        if (!a->json.empty()) {
            write_file_atomically(a->json, format_grids_json(g));
        }
        if (!a->png.empty()) {
            AtomicOutput out(a->png, true);
            report::write_grid_figures(out.path(), g, d.experiment.material);
            out.commit();
        }
        if (!a->quiet) print_summary(g, std::cout);
        return kExitOk;
    };
}

} // namespace fitmat::cli
