#include <fitmat/fit/fit.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

namespace fitmat {

namespace {

constexpr int kFactorIterations = 3;
// Texture rows: four per degree, so that the bilinear lookup at a step's angle returns
// the ratio measured there rather than a blend of neighbouring steps (MDL.md: "or use
// more rows").
constexpr int kTextureRows = 360;

nlohmann::json metrics_json(const GridMetrics &m) {
    return {{"mae_w", m.mean_mae}, {"mre", m.mean_mre}, {"rmse_w", m.mean_rmse}, {"reward", m.reward}, {"step_limit", m.step_limit}};
}

ParamSet material_params(const Material &m, const Experiment &e) {
    // No detection threshold: the factors carry what the reference kept (section 4.2).
    return base_params(m.family, m.value, m.roughness, e);
}

} // namespace

SimGrids simulate_material(Engine &engine, const Layout &layout, const Material &m) {
    if (m.factors.cells != layout.cells()) throw Error(ErrorKind::bad_input, "material grid does not match the simulation grid");
    ParamSet p = base_params(m.family, m.value, m.roughness, Experiment{});
    p.ceiling_digits = 1e30f;
    return engine.simulate(layout, {&p, 1}, &m.factors);
}

FitResult fit_dataset(const Dataset &d, const FitOptions &o, Engine &engine, const std::function<void(const std::string &, double)> &progress) {
    auto say = [&](const std::string &s, double x) { if (progress) progress(s, x); };
    FitResult r;
    r.reference = compute_grids(d, o.grid);
    const Experiment &e = d.experiment;
    Layout L = make_layout(e, r.reference.spec, o.simulation);
    ParamSet base = base_params(kernel::FM_DIFFUSE_FUJII, 1, 0, e);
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
    std::uint32_t best_family = r.search.best_family;
    double best_value = r.search.best_value, best_rough = r.search.best_roughness, best_reward = r.search.best_reward;
    std::string chosen_by = "grid";
    for (std::uint32_t fam : spec.families) {
        say(o.optimizer + " " + bsdf_family(fam).name, 0);
        OptimizerRun run = optimize_base(engine, L, r.reference, base, fam, o.optimizer, o.starts, budget, o.encoding);
        runs.push_back({{"algorithm", run.algorithm}, {"family", bsdf_family(fam).name}, {"value", run.value},
                        {"roughness", run.roughness}, {"reward", run.reward}, {"evaluations", run.evaluations},
                        {"seconds", run.seconds}});
        if (run.reward > best_reward) {
            best_reward = run.reward;
            best_family = fam;
            best_value = run.value;
            best_rough = run.roughness;
            chosen_by = run.algorithm;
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
    ParamSet chosen = material_params(m, e);
    SimGrids base_sim = engine.simulate(L, {&chosen, 1}, nullptr);
    GridMetrics base_only = compare_power(r.reference.power, std::span<const float>(base_sim.power), r.reference.cells(), r.reference.step_limit);
    Factors f = compute_factors(r.reference, base_sim, 0, kTextureRows);
    // A grid position's window reaches half a cell into its neighbours, and its beams
    // take their factors from the cells they hit: the factors of ratio alone leave the
    // neighbours' share in every simulated grid value. A few multiplicative corrections
    // by the remaining ratio (a Jacobi iteration of that diagonally dominant system)
    // make the simulated grids reproduce the reference.
    for (int it = 0; it < kFactorIterations; ++it) {
        Material trial = m;
        trial.factors = f.table;
        Factors c = compute_factors(r.reference, simulate_material(engine, L, trial), 0, kTextureRows);
        for (std::size_t i = 0; i < f.table.values.size(); ++i) f.table.values[i] = std::max(0.0f, f.table.values[i] * c.table.values[i]);
    }

    nlohmann::json encodings = nlohmann::json::object();
    for (Encoding enc : {Encoding::u8, Encoding::u16, Encoding::floating}) {
        EncodingCost cost;
        Material trial = m;
        trial.encoding = enc;
        trial.factors = encode(f.table, enc, &cost);
        SimGrids sim = simulate_material(engine, L, trial);
        GridMetrics gm = compare_power(r.reference.power, std::span<const float>(sim.power), r.reference.cells(), r.reference.step_limit);
        encodings[encoding_name(enc)] = {{"clipped_share", cost.clipped_share}, {"max_quantization", cost.max_quantization},
                                         {"in_sample", metrics_json(gm)}};
        if (enc == o.encoding) m.factors = trial.factors;
    }
    const nlohmann::json &in_sample = encodings[encoding_name(o.encoding)]["in_sample"];
    m.metadata = {{"metrics", {{"in_sample_mre", in_sample["mre"]}, {"in_sample_rmse_w", in_sample["rmse_w"]}}},
                  {"fitted_by", "fitmat"}, {"diffuse_model", o.classic_diffuse ? "classic" : "fujii"}};
    r.report = {{"material", e.material},
                {"grid", o.grid},
                {"encoding", encoding_name(o.encoding)},
                {"base", {{"family", bsdf_family(m.family).name}, {"mdl", bsdf_family(m.family).mdl}, {"value", m.value},
                          {"roughness", m.roughness}, {"chosen_by", chosen_by}}},
                {"step_limit", r.reference.step_limit},
                {"optimizers", runs},
                {"metrics", {{"base_only", metrics_json(base_only)}, {"in_sample", in_sample}}},
                {"encodings", encodings},
                {"measured_texels", double(std::count(f.from_data.begin(), f.from_data.end(), 1)) / double(f.from_data.size())},
                {"not_yet", "held-out k-fold error, noise-aware smoothing and report.html are not implemented yet"}};
    say("done", 1);
    return r;
}

} // namespace fitmat
