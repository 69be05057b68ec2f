#include <fitmat/fit/grid_search.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/metrics.h>

#include <chrono>
#include <cmath>

namespace fitmat {

std::vector<double> power_of(const SimGrids &g, int p) {
    std::vector<double> out(std::size_t(g.steps) * g.cells);
    const float *src = &g.power[g.at(p, 0, 0)];
    for (std::size_t i = 0; i < out.size(); ++i) out[i] = src[i];
    return out;
}

namespace {
std::vector<double> axis(int n, double lo, double hi) {
    std::vector<double> v(n);
    for (int i = 0; i < n; ++i) v[i] = n == 1 ? lo : lo + (hi - lo) * i / (n - 1);
    return v;
}
} // namespace

GridSearchResult grid_search(Engine &engine, const Layout &L, const GridSet &ref, const ParamSet &base, const GridSearchSpec &spec,
                             const std::function<void(double)> &progress) {
    if (spec.families.empty() || spec.values < 1 || spec.roughnesses < 1 || spec.batch < 1)
        throw Error(ErrorKind::bad_input, "grid search needs at least one family, value and roughness");
    if (ref.steps() != L.steps || ref.cells() != L.cells())
        throw Error(ErrorKind::bad_input, "grid search: reference grids do not match the simulation layout");
    auto t0 = std::chrono::steady_clock::now();
    GridSearchResult r;
    r.values = axis(spec.values, spec.value_min, spec.value_max);
    r.roughnesses = axis(spec.roughnesses, spec.roughness_min, spec.roughness_max);
    const int per_family = spec.values * spec.roughnesses;
    const std::int64_t total = std::int64_t(per_family) * spec.families.size();
    r.reward.assign(spec.families.size(), std::vector<double>(per_family, 0.0));
    std::vector<ParamSet> batch;
    std::vector<std::pair<int, int>> where;  // (family index, cell of the reward map)
    auto flush = [&]() {
        if (batch.empty()) return;
        SimGrids g = engine.simulate(L, batch, nullptr);
        for (int p = 0; p < static_cast<int>(batch.size()); ++p) {
            GridMetrics m = compare_power(ref.power, power_of(g, p), ref.cells(), ref.step_limit);
            auto [f, k] = where[p];
            r.reward[f][k] = m.reward;
            if (m.reward > r.best_reward) {
                r.best_reward = m.reward;
                r.best_family = batch[p].family;
                r.best_value = batch[p].value;
                r.best_roughness = batch[p].roughness;
            }
        }
        r.evaluations += static_cast<std::int64_t>(batch.size());
        batch.clear();
        where.clear();
        if (progress) progress(double(r.evaluations) / double(total));
    };
    for (size_t f = 0; f < spec.families.size(); ++f)
        for (int i = 0; i < spec.values; ++i)
            for (int j = 0; j < spec.roughnesses; ++j) {
                ParamSet p = base;
                p.family = spec.families[f];
                p.value = float(r.values[i]);
                p.roughness = float(r.roughnesses[j]);
                batch.push_back(p);
                where.push_back({int(f), i * spec.roughnesses + j});
                if (static_cast<int>(batch.size()) == spec.batch) flush();
            }
    flush();
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return r;
}

} // namespace fitmat
