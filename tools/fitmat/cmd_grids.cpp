#include "commands.h"
#include <fitmat/grid/grid_spec.h>

#include <fitmat/core/atomic_output.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>

namespace fitmat::cli {

namespace {

double number(const nlohmann::json &x) { return x.is_number() ? x.get<double>() : NAN; }

// One line per step from the grids' JSON (fm_scan_grids_json), so the summary and the
// file say the same.
void print_summary(const nlohmann::json &g, std::ostream &os) {
    os << "step  angle  returns/cell  mean power (W)  missing\n";
    const int limit = g["step_limit"].get<int>();
    int s = 0;
    for (const auto &step : g["steps"]) {
        double sum = 0, hits = 0;
        int n = 0, cells = 0;
        for (const auto &row : step["hits"])
            for (const auto &h : row) {
                hits += number(h);
                ++cells;
            }
        for (const auto &row : step["power"])
            for (const auto &p : row)
                if (p.is_number()) {
                    sum += p.get<double>();
                    ++n;
                }
        char line[128];
        std::snprintf(line, sizeof line, "%4d %6.1f %13.1f %15.4g %7.1f%%%s\n", s, number(step["angle_deg"]), cells ? hits / cells : NAN,
                      n ? sum / n : NAN, 100 * number(step["roi_missing_fraction"]), s == limit ? "  <- step limit" : "");
        os << line;
        ++s;
    }
}

} // namespace

Runner add_grids(CLI::App &app) {
    auto *cmd = app.add_subcommand("grids", "Compute the intensity grids of a scan (paper eqs. 1-3)");
    struct Args { std::string dataset, json, png; int n = 16; bool quiet = false; };
    auto a = std::make_shared<Args>();
    cmd->add_option("DATASET", a->dataset, "fitmat-scan/1 folder")->required();
    cmd->add_option("--grid", a->n, "grid size N (N x N positions over the ROI), " + fitmat::grid_size_range())->capture_default_str();
    cmd->add_option("--json", a->json, "write the grids as JSON to FILE");
    cmd->add_option("--png", a->png, "write heat maps and curves as PNG into folder DIR");
    cmd->add_flag("--quiet", a->quiet, "no per-step summary on stdout");
    cmd->footer("JSON fitmat-grids/1 (docs/schemas): {\"schema\", \"grid\": N, \"step_limit\": k, \"steps\": [{\"angle_deg\", \"time_s\", \"power\" (W), \"theta_deg\",\n"
                "\"hits\", \"missing_fraction\", \"roi_missing_fraction\"}]}; arrays are N rows along +v (row 0 at the\n"
                "lowest v) by N columns along +u, null for no value. The step limit is the first step whose ROI\n"
                "misses more than 40% of its beams; it and all later steps are ignored by the metrics.");
    return [a]() {
        if (!fitmat::valid_grid_size(a->n)) throw CLI::ValidationError("--grid", "must be " + fitmat::grid_size_range());
        fm::Context ctx = open_context("cpu", true);   // grids need no device
        fm::Scan scan = fm::Scan::open(ctx, a->dataset);
        if (!a->json.empty() || !a->quiet) {
            const std::string text = scan.grids_json(a->n);
            if (!a->json.empty()) write_file_atomically(a->json, text);
            if (!a->quiet) print_summary(nlohmann::json::parse(text), std::cout);
        }
        if (!a->png.empty()) scan.grid_figures(a->n, a->png);
        return kExitOk;
    };
}

} // namespace fitmat::cli
