#include <fitmat/report/diagnosis_report.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/report/html.h>
#include <fitmat/report/plot.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <functional>

namespace fs = std::filesystem;

namespace fitmat::report {

namespace {

const unsigned kColours[] = {0x7f7f7f, 0x1f77b4, 0xd62728, 0x2ca02c, 0x9467bd, 0xff7f0e, 0x8c564b};

// The series of bin means over [lo, hi), each bin's centre against its sum over its count
// (a gap where a bin holds under 3 values).
Series bin_means(const std::vector<double> &sum, const std::vector<double> &n, double lo, double hi) {
    const int bins = int(sum.size());
    Series s;
    for (int b = 0; b < bins; ++b) {
        s.x.push_back(lo + (b + 0.5) * (hi - lo) / bins);
        s.y.push_back(n[std::size_t(b)] >= 3 ? sum[std::size_t(b)] / n[std::size_t(b)] : NAN);
    }
    return s;
}

// Mean noise-normalised residual (M - S) / sigma in bins of a covariate.
Series binned(const diagnose::Problem &P, const SimGrids &sim, const std::function<double(int, int)> &covariate, double lo, double hi,
              int bins) {
    const GridSet &g = P.reference();
    std::vector<double> sum(std::size_t(bins), 0), n(std::size_t(bins), 0);
    for (int k = 0; k < g.step_limit; ++k)
        for (int c = 0; c < g.cells(); ++c) {
            double sg = P.noise().sigma[g.at(k, c)];
            if (!std::isfinite(sg)) continue;
            double s = sim.power[sim.at(0, k, c)];
            s = std::isfinite(s) ? s : 0.0;
            double x = covariate(k, c);
            int b = int(std::floor((x - lo) / (hi - lo) * bins));
            if (b < 0 || b >= bins) continue;
            sum[std::size_t(b)] += (g.power[g.at(k, c)] - s) / sg;
            n[std::size_t(b)] += 1;
        }
    return bin_means(sum, n, lo, hi);
}

// Mean range residual (measured less simulated, the step's median off), mm, in bins of
// where the returns' rays meet the nominal plane, along u (axis 0) or v (axis 1). A wrong
// pose tilts the plate's plane: a turntable offset along u, a holder tilt along v.
Series binned_range(const std::vector<diagnose::Problem::RangeResidual> &r, int axis, double lo, double hi, int bins) {
    std::vector<double> sum(std::size_t(bins), 0), n(std::size_t(bins), 0);
    for (const auto &q : r) {
        int b = int(std::floor(((axis == 0 ? q.u : q.v) - lo) / (hi - lo) * bins));
        if (b < 0 || b >= bins) continue;
        sum[std::size_t(b)] += 1e3 * q.residual_m;
        n[std::size_t(b)] += 1;
    }
    return bin_means(sum, n, lo, hi);
}

// The residual figures' covariates: where each term (step k, cell c) falls.
struct Covariate {
    std::string file, label;
    std::function<double(int, int)> f;
    double lo, hi;
    int bins;
};

std::vector<Covariate> covariates(const diagnose::Problem &P, const std::vector<SimGrids> &sims) {
    const GridSet &g = P.reference();
    const int n = g.spec.n;
    const double lo_d = P.evidence().min_digits, hi_d = P.evidence().max_digits + 1;
    const Sensor &sensor = P.experiment().sensor;
    return {
        {"report_residual_angle.png", "incidence angle (deg)", [&g](int k, int c) { return g.theta_deg[g.at(k, c)]; }, 0, 90, 90},
        {"report_residual_u.png", "u (m)", [&g, n](int, int c) { return g.spec.position(c / n, c % n).x; }, g.spec.roi.lo().x, g.spec.roi.hi().x, n},
        {"report_residual_v.png", "v (m)", [&g, n](int, int c) { return g.spec.position(c / n, c % n).y; }, g.spec.roi.lo().y, g.spec.roi.hi().y, n},
        // The final model's level: binned by the measured one, the measurement's own noise
        // would tilt every curve upwards.
        {"report_residual_level.png", "intensity level of the final model (digits)",
         [&sims, &sensor](int k, int c) {
             double s = sims.back().power[sims.back().at(0, k, c)];
             return std::isfinite(s) && s > 0 ? sensor.digits(s) : -1.0;
         },
         lo_d, hi_d, 40},
        {"report_residual_time.png", "acquisition time (s)", [&g](int k, int) { return g.time_s[std::size_t(k)]; }, 0,
         std::max(1.0, g.time_s[std::size_t(std::max(0, g.step_limit - 1))] + 1e-9), 30},
        {"report_residual_returns.png", "returns in the cell", [&g](int k, int c) { return double(g.hits[g.at(k, c)]); }, 0,
         double(*std::max_element(g.hits.begin(), g.hits.end())) + 1, 30},
    };
}

// Mean noise-normalised residual by each covariate, a line per stage.
void residual_figures(const fs::path &dir, const diagnose::Problem &P, const std::vector<SimGrids> &sims,
                      const std::vector<std::string> &names, const std::vector<Covariate> &covs) {
    for (const auto &cv : covs) {
        LinePlot p;
        p.title = "mean residual (measured - simulated) / noise, by " + cv.label;
        p.x_label = cv.label;
        p.y_label = "residual (noise units)";
        for (std::size_t s = 0; s < sims.size(); ++s) {
            Series ser = binned(P, sims[s], cv.f, cv.lo, cv.hi, cv.bins);
            ser.rgb = kColours[s % 7];
            ser.thickness = s + 1 == sims.size() ? 2 : 1;
            p.series.push_back(std::move(ser));
            p.legend.push_back(names[s]);
        }
        p.series.push_back({{cv.lo, cv.hi}, {0, 0}, 0x000000, 1, 0.5});
        write_png(dir / cv.file, p);
    }
}

// The range terms' residuals along u and v, before and after each finding.
struct RangeFigure { std::string file, label; int axis; };
const std::vector<RangeFigure> kRangeFigures = {{"report_range_u.png", "u (m)", 0}, {"report_range_v.png", "v (m)", 1}};

void range_figures(const fs::path &dir, diagnose::Problem &P, const diagnose::Diagnosis &d, const std::vector<std::string> &names) {
    const GridSet &g = P.reference();
    const int n = g.spec.n;
    std::vector<std::vector<diagnose::Problem::RangeResidual>> rr;
    for (const auto &st : d.stages) rr.push_back(P.range_residuals(st.model));
    for (const auto &f : kRangeFigures) {
        const double lo = f.axis == 0 ? g.spec.roi.lo().x : g.spec.roi.lo().y, hi = f.axis == 0 ? g.spec.roi.hi().x : g.spec.roi.hi().y;
        LinePlot p;
        p.title = "mean range residual (measured - simulated, each step's median off), by " + f.label;
        p.x_label = f.label;
        p.y_label = "range residual (mm)";
        for (std::size_t s = 0; s < rr.size(); ++s) {
            Series ser = binned_range(rr[s], f.axis, lo, hi, n);   // the raster's rows lie 4 mm apart
            ser.rgb = kColours[s % 7];
            ser.thickness = s + 1 == rr.size() ? 2 : 1;
            p.series.push_back(std::move(ser));
            p.legend.push_back(names[s]);
        }
        p.series.push_back({{lo, hi}, {0, 0}, 0x000000, 1, 0.5});
        write_png(dir / f.file, p);
    }
}

// The beam's crossing of the plate's edges (diagnose/knife_edge.h), with the datasheet's
// and the measured beam's Gaussian share. False when the beam was not measured.
bool beam_figure(const fs::path &dir, const nlohmann::json &j) {
    if (!(j.contains("beam_width") && j["beam_width"].is_object() && j["beam_width"].value("measured", false) &&
          !j["beam_width"]["profile"]["offset_sigmas"].empty()))
        return false;
    const auto &b = j["beam_width"];
    const std::vector<double> z = b["profile"]["offset_sigmas"], share = b["profile"]["plate_share"];
    const double ratio = double(b["datasheet_mrad"]) / double(b["divergence_mrad"]);
    LinePlot p;
    p.title = "returns across the plate's edges: share of the plate by offset beyond the edge";
    p.x_label = "offset beyond the edge (sigmas of the datasheet's footprint)";
    p.y_label = "share of the plate";
    p.series.push_back({z, share, 0x000000, 2});
    p.legend.push_back("returns, bin means");
    Series ds{{}, {}, 0x7f7f7f, 1}, fit{{}, {}, 0xd62728, 1};
    for (double x = z.front(); x <= z.back() + 1e-9; x += (z.back() - z.front()) / 400) {
        ds.x.push_back(x), ds.y.push_back(0.5 * std::erfc(x / std::sqrt(2.0)));
        fit.x.push_back(x), fit.y.push_back(0.5 * std::erfc(x * ratio / std::sqrt(2.0)));
    }
    p.series.push_back(std::move(ds));
    p.legend.push_back("datasheet, " + fmt(double(b["datasheet_mrad"])) + " mrad");
    p.series.push_back(std::move(fit));
    p.legend.push_back("measured, " + fmt(double(b["divergence_mrad"])) + " mrad");
    write_png(dir / "report_beam_edge.png", p);
    return true;
}

void findings_html(std::ostream &h, const nlohmann::json &j) {
    h << "<h2>Findings</h2>\n";
    if (j["findings"].empty()) h << "<p>None: the baseline explains the data.</p>\n";
    else {
        h << "<table><tr><th>effect</th><th>parameters</th><th>held-out before</th><th>after</th><th>gain</th></tr>\n";
        for (const auto &f : j["findings"]) {
            std::string ps;
            for (auto it = f["parameters"].begin(); it != f["parameters"].end(); ++it)
                ps += (ps.empty() ? "" : ", ") + it.key() + " " + fmt(double(it.value())) + " &plusmn; " + fmt(double(f["uncertainty"][it.key()]), "%.2g");
            h << "<tr><td class=\"effect\">" << html(f["effect"].get<std::string>()) << "</td><td>" << ps << "</td><td>"
              << fmt(double(f["heldout_rmse_before"])) << "</td><td>" << fmt(double(f["heldout_rmse_after"])) << "</td><td>"
              << fmt(100 * double(f["gain"]), "%.1f%%") << "</td></tr>\n";
        }
        h << "</table>\n";
        for (const auto &f : j["findings"])
            if (f.contains("resolution"))
                h << "<p>" << html(f["effect"].get<std::string>()) << ": " << html(f["resolution"].get<std::string>()) << ".</p>\n";
    }
}

void beam_html(std::ostream &h, const nlohmann::json &j, bool beam_plot) {
    if (!(j.contains("beam_width") && j["beam_width"].is_object())) return;
    const auto &b = j["beam_width"];
    h << "<h2>Beam width at the plate's edges</h2>\n";
    if (!b.value("measured", false))
        h << "<p>Not measured: " << html(b["reason"].get<std::string>())
          << ". The grids do not name a beam: there a wider one cannot be told from texture at the grid's spacing or from the"
             " base's misfit at grazing incidence.</p>\n";
    else {
        h << "<p id=\"beam_width\">" << fmt(double(b["divergence_mrad"])) << " mrad (95% interval " << fmt(double(b["interval_mrad"][0])) << "&ndash;"
          << fmt(double(b["interval_mrad"][1])) << "), datasheet " << fmt(double(b["datasheet_mrad"])) << " mrad: "
          << (b["wider_than_datasheet"].get<bool>() ? "wider than the datasheet" : "not wider than the datasheet") << ". Rule: "
          << html(b["rule"].get<std::string>()) << ". Held-out gain on the edges' returns " << fmt(100 * double(b["gain"]), "%.1f%%")
          << ", from " << b["edges"].size() << " edge(s) and " << b["returns"].get<long>() << " returns.</p>\n";
        long lost = 0, clipped = 0;
        for (const auto &e : b["edges"]) lost += e.value("lost", 0L), clipped += e.value("clipped", 0L);
        if (lost > 0 || clipped > 0) {
            const auto &c = b["censored"];
            h << "<p>" << lost << " beams there were lost under the detection threshold (no value; they count for their side) and " << clipped
              << " readings were clipped at the ceiling";
            if (c["ceiling_digits"].is_number()) h << " (" << fmt(double(c["ceiling_digits"]), "%.0f") << " digits)";
            h << ", these counted as censored readings.";
            if (b["tied_levels"]["used"].get<bool>())
                h << " Where a side of a step's crossing read nothing, its level was tied to the other's (beyond over plate "
                  << fmt(double(b["tied_levels"]["ratio_at_mean_angle"]), "%.3f") << " at the mean angle).";
            h << "</p>\n";
        }
        if (beam_plot) h << "<p><img src=\"report_beam_edge.png\" alt=\"share of the plate across its edges\"></p>\n";
    }
}

void unexplained_html(std::ostream &h, const nlohmann::json &j) {
    h << "<h2>Unexplained structure</h2>\n";
    if (j["unexplained"].empty())
        h << "<p>None: after the findings, no covariate still explains the residuals.</p>\n";
    for (const auto &u : j["unexplained"])
        h << "<p class=\"unexplained\"><b>" << html(u["covariate"].get<std::string>()) << "</b> (adjusted p = "
          << fmt(double(u["p_value"]), "%.2g") << "): " << html(u["description"].get<std::string>()) << "</p>\n";
    h << "<table><tr><th>covariate</th><th>statistic</th><th>p</th><th>adjusted p</th><th>share of variance</th><th>design effect</th></tr>\n";
    for (const auto &t : j["covariate_tests"]["tests"])
        if (t.contains("description") && !t["unexplained"].get<bool>())
            h << "<tr><td>" << html(t["covariate"].get<std::string>()) << "</td><td colspan=\"5\">" << html(t["description"].get<std::string>())
              << "</td></tr>\n";
        else
            h << "<tr><td>" << html(t["covariate"].get<std::string>()) << "</td><td>" << fmt(double(t["statistic"]), "%.1f") << "</td><td>"
          << fmt(double(t["p_value"]), "%.2g") << "</td><td>" << fmt(double(t["p_adjusted"]), "%.2g") << "</td><td>"
          << fmt(100 * double(t["share"]), "%.2f%%") << "</td><td>" << fmt(double(t["design_effect"]), "%.2f") << "</td></tr>\n";
    h << "</table>\n";
}

} // namespace

void write_diagnosis_report(const fs::path &folder, diagnose::Problem &P, const diagnose::Diagnosis &d) {
    AtomicOutput out(folder, true);
    std::vector<SimGrids> sims;
    std::vector<std::string> names;
    for (const auto &st : d.stages) {
        sims.push_back(P.simulate(st.model, st.albedo));
        names.push_back(st.effect.empty() ? "baseline" : "+ " + st.effect);
    }
    const std::vector<Covariate> covs = covariates(P, sims);
    residual_figures(out.path(), P, sims, names, covs);
    range_figures(out.path(), P, d, names);
    const nlohmann::json j = diagnosis_json(d);
    const bool beam_plot = beam_figure(out.path(), j);
    std::ofstream h(out.path() / "report.html");
    h << "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>fitmat diagnosis: " << html(j["material"].get<std::string>())
      << "</title>\n<style>body{font-family:sans-serif;max-width:1000px;margin:auto}img{max-width:100%}td,th{padding:2px 8px;text-align:right}"
         "</style></head><body>\n";
    h << "<h1>Diagnosis: " << html(j["material"].get<std::string>()) << "</h1>\n";
    h << "<p>Baseline: <span id=\"family\">" << html(j["baseline"]["family"].get<std::string>()) << "</span>, roughness "
      << fmt(double(j["baseline"]["roughness"])) << ", per-cell albedo, datasheet sensor, nominal poses. Held-out RMS "
      << fmt(double(j["baseline"]["heldout_rmse"])) << " (" << html(j["rmse_units"].get<std::string>()) << ").</p>\n";
    findings_html(h, j);
    beam_html(h, j, beam_plot);
    unexplained_html(h, j);
    h << "<h2>Residuals, before and after each finding</h2>\n<p>Mean of (measured - simulated) / noise per bin; grey is the baseline, "
         "the thick line the final model.</p>\n";
    for (const auto &cv : covs) h << "<p><img src=\"" << cv.file << "\" alt=\"residual by " << html(cv.label) << "\"></p>\n";
    h << "<h2>Range residuals, before and after each finding</h2>\n<p>Mean of each return's measured range less the range at which "
         "its ray meets the model's plane (each step's median taken off), in mm, by where the ray meets the nominal plane. A "
         "turntable offset tilts the plane along u, a holder tilt along v.</p>\n";
    for (const auto &f : kRangeFigures) h << "<p><img src=\"" << f.file << "\" alt=\"range residual by " << html(f.label) << "\"></p>\n";
    h << "<p>Everything above is in <a href=\"diagnosis.json\">diagnosis.json</a>.</p>\n</body></html>\n";
    h.close();
    if (!h) fail(ErrorKind::io, folder / "report.html", "write failed");
    std::ofstream js(out.path() / "diagnosis.json");
    js << j.dump(1) << "\n";
    js.close();
    if (!js) fail(ErrorKind::io, folder / "diagnosis.json", "write failed");
    out.commit();
}

} // namespace fitmat::report
