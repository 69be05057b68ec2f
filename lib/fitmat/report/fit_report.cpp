#include <fitmat/report/fit_report.h>
#include <fitmat/report/fit_json.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/report/diagnosis_report.h>
#include <fitmat/export/mdl_writer.h>
#include <fitmat/report/html.h>
#include <fitmat/report/plot.h>
#include <fitmat/core/error.h>
#include <fitmat/export/identifier.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace fs = std::filesystem;

namespace fitmat::report {

namespace {

// Reference and simulated power against incidence angle for a few positions (Fig. 6).
void curves(const fs::path &file, const FitResult &r, const SimGrids &sim, const std::string &what, int scaled_width = 0) {
    const GridSet &g = r.reference;
    const int n = g.spec.n;
    const int picks[] = {0, n - 1, (n / 2) * n + n / 2, n * n - 1};
    const unsigned colours[] = {0x1f77b4, 0xd62728, 0x2ca02c, 0x9467bd};
    LinePlot p;
    p.scaled_width = scaled_width;
    p.title = r.material.name + ": reference (thin) and " + what + " (thick) at four positions";
    p.x_label = "incidence angle (deg)";
    p.y_label = "power (W)";
    for (int q = 0; q < 4; ++q) {
        Series ref, s;
        ref.rgb = s.rgb = colours[q];
        s.thickness = 2;
        for (int st = 0; st < g.steps(); ++st) {
            int k = picks[q];
            ref.x.push_back(g.theta_deg[g.at(st, k)]);
            ref.y.push_back(g.power[g.at(st, k)]);
            s.x.push_back(g.theta_deg[g.at(st, k)]);
            s.y.push_back(st < g.step_limit ? sim.power[sim.at(0, st, k)] : NAN);
        }
        p.series.push_back(std::move(s));
        p.series.push_back(std::move(ref));
    }
    p.legend = {"corner (0, 0)", "", "corner (0, N-1)", "", "centre", "", "corner (N-1, N-1)"};
    if (g.step_limit < g.steps()) p.vertical_markers.push_back(g.theta_deg[g.at(g.step_limit, n / 2 * n + n / 2)]);
    write_png(file, p);
}

void error_map(const fs::path &file, const FitResult &r, const SimGrids &sim, const std::string &what) {
    GridMetrics m = compare_power(r.reference.power, std::span<const float>(sim.power), r.reference.cells(), r.reference.step_limit);
    ContactSheet s;
    s.title = r.material.name + ": mean relative error per position, " + what;
    s.unit = "MRE";
    s.n = r.reference.spec.n;
    s.panels.push_back(m.mre);
    s.labels.push_back(what);
    write_png(file, s);
}

void reward_maps(const fs::path &folder, const FitResult &r, std::vector<std::string> &files) {
    for (size_t f = 0; f < r.search.reward.size(); ++f) {
        ContactSheet s;
        s.n = static_cast<int>(r.search.values.size());
        if (s.n != static_cast<int>(r.search.roughnesses.size())) continue;  // the sheet draws square maps
        std::string fam = bsdf_family(r.search.families[f]).name;
        s.title = "reward map, " + fam + " base: value up (" + fmt(r.search.values.front()) + ".." +
                  fmt(r.search.values.back()) + "), roughness right";
        s.unit = "1/W";
        s.panels.push_back(r.search.reward[f]);
        std::string name = "report_reward_" + fam + ".png";
        write_png(folder / name, s);
        files.push_back(name);
    }
}

} // namespace

void write_fit_report(const fs::path &folder, const FitResult &r) {
    const nlohmann::json j = fit_json(r);
    curves(folder / "report_curves.png", r, r.material_grids, "material");
    curves(folder / "report_base_curves.png", r, r.base_grids, "base alone");
    error_map(folder / "report_error_material.png", r, r.material_grids, "material");
    error_map(folder / "report_error_base.png", r, r.base_grids, "base alone");
    std::vector<std::string> rewards;
    reward_maps(folder, r, rewards);

    std::ostringstream h;
    h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>fitmat: " << html(r.material.name)
      << "</title>\n<style>body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}"
         "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}"
         "th{background:#f3f3f3}img{max-width:100%}</style></head><body>\n";
    h << "<h1>" << html(r.material.name) << "</h1>\n<p>Material <code>" << html(mdl_identifier(r.material.name)) << ".mdl</code>: "
      << html(bsdf_family(r.material.family).mdl) << " base, value <span id=\"value\">" << fmt(r.material.value)
      << "</span>, roughness <span id=\"roughness\">" << fmt(r.material.roughness) << "</span>, " << html(j["encoding"].get<std::string>())
      << " factors on a " << r.material.grid << " x " << r.material.grid << " grid. Step limit: step " << j["step_limit"]
      << " (the first whose ROI misses more than 40% of its beams).</p>\n";
    const auto &is = j["metrics"]["in_sample"];
    h << "<h2>Error</h2>\n<table><tr><th></th><th>MRE</th><th>RMSE (W)</th></tr>\n"
      << "<tr><td>base alone</td><td>" << fmt(100 * double(j["metrics"]["base_only"]["mre"]), "%.2f%%") << "</td><td>"
      << fmt(j["metrics"]["base_only"]["rmse_w"]) << "</td></tr>\n"
      << "<tr><td>material, in-sample</td><td id=\"in_sample_mre\">" << fmt(100 * double(is["mre"]), "%.2f%%") << "</td><td>"
      << fmt(is["rmse_w"]) << "</td></tr>\n";
    if (!j["held_out"].is_null())
        h << "<tr><td>material, held-out (" << j["held_out"]["folds"] << "-fold over steps)</td><td id=\"held_out_mre\">"
          << fmt(100 * double(j["held_out"]["unsmoothed_mre"]), "%.2f%%") << "</td><td>" << fmt(j["held_out"]["unsmoothed_rmse_w"])
          << "</td></tr>\n";
    h << "</table>\n<p>In-sample error is that of the grids the factors were built from; held-out error is that of steps "
         "left out of the factors, which is what a new measurement would see.</p>\n";
    h << "<h2>Curves (paper Fig. 6)</h2>\n<img src=\"report_curves.png\" alt=\"material curves\">\n"
      << "<img src=\"report_base_curves.png\" alt=\"base curves\">\n"
      << "<h2>Error maps</h2>\n<img src=\"report_error_material.png\" alt=\"material error map\">\n"
      << "<img src=\"report_error_base.png\" alt=\"base error map\">\n";
    h << "<h2>Reward maps (paper Fig. 9)</h2>\n";
    for (const auto &f : rewards) h << "<img src=\"" << f << "\" alt=\"reward map\">\n";
    h << "<h2>Optimizers</h2>\n<table><tr><th>algorithm</th><th>family</th><th>value</th><th>roughness</th><th>reward (1/W)</th>"
         "<th>evaluations</th><th>seconds</th></tr>\n";
    for (const auto &o : j["optimizers"])
        h << "<tr><td>" << html(o["algorithm"].get<std::string>()) << "</td><td>" << html(o["family"].get<std::string>()) << "</td><td>"
          << fmt(o["value"]) << "</td><td>" << fmt(o["roughness"]) << "</td><td>" << fmt(o["reward"]) << "</td><td>" << o["evaluations"]
          << "</td><td>" << fmt(o["seconds"], "%.2f") << "</td></tr>\n";
    h << "</table>\n<h2>What the encoding costs</h2>\n<table><tr><th>encoding</th><th>clipped texels</th><th>max quantisation</th>"
         "<th>in-sample MRE, this base</th><th>own fit: base</th><th>own fit: MRE</th><th>gain over u8 (RMSE)</th></tr>\n";
    for (const auto &[name, e] : j["encodings"].items()) {
        h << "<tr><td>" << html(name) << "</td><td>" << fmt(100 * double(e["clipped_share"]), "%.1f%%") << "</td><td>"
          << fmt(e["max_quantization"]) << "</td><td>" << fmt(100 * double(e["in_sample"]["mre"]), "%.2f%%") << "</td>";
        if (e.contains("own_fit"))
            h << "<td>" << html(e["own_fit"]["base"]["family"].get<std::string>()) << " " << fmt(e["own_fit"]["base"]["value"]) << " / "
              << fmt(e["own_fit"]["base"]["roughness"]) << "</td><td>" << fmt(100 * double(e["own_fit"]["in_sample"]["mre"]), "%.2f%%")
              << "</td><td>" << fmt(100 * double(e["own_fit"]["gain_over_u8"]), "%.0f%%") << "</td>";
        h << "</tr>\n";
    }
    h << "</table>\n";
    if (!j["held_out"].is_null()) {
        h << "<h2>Smoothing of the factor curves</h2>\n<table><tr><th>width (deg)</th><th>held-out MRE</th><th>held-out RMSE (W)</th></tr>\n";
        for (const auto &s : j["held_out"]["by_smoothing"])
            h << "<tr><td>" << fmt(s["smoothing_deg"]) << "</td><td>" << fmt(100 * double(s["mre"]), "%.2f%%") << "</td><td>"
              << fmt(s["rmse_w"]) << "</td></tr>\n";
        h << "</table>\n";
    }
    h << "<p>Everything above is in <a href=\"fit.json\">fit.json</a>.</p>\n</body></html>\n";
    std::ofstream f(folder / "report.html");
    f << h.str();
    if (!f) throw Error(ErrorKind::io, (folder / "report.html").string() + ": write failed");
}

void write_fit_thumbnail(const fs::path &file, const FitResult &r) { curves(file, r, r.material_grids, "material", 240); }

void write_fit_folder(const fs::path &dir, const FitResult &fit, const diagnose::ForFit *diagnosis,
                      const std::function<void(const fs::path &)> &also) {
    const bool diagnosed = diagnosis && diagnosis->diagnosed();
    std::vector<std::pair<std::string, std::string>> files = {{"fit.json", fit_json(fit).dump(1) + "\n"}};
    if (diagnosed) files.emplace_back("diagnosis.json", diagnosis_json(diagnosis->diagnosis).dump(1) + "\n");
    write_material(dir, fit.material, files, [&](const fs::path &d) {
        write_fit_report(d, fit);
        if (diagnosed) write_diagnosis_report(d / "diagnosis", *diagnosis->scaled.problem, diagnosis->diagnosis);
        if (also) also(d);
    });
}

} // namespace fitmat::report
