#include <fitmat/fit/optimize.h>
#include <fitmat/core/error.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

#include <nlopt.hpp>

#include <chrono>
#include <exception>
#include <random>

namespace fitmat {

namespace {
const std::vector<std::pair<std::string, nlopt::algorithm>> &algorithms() {
    static const std::vector<std::pair<std::string, nlopt::algorithm>> a = {
        {"neldermead", nlopt::LN_NELDERMEAD}, {"sbplx", nlopt::LN_SBPLX},     {"bobyqa", nlopt::LN_BOBYQA},
        {"cobyla", nlopt::LN_COBYLA},         {"direct", nlopt::GN_DIRECT_L}, {"crs2", nlopt::GN_CRS2_LM}};
    return a;
}

struct Objective {
    Engine &engine;
    const Layout &layout;
    const GridSet &reference;
    ParamSet params;
    Encoding encoding;
    int evaluations = 0, budget = 0;
    double best = 0, best_value = 0, best_roughness = 0;

    double operator()(const std::vector<double> &x) {
        ++evaluations;
        params.value = float(x[0]);
        params.roughness = float(x[1]);
        SimGrids g = engine.simulate(layout, {&params, 1}, nullptr);
        double r = material_reward(reference.power, std::span<const float>(g.power), reference.cells(), reference.step_limit, encoding);
        if (r > best) { best = r; best_value = x[0]; best_roughness = x[1]; }
        return r;
    }
};

// The objective's own exceptions (a device or memory error) are kept and rethrown with their
// kind once NLopt has stopped: NLopt would turn them into a forced stop of its own.
struct Call {
    Objective &objective;
    std::exception_ptr error;
};
double call(const std::vector<double> &x, std::vector<double> &, void *data) {
    auto &c = *static_cast<Call *>(data);
    try {
        return c.objective(x);
    } catch (...) {
        c.error = std::current_exception();
        throw nlopt::forced_stop();
    }
}
} // namespace

std::vector<std::string> optimizer_names() {
    std::vector<std::string> n;
    for (auto &[name, a] : algorithms()) n.push_back(name);
    return n;
}

int nlopt_algorithm(const std::string &name) {
    std::string known;
    for (auto &[n, a] : algorithms()) {
        if (n == name) return int(a);
        known += (known.empty() ? "" : ", ") + n;
    }
    throw Error(ErrorKind::bad_input, "unknown optimizer '" + name + "' (known: " + known + ")");
}

OptimizerRun optimize_base(Engine &engine, const Layout &L, const GridSet &ref, const ParamSet &base, std::uint32_t family,
                           const std::string &algorithm, int starts, int max_evaluations, Encoding encoding, std::uint64_t seed) {
    auto alg = nlopt::algorithm(nlopt_algorithm(algorithm));
    auto t0 = std::chrono::steady_clock::now();
    const BsdfFamily &fam = bsdf_family(family);
    Objective obj{engine, L, ref, base, encoding};
    obj.params.family = family;
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> U(0, 1);
    const double lo_r = fam.roughness_min, hi_r = fam.roughness_max;
    starts = std::max(1, starts);
    for (int s = 0; s < starts && obj.evaluations < max_evaluations; ++s) {
        nlopt::opt opt(alg, 2);
        opt.set_lower_bounds({1.0 / 255, lo_r});
        opt.set_upper_bounds({1.0, hi_r});
        Call c{obj, nullptr};
        opt.set_max_objective(call, &c);
        opt.set_maxeval(std::max(4, (max_evaluations - obj.evaluations) / (starts - s)));
        opt.set_xtol_rel(1e-4);
        opt.set_initial_step({0.15, 0.15 * (hi_r - lo_r)});
        // Spread starts: the first from the middle, the rest seeded uniformly.
        std::vector<double> x = s == 0 ? std::vector<double>{0.5, 0.5 * (lo_r + hi_r)}
                                       : std::vector<double>{0.05 + 0.9 * U(rng), lo_r + (hi_r - lo_r) * U(rng)};
        double f = 0;
        try {
            opt.optimize(x, f);
        } catch (const nlopt::roundoff_limited &) {
            // NLopt stops on roundoff: the best point so far stands.
        } catch (const std::runtime_error &e) {
            if (!c.error) throw Error(ErrorKind::internal, std::string("NLopt ") + algorithm + " failed: " + e.what());
        }
        if (c.error) std::rethrow_exception(c.error);
    }
    OptimizerRun run;
    run.algorithm = algorithm;
    run.family = family;
    run.value = obj.best_value;
    run.roughness = obj.best_roughness;
    run.reward = obj.best;
    run.evaluations = obj.evaluations;
    run.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    return run;
}

} // namespace fitmat
