#include <fitmat/fit/fit.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>
#include <numeric>

namespace fitmat {

namespace {

constexpr int kFactorIterations = 3;
// Grid points per family that compete, with the optimizers' results, on the reward of the
// material itself.
constexpr int kCandidatesPerFamily = 3;
// Texture rows: four per degree, so that the bilinear lookup at a step's angle returns
// the ratio measured there rather than a blend of neighbouring steps (MDL.md: "or use
// more rows").
constexpr int kTextureRows = 360;

nlohmann::json metrics_json(const GridMetrics &m) {
    return {{"mae_w", m.mean_mae}, {"mre", m.mean_mre}, {"rmse_w", m.mean_rmse}, {"reward", m.reward}, {"step_limit", m.step_limit}};
}

// A material's base as the fit simulates it: no detection threshold and no ceiling, since
// the factors carry what the reference kept (section 4.2), unless a diagnosis found them
// (the corrections): then the factors carry only what the sample did.
ParamSet material_params(const Material &m, const Corrections &c) {
    ParamSet p = base_params(m.family, m.value, m.roughness, Experiment{});
    p.ceiling_digits = 1e30f;
    return c.apply(p);
}

// Gaussian smoothing of every cell's factor curve along the angle, sigma in degrees.
FactorTable smooth(const FactorTable &t, double sigma_deg) {
    if (sigma_deg <= 0) return t;
    FactorTable out = t;
    const double per_row = 90.0 / t.rows;
    const int reach = static_cast<int>(std::ceil(3 * sigma_deg / per_row));
    std::vector<double> w(2 * reach + 1);
    for (int k = -reach; k <= reach; ++k) w[k + reach] = std::exp(-0.5 * std::pow(k * per_row / sigma_deg, 2));
    for (int c = 0; c < t.cells; ++c)
        for (int j = 0; j < t.rows; ++j) {
            double sw = 0, sv = 0;
            for (int k = -reach; k <= reach; ++k) {
                int i = j + k;
                if (i < 0 || i >= t.rows) continue;
                sw += w[k + reach];
                sv += w[k + reach] * t.values[std::size_t(c) * t.rows + i];
            }
            out.values[std::size_t(c) * t.rows + j] = float(sv / sw);
        }
    return out;
}

// Factors of `reference` for material `m`'s base, with the window cross-talk corrections:
// each pass multiplies the factors by reference / simulated material. Beyond a curve's
// measured angles that ratio is held at its last value, not extrapolated: the factors'
// own ends are already the paper's lines, and a line through ratios feeds on itself under
// a detection threshold. A window's last steps before its returns vanish are then
// survivors, and the beams of the window that lie past the last measured angle take the
// extrapolated factors. A steeper tail makes more of them survive, which raises the
// window's mean, and the next ratio swings back further (on white paint with a noisy
// 1700-digit threshold: +5 % at the windows' last steps after three passes, diverging
// after ten).
FactorTable fit_factors(Engine &engine, const Layout &L, const GridSet &reference, const Material &m, const SimGrids &base_sim,
                        const Corrections &cr) {
    Factors f = compute_factors(reference, base_sim, 0, kTextureRows);
    for (int it = 0; it < kFactorIterations; ++it) {
        Material trial = m;
        trial.factors = f.table;
        Factors c = compute_factors(reference, simulate_material(engine, L, trial, cr), 0, kTextureRows, Ends::hold);
        for (std::size_t i = 0; i < f.table.values.size(); ++i) f.table.values[i] = std::max(0.0f, f.table.values[i] * c.table.values[i]);
    }
    return f.table;
}

// The reference with only the steps where keep(step) holds.
GridSet only_steps(const GridSet &g, const std::function<bool(int)> &keep) {
    GridSet out = g;
    for (int s = 0; s < g.steps(); ++s)
        if (!keep(s))
            for (int k = 0; k < g.cells(); ++k) out.power[out.at(s, k)] = kNoValue;
    return out;
}

// Held-out error, k-fold over steps: the factors of each fold are built without its
// steps (the resampling bridges their angles) and scored on them alone, for each
// smoothing width. Returns per width the pooled {mre, rmse} over folds.
nlohmann::json held_out(Engine &engine, const Layout &L, const GridSet &ref, const Material &m, const SimGrids &base_sim,
                        Encoding enc, int folds, const std::vector<double> &widths, const Corrections &c) {
    nlohmann::json out = nlohmann::json::array();
    std::vector<FactorTable> fold_factors;
    for (int f = 0; f < folds; ++f)
        fold_factors.push_back(fit_factors(engine, L, only_steps(ref, [&](int s) { return s % folds != f; }), m, base_sim, c));
    for (double w : widths) {
        double mre = 0, rmse = 0;
        int n = 0;
        for (int f = 0; f < folds; ++f) {
            Material trial = m;
            trial.factors = encode(smooth(fold_factors[f], w), enc);
            SimGrids sim = simulate_material(engine, L, trial, c);
            GridSet test = only_steps(ref, [&](int s) { return s % folds == f; });
            GridMetrics gm = compare_power(test.power, std::span<const float>(sim.power), test.cells(), test.step_limit);
            if (!std::isfinite(gm.mean_mre)) continue;
            mre += gm.mean_mre;
            rmse += gm.mean_rmse;
            ++n;
        }
        out.push_back({{"smoothing_deg", w}, {"mre", n ? mre / n : kNoValue}, {"rmse_w", n ? rmse / n : kNoValue}});
    }
    return out;
}

struct Candidate {
    std::uint32_t family;
    double value, roughness;
    std::string by;
};

// The reward of the material a base really makes: factors through the whole pipeline
// (resampling, corrections), encoded, simulated and compared.
double true_reward(Engine &engine, const Layout &L, const GridSet &ref, Material m, Encoding enc, const Corrections &c) {
    ParamSet p = material_params(m, c);
    SimGrids base_sim = engine.simulate(L, {&p, 1}, nullptr);
    m.encoding = enc;
    m.factors = encode(fit_factors(engine, L, ref, m, base_sim, c), enc);
    SimGrids sim = simulate_material(engine, L, m, c);
    return compare_power(ref.power, std::span<const float>(sim.power), ref.cells(), ref.step_limit).reward;
}

// The best few grid points of each family, for the final choice by true reward.
std::vector<Candidate> top_of_grid(const GridSearchResult &g, int per_family) {
    std::vector<Candidate> out;
    for (size_t f = 0; f < g.reward.size(); ++f) {
        std::vector<int> idx(g.reward[f].size());
        std::iota(idx.begin(), idx.end(), 0);
        std::partial_sort(idx.begin(), idx.begin() + std::min<size_t>(per_family, idx.size()), idx.end(),
                          [&](int a, int b) { return g.reward[f][a] > g.reward[f][b]; });
        for (int k = 0; k < per_family && k < static_cast<int>(idx.size()); ++k) {
            int i = idx[k] / static_cast<int>(g.roughnesses.size()), j = idx[k] % static_cast<int>(g.roughnesses.size());
            out.push_back({g.families[f], g.values[i], g.roughnesses[j], "grid"});
        }
    }
    return out;
}

} // namespace

SimGrids simulate_material(Engine &engine, const Layout &layout, const Material &m, const Corrections &c) {
    if (m.factors.cells != layout.cells()) throw Error(ErrorKind::bad_input, "material grid does not match the simulation grid");
    ParamSet p = material_params(m, c);
    return engine.simulate(layout, {&p, 1}, &m.factors);
}

FitResult fit_dataset(const Dataset &d, const FitOptions &o, Engine &engine, const std::function<void(const std::string &, double)> &progress) {
    auto say = [&](const std::string &s, double x) { if (progress) progress(s, x); };
    FitResult r;
    r.reference = compute_grids(d, o.grid);
    const Experiment &e = d.experiment;
    const Corrections &corr = o.corrections;
    Layout L = make_layout(e, r.reference.spec, corr.apply(o.simulation));
    // Under a corrected geometry each position sees another incidence angle than the
    // nominal poses say: the factor curves are placed at the corrected angles.
    if (corr.offset_deg != 0 || corr.tilt_deg != 0) {
        const SimOptions so = corr.apply(o.simulation);
        for (int s = 0; s < r.reference.steps(); ++s) {
            glm::dmat4 pose = turned_pose(e, s, so.angle_offset_deg) * so.sample_correction;
            glm::dvec3 centre(glm::affineInverse(pose) * glm::dvec4(0, 0, 0, 1));
            for (int i = 0; i < r.reference.spec.n; ++i)
                for (int j = 0; j < r.reference.spec.n; ++j) {
                    double &t = r.reference.theta_deg[r.reference.at(s, i * r.reference.spec.n + j)];
                    if (std::isfinite(t)) t = incidence_angle_deg(centre, r.reference.spec.position(i, j));
                }
        }
    }
    ParamSet base = corr.apply(base_params(kernel::FM_DIFFUSE_FUJII, 1, 0, e));
    const std::uint32_t diffuse = o.classic_diffuse ? kernel::FM_DIFFUSE_CLASSIC : kernel::FM_DIFFUSE_FUJII;
    const std::uint32_t glossy = bsdf_family(o.glossy).id;
    if (!bsdf_family(glossy).glossy) throw Error(ErrorKind::bad_input, "--glossy must name a glossy family");

    GridSearchSpec spec;
    spec.families = {diffuse, glossy};
    spec.values = o.values;
    spec.roughnesses = o.roughnesses;
    spec.encoding = o.encoding;
    say("grid search", 0);
    r.search = grid_search(engine, L, r.reference, base, spec, [&](double x) { say("grid search", x); });

    // NLopt per family with multi-start, within a share of the grid search's evaluations.
    const int budget = std::max(8, int(o.optimizer_share * double(r.search.evaluations)) / int(spec.families.size()));
    nlohmann::json runs = nlohmann::json::array();
    runs.push_back({{"algorithm", "grid"}, {"family", bsdf_family(r.search.best_family).name}, {"value", r.search.best_value},
                    {"roughness", r.search.best_roughness}, {"reward", r.search.best_reward},
                    {"evaluations", r.search.evaluations}, {"seconds", r.search.seconds}});
    std::vector<Candidate> candidates = top_of_grid(r.search, kCandidatesPerFamily);
    for (std::uint32_t fam : spec.families) {
        say(o.optimizer + " " + bsdf_family(fam).name, 0);
        OptimizerRun run = optimize_base(engine, L, r.reference, base, fam, o.optimizer, o.starts, budget, o.encoding);
        runs.push_back({{"algorithm", run.algorithm}, {"family", bsdf_family(fam).name}, {"value", run.value},
                        {"roughness", run.roughness}, {"reward", run.reward}, {"evaluations", run.evaluations},
                        {"seconds", run.seconds}});
        candidates.push_back({fam, run.value, run.roughness, run.algorithm});
    }
    // The searches score bases by a grid-level model of the material they make; the final
    // choice among their best candidates is by the reward of the material itself.
    say("choosing the base", 0);
    std::uint32_t best_family = candidates.front().family;
    double best_value = candidates.front().value, best_rough = candidates.front().roughness, best_reward = -1;
    std::string chosen_by = candidates.front().by;
    nlohmann::json finalists = nlohmann::json::array();
    for (const Candidate &c : candidates) {
        Material trial;
        trial.name = e.material;
        trial.grid = o.grid;
        trial.family = c.family;
        trial.value = float(c.value);
        trial.roughness = float(c.roughness);
        double reward = true_reward(engine, L, r.reference, trial, o.encoding, corr);
        say("choosing the base", double(finalists.size() + 1) / double(candidates.size()));
        finalists.push_back({{"family", bsdf_family(c.family).name}, {"value", c.value}, {"roughness", c.roughness}, {"from", c.by},
                             {"material_reward", reward}});
        if (reward > best_reward) {
            best_reward = reward;
            best_family = c.family;
            best_value = c.value;
            best_rough = c.roughness;
            chosen_by = c.by;
        }
    }

    say("factors", 0);
    Material &m = r.material;
    m.name = e.material;
    m.grid = o.grid;
    m.family = best_family;
    m.value = float(best_value);
    m.roughness = float(best_rough);
    m.encoding = o.encoding;
    ParamSet chosen = material_params(m, corr);
    SimGrids base_sim = engine.simulate(L, {&chosen, 1}, nullptr);
    GridMetrics base_only = compare_power(r.reference.power, std::span<const float>(base_sim.power), r.reference.cells(), r.reference.step_limit);
    r.base_grids = base_sim;
    Factors f;
    f.table = fit_factors(engine, L, r.reference, m, base_sim, corr);
    f.from_data = compute_factors(r.reference, base_sim, 0, kTextureRows).from_data;

    // Held-out error and the smoothing it recommends.
    nlohmann::json heldout = nullptr;
    double smoothing = std::max(0.0, o.smoothing_deg);
    if (o.folds >= 2) {
        say("held-out error", 0);
        heldout = held_out(engine, L, r.reference, m, base_sim, o.encoding, o.folds, kSmoothingCandidates, corr);
        double best = INFINITY, best_w = 0;
        for (const auto &h : heldout)
            if (double(h["rmse_w"]) < best) { best = h["rmse_w"]; best_w = h["smoothing_deg"]; }
        if (o.smoothing_deg < 0) smoothing = best_w;
        heldout = {{"folds", o.folds}, {"by_smoothing", heldout}, {"best_smoothing_deg", best_w},
                   {"unsmoothed_rmse_w", heldout[0]["rmse_w"]}, {"unsmoothed_mre", heldout[0]["mre"]}, {"best_rmse_w", best},
                   {"smoothing_gain", 1.0 - best / double(heldout[0]["rmse_w"])}};
    }
    f.table = smooth(f.table, smoothing);

    // What the encoding costs: the chosen base under each encoding (clipping and
    // quantisation of the same factors), and, unless skipped, each encoding's own fit
    // (its own base from a grid search on its own reward) with its gain over u8.
    nlohmann::json encodings = nlohmann::json::object();
    for (Encoding enc : {Encoding::u8, Encoding::u16, Encoding::floating}) {
        EncodingCost cost;
        Material trial = m;
        trial.encoding = enc;
        trial.factors = encode(f.table, enc, &cost);
        SimGrids sim = simulate_material(engine, L, trial, corr);
        GridMetrics gm = compare_power(r.reference.power, std::span<const float>(sim.power), r.reference.cells(), r.reference.step_limit);
        encodings[encoding_name(enc)] = {{"clipped_share", cost.clipped_share}, {"max_quantization", cost.max_quantization},
                                         {"in_sample", metrics_json(gm)}};
        if (enc == o.encoding) {
            m.factors = trial.factors;
            r.material_grids = std::move(sim);
        }
        if (!o.compare_encodings) continue;
        nlohmann::json own = encodings[encoding_name(enc)]["in_sample"];
        nlohmann::json own_base = {{"family", bsdf_family(m.family).name}, {"value", m.value}, {"roughness", m.roughness}};
        if (enc != o.encoding) {
            say("fit for " + encoding_name(enc), 0);
            GridSearchSpec es = spec;
            es.encoding = enc;
            GridSearchResult g = grid_search(engine, L, r.reference, base, es, [&](double x) { say("fit for " + encoding_name(enc), x); });
            Material other = m;
            double other_best = -1;
            // Its own grid search's best, and the main fit's base, compete on the
            // material reward under this encoding.
            std::vector<Candidate> own_candidates = top_of_grid(g, kCandidatesPerFamily);
            own_candidates.push_back({m.family, m.value, m.roughness, "main fit"});
            for (const Candidate &c : own_candidates) {
                Material t = m;
                t.family = c.family;
                t.value = float(c.value);
                t.roughness = float(c.roughness);
                double rw = true_reward(engine, L, r.reference, t, enc, corr);
                say("fit for " + encoding_name(enc), 1);
                if (rw > other_best) { other_best = rw; other = t; }
            }
            other.encoding = enc;
            ParamSet op = material_params(other, corr);
            other.factors = encode(smooth(fit_factors(engine, L, r.reference, other, engine.simulate(L, {&op, 1}, nullptr), corr), smoothing), enc);
            SimGrids os = simulate_material(engine, L, other, corr);
            own = metrics_json(compare_power(r.reference.power, std::span<const float>(os.power), r.reference.cells(), r.reference.step_limit));
            own_base = {{"family", bsdf_family(other.family).name}, {"value", other.value}, {"roughness", other.roughness}};
        }
        encodings[encoding_name(enc)]["own_fit"] = {{"base", own_base}, {"in_sample", own}};
    }
    if (o.compare_encodings) {
        double u8 = encodings["u8"]["own_fit"]["in_sample"]["rmse_w"];
        for (auto &[name, en] : encodings.items()) en["own_fit"]["gain_over_u8"] = 1.0 - double(en["own_fit"]["in_sample"]["rmse_w"]) / u8;
    }
    const nlohmann::json &in_sample = encodings[encoding_name(o.encoding)]["in_sample"];
    m.metadata = {{"corrections", corr.json()},
                  {"metrics", {{"in_sample_mre", in_sample["mre"]}, {"in_sample_rmse_w", in_sample["rmse_w"]}}},
                  {"fitted_by", "fitmat"}, {"diffuse_model", o.classic_diffuse ? "classic" : "fujii"},
                  {"sensor", {{"radiometric_constant", e.sensor.radiometric_constant}, {"power_scale", e.sensor.power_scale},
                              {"power_base", e.sensor.power_base}, {"max_digits", e.sensor.max_digits}}}};
    r.report = {{"material", e.material},
                {"grid", o.grid},
                {"encoding", encoding_name(o.encoding)},
                {"base", {{"family", bsdf_family(m.family).name}, {"mdl", bsdf_family(m.family).mdl}, {"value", m.value},
                          {"roughness", m.roughness}, {"chosen_by", chosen_by}}},
                {"step_limit", r.reference.step_limit},
                {"optimizers", runs},
                {"finalists", finalists},
                {"metrics", {{"base_only", metrics_json(base_only)}, {"in_sample", in_sample}}},
                {"encodings", encodings},
                {"measured_texels", double(std::count(f.from_data.begin(), f.from_data.end(), 1)) / double(f.from_data.size())},
                {"smoothing_deg", smoothing},
                {"corrections", corr.json()},
                {"held_out", heldout}};
    say("done", 1);
    return r;
}

} // namespace fitmat
