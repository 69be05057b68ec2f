#include <fitmat/grid/grid_json.h>

#include <nlohmann/json.hpp>

namespace fitmat {

namespace {
template <class T> nlohmann::json rows(const GridSet &g, const std::vector<T> &v, int s) {
    nlohmann::json out = nlohmann::json::array();
    int n = g.spec.n;
    for (int i = 0; i < n; ++i) {
        nlohmann::json row = nlohmann::json::array();
        for (int j = 0; j < n; ++j) {
            T x = v[g.at(s, i * n + j)];
            if constexpr (std::is_floating_point_v<T>) {
                if (std::isnan(x)) row.push_back(nullptr); else row.push_back(x);
            } else {
                row.push_back(x);
            }
        }
        out.push_back(std::move(row));
    }
    return out;
}
} // namespace

std::string format_grids_json(const GridSet &g) {
    nlohmann::json steps = nlohmann::json::array();
    for (int s = 0; s < g.steps(); ++s)
        steps.push_back({{"angle_deg", g.angle_deg[s]},
                         {"time_s", g.time_s[s]},
                         {"power", rows(g, g.power, s)},
                         {"theta_deg", rows(g, g.theta_deg, s)},
                         {"hits", rows(g, g.hits, s)},
                         {"missing_fraction", rows(g, g.missing_fraction, s)},
                         {"roi_missing_fraction", g.roi_missing_fraction[s]}});
    nlohmann::json root = {{"schema", "fitmat-grids/1"}, {"grid", g.spec.n}, {"step_limit", g.step_limit}, {"steps", steps}};
    return root.dump() + "\n";
}

} // namespace fitmat
