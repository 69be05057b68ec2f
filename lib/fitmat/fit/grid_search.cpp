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

GridSet simulated_reference(const SimGrids &g, int p, const Layout &L) {
    GridSet r;
    r.spec = L.spec;
    r.angle_deg.assign(L.steps, 0);
    r.time_s.assign(L.steps, 0);
    r.power = power_of(g, p);
    r.step_limit = L.steps;
    return r;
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
    if (spec.families.empty() || spec.values < 1 || spec.roughnesses < 1)
        throw Error(ErrorKind::bad_input, "grid search needs at least one family, value and roughness");
    if (!(spec.value_min >= 0 && spec.value_max <= 1 && spec.value_min <= spec.value_max))
        throw Error(ErrorKind::bad_input, "grid search: base values must lie in [0, 1]");
    if (ref.steps() != L.steps || ref.cells() != L.cells())
        throw Error(ErrorKind::bad_input, "grid search: reference grids do not match the simulation layout");
    auto t0 = std::chrono::steady_clock::now();
    GridSearchResult r;
    r.values = axis(spec.values, spec.value_min, spec.value_max);
    r.roughnesses = axis(spec.roughnesses, spec.roughness_min, spec.roughness_max);
    r.families = spec.families;
    const std::int64_t total = std::int64_t(spec.values) * spec.roughnesses * spec.families.size();
    r.reward.assign(spec.families.size(), std::vector<double>(std::size_t(spec.values) * spec.roughnesses, 0.0));
    std::vector<float> scales(r.values.begin(), r.values.end());
    const std::size_t B = L.beams();
    SimGrids g;
    for (std::size_t f = 0; f < spec.families.size(); ++f) {
        std::vector<ParamSet> batch;
        for (double rough : r.roughnesses) {
            ParamSet p = base;
            p.family = spec.families[f];
            p.value = 1.0f;
            p.roughness = float(rough);
            batch.push_back(p);
        }
        std::vector<float> power = engine.beam_power(L, batch, nullptr);
        for (int j = 0; j < spec.roughnesses; ++j) {
            grids_from_beam_power(L, {power.data() + j * B, B}, scales, base, g);
            const std::size_t n = std::size_t(g.steps) * g.cells;
            #pragma omp parallel for schedule(static)
            for (int i = 0; i < spec.values; ++i) {
                std::span<const float> sim(&g.power[g.at(i, 0, 0)], n);
                r.reward[f][std::size_t(i) * spec.roughnesses + j] =
                    spec.encoding ? material_reward(ref.power, sim, ref.cells(), ref.step_limit, *spec.encoding)
                                  : compare_power(ref.power, sim, ref.cells(), ref.step_limit).reward;
            }
            for (int i = 0; i < spec.values; ++i) {
                double reward = r.reward[f][std::size_t(i) * spec.roughnesses + j];
                if (reward > r.best_reward) {
                    r.best_reward = reward;
                    r.best_family = spec.families[f];
                    r.best_value = r.values[i];
                    r.best_roughness = r.roughnesses[j];
                }
            }
            r.evaluations += spec.values;
            if (progress) progress(double(r.evaluations) / double(total));
        }
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return r;
}

} // namespace fitmat
