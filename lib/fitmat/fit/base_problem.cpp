#include <fitmat/fit/base_problem.h>
#include <fitmat/core/error.h>
#include <fitmat/fit/factors.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

#include <algorithm>
#include <cmath>

namespace fitmat {

BaseProblem::BaseProblem(const Dataset &d, const FitOptions &o, Engine &engine) : engine_(engine), encoding_(o.encoding) {
    check_grid_against_beams(d.experiment, o.grid, d.folder);
    reference_ = compute_grids(d, o.grid);
    layout_.emplace(make_layout(d.experiment, reference_.spec, o.simulation));
    // The grid search's sensor: the datasheet's, no lobe (fit.cpp, single_base_search).
    sensor_ = base_params(kernel::FM_DIFFUSE_FUJII, 1, 0, d.experiment);
    diffuse_ = o.classic_diffuse ? kernel::FM_DIFFUSE_CLASSIC : kernel::FM_DIFFUSE_FUJII;
    glossy_ = bsdf_family(o.glossy).id;
    if (!bsdf_family(glossy_).glossy) throw Error(ErrorKind::bad_input, "the glossy base family must be a glossy one, not " + o.glossy);
}

void BaseProblem::evaluate(std::span<const BaseChoice> bases, std::span<double> rewards, std::vector<float> *power) {
    if (rewards.size() != bases.size()) throw Error(ErrorKind::internal, "BaseProblem::evaluate: one reward per base");
    for (const BaseChoice &b : bases)
        if (!(b.value >= 0 && b.value <= 1 && b.roughness >= 0 && b.roughness <= 1))
            throw Error(ErrorKind::bad_input, "a base's value and roughness must lie in [0, 1]");
    if (bases.empty()) return;
    const Layout &L = *layout_;
    // As the grid search does: the rays once per (family, roughness) at value 1, then the
    // value as a pure factor of the beams' power through the receiver (grid_search.h), so
    // that a base on the search's grid gets the search's reward to the last bit, and a
    // value sweep costs one ray batch. Rays in chunks of kChunk sets bound the memory.
    constexpr std::size_t kChunk = 64;
    std::vector<std::size_t> order(bases.size());
    for (std::size_t k = 0; k < order.size(); ++k) order[k] = k;
    auto key = [&](std::size_t k) { return std::make_pair(bases[k].glossy, float(bases[k].roughness)); };
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return key(a) < key(b); });
    const std::size_t B = L.beams(), n = std::size_t(L.steps) * L.cells();
    if (power) power->assign(bases.size() * n, 0.0f);
    for (std::size_t first = 0; first < order.size();) {
        // The next chunk of distinct (family, roughness) pairs, and the bases using each.
        std::vector<ParamSet> batch;
        std::vector<std::size_t> owner;   // order index -> batch entry
        std::size_t last = first;
        for (; last < order.size(); ++last) {
            if (last == first || key(order[last]) != key(order[last - 1])) {
                if (batch.size() == kChunk) break;
                ParamSet p = sensor_;
                p.family = family(bases[order[last]].glossy);
                p.value = 1.0f;
                p.roughness = float(bases[order[last]].roughness);
                batch.push_back(p);
            }
            owner.push_back(batch.size() - 1);
        }
        const std::vector<float> beam = engine_.beam_power(L, batch, nullptr);
        for (std::size_t i = first; i < last; ++i) {
            const std::size_t k = order[i];
            const float scale = float(bases[k].value);
            grids_from_beam_power(L, {beam.data() + owner[i - first] * B, B}, {&scale, 1}, sensor_, scratch_);
            std::span<const float> sim(scratch_.power.data(), n);
            rewards[k] = material_reward(reference_.power, sim, reference_.cells(), reference_.step_limit, encoding_);
            if (power) std::copy(sim.begin(), sim.end(), power->begin() + std::ptrdiff_t(k * n));
        }
        first = last;
    }
}

} // namespace fitmat
