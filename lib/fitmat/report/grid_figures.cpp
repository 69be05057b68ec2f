#include <fitmat/report/grid_figures.h>
#include <fitmat/report/plot.h>

#include <cstdio>

namespace fitmat::report {

namespace {
std::string angle_label(double a) {
    char b[32];
    std::snprintf(b, sizeof b, "%g deg", a);
    return b;
}
ContactSheet sheet(const GridSet &g, const std::vector<double> &field, std::string title, std::string unit, bool log) {
    ContactSheet s;
    s.title = std::move(title);
    s.unit = std::move(unit);
    s.n = g.spec.n;
    s.log_scale = log;
    for (int k = 0; k < g.steps(); ++k) {
        s.panels.emplace_back(field.begin() + g.at(k, 0), field.begin() + g.at(k, 0) + g.cells());
        s.labels.push_back(angle_label(g.angle_deg[k]) + (k == g.step_limit ? " |" : ""));
    }
    return s;
}
} // namespace

void write_grid_figures(const std::filesystem::path &folder, const GridSet &g, const std::string &material) {
    std::string n = std::to_string(g.spec.n);
    write_png(folder / "power.png", sheet(g, g.power, material + ": received power, " + n + "x" + n + " grid per holder angle (grey: no value)", "W", true));
    write_png(folder / "missing.png", sheet(g, g.missing_fraction, material + ": share of beams without a return", "fraction", false));
    LinePlot p;
    p.title = material + ": power of each grid position against its incidence angle";
    p.x_label = "incidence angle (deg)";
    p.y_label = "power (W)";
    for (int k = 0; k < g.cells(); ++k) {
        Series s;
        s.alpha = 0.35;
        s.rgb = 0x1f77b4;
        for (int st = 0; st < g.steps(); ++st) {
            s.x.push_back(g.theta_deg[g.at(st, k)]);
            s.y.push_back(g.power[g.at(st, k)]);
        }
        p.series.push_back(std::move(s));
    }
    if (g.step_limit < g.steps()) p.vertical_markers.push_back(g.angle_deg[g.step_limit]);
    write_png(folder / "curves.png", p);
}

} // namespace fitmat::report
