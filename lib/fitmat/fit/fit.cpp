#include <fitmat/fit/fit.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>

#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>
#include <cstdio>
#include <numeric>
#include <optional>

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

// x with `digits` decimals, for messages.
std::string fixed(double x, int digits) {
    char b[32];
    std::snprintf(b, sizeof b, "%.*f", digits, x);
    return b;
}

// A material's base as the fit simulates it: no detection threshold and no ceiling, since
// the factors carry what the reference kept (section 4.2), unless a diagnosis found them
// (the corrections): then the factors carry only what the sample did.
ParamSet material_params(const Material &m, const Corrections &c) {
    ParamSet p = material_base(m);
    p.ceiling_digits = 1e30f;
    return c.apply(p);
}

// The factors `total` (the whole multiplier per cell) as material m stores them: for the
// paper's single base, encoded as they are; for a mix base, each cell's mix scale chosen
// first (Material::cell_scale) and the residual total / scale encoded. The scale is the
// cell's median factor, so that the residual is close to 1 (raised to the largest over
// float's cap where that is more), or for u8 and u16, which stop at 1, its largest; either
// way at most 1 / (value + the lobes' weights), which keeps the cell's mix weights at a sum of at
// most 1, where df::normalized_mix is the plain sum (MDL.md).
void store_factors(Material &m, const FactorTable &total, Encoding enc, EncodingCost *cost = nullptr) {
    m.encoding = enc;
    if (!m.is_mix()) {
        m.factors = encode(total, enc, cost);
        return;
    }
    const int rows = total.rows;
    const double cap = 1.0 / (double(m.value) + (m.has_lobe() ? double(m.lobe_weight) : 0.0) + (m.has_second_lobe() ? double(m.lobe2_weight) : 0.0));
    m.cell_scale.assign(std::size_t(total.cells), 1.0f);
    FactorTable residual = total;
    for (int c = 0; c < total.cells; ++c) {
        std::vector<float> col(total.values.begin() + std::ptrdiff_t(c) * rows, total.values.begin() + std::ptrdiff_t(c + 1) * rows);
        double level;
        if (enc == Encoding::floating) {
            // The median, raised where needed so that the residual stays under float's cap:
            // on a mirror the rows past its few measured degrees hold extrapolated factors
            // near 0, and a median of those would clip every measured row.
            const float top = *std::max_element(col.begin(), col.end());
            std::nth_element(col.begin(), col.begin() + rows / 2, col.end());
            level = std::max(double(col[std::size_t(rows / 2)]), double(top) / kMaxFloatFactor);
        } else {
            level = *std::max_element(col.begin(), col.end());
        }
        const double scale = std::clamp(level, 1e-6, cap);
        m.cell_scale[std::size_t(c)] = float(scale);
        for (int j = 0; j < rows; ++j) residual.values[std::size_t(c) * rows + j] = float(total.values[std::size_t(c) * rows + j] / scale);
    }
    m.factors = encode(residual, enc, cost);
    for (int c = 0; c < total.cells; ++c)
        for (int j = 0; j < rows; ++j) m.factors.values[std::size_t(c) * rows + j] *= m.cell_scale[std::size_t(c)];
}

// A single-family base (the paper's) of a search's candidate.
Material single_base(const std::string &name, int grid, std::uint32_t family, double value, double roughness) {
    Material m;
    m.name = name;
    m.grid = grid;
    m.family = family;
    m.value = float(value);
    m.roughness = float(roughness);
    return m;
}

// The physical base as a material: cell scales are chosen when its factors are stored.
Material physical_material(const std::string &name, int grid, const PhysicalBase &b) {
    Material m = single_base(name, grid, b.family, b.value, b.roughness);
    m.lobe_family = b.lobe_family;
    m.lobe_weight = float(b.lobe_weight);
    m.lobe_roughness = float(b.lobe_roughness);
    m.lobe2_weight = float(b.lobe2_weight);
    m.lobe2_roughness = float(b.lobe2_roughness);
    m.cell_scale.assign(std::size_t(grid) * std::size_t(grid), 1.0f);
    return m;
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
// smoothing width. Returns per width the mean {mre, rmse} over folds.
std::vector<SmoothingScore> held_out(Engine &engine, const Layout &L, const GridSet &ref, const Material &m, const SimGrids &base_sim,
                                     Encoding enc, int folds, const std::vector<double> &widths, const Corrections &c) {
    std::vector<SmoothingScore> out;
    std::vector<FactorTable> fold_factors;
    for (int f = 0; f < folds; ++f)
        fold_factors.push_back(fit_factors(engine, L, only_steps(ref, [&](int s) { return s % folds != f; }), m, base_sim, c));
    for (double w : widths) {
        double mre = 0, rmse = 0;
        int n = 0;
        for (int f = 0; f < folds; ++f) {
            Material trial = m;
            store_factors(trial, smooth(fold_factors[f], w), enc);
            SimGrids sim = simulate_material(engine, L, trial, c);
            GridSet test = only_steps(ref, [&](int s) { return s % folds == f; });
            GridMetrics gm = compare_power(test.power, std::span<const float>(sim.power), test.cells(), test.step_limit);
            if (!std::isfinite(gm.mean_mre)) continue;
            mre += gm.mean_mre;
            rmse += gm.mean_rmse;
            ++n;
        }
        out.push_back({w, n ? mre / n : kNoValue, n ? rmse / n : kNoValue});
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
    store_factors(m, fit_factors(engine, L, ref, m, base_sim, c), enc);
    SimGrids sim = simulate_material(engine, L, m, c);
    return compare_power(ref.power, std::span<const float>(sim.power), ref.cells(), ref.step_limit).reward;
}

// A base's material at a glance: its factors through the pipeline, stored under the
// encoding, simulated and scored in-sample; and, with folds, its unsmoothed k-fold
// held-out error.
BaseScore summarize(Engine &engine, const Layout &L, const GridSet &ref, Material m, Encoding enc, int folds, const Corrections &c) {
    BaseScore out;
    out.base = m;
    ParamSet p = material_params(m, c);
    SimGrids base_sim = engine.simulate(L, {&p, 1}, nullptr);
    EncodingCost cost;
    store_factors(m, fit_factors(engine, L, ref, m, base_sim, c), enc, &cost);
    SimGrids sim = simulate_material(engine, L, m, c);
    out.in_sample = compare_power(ref.power, std::span<const float>(sim.power), ref.cells(), ref.step_limit);
    out.base_only = compare_power(ref.power, std::span<const float>(base_sim.power), ref.cells(), ref.step_limit);
    out.clipped_share = cost.clipped_share;
    if (folds >= 2) {
        const SmoothingScore h = held_out(engine, L, ref, m, base_sim, enc, folds, {0.0}, c)[0];
        out.held_out = HeldOutScore{folds, h.mre, h.rmse_w};
    }
    return out;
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

void check_grid_against_beams(const Experiment &e, int grid, const std::filesystem::path &where) {
    // 5 % of slack: a cell as wide as the beams' spacing still holds a return at every
    // step, so a grid of ROI / spacing cells rounded to the nearest whole one passes.
    const double spacing = beam_spacing_m(e), finest = 0.95 * spacing;
    const double cell = std::min(e.roi.size.x, e.roi.size.y) / grid;
    if (cell >= finest) return;
    const int most = std::max(1, int(std::floor(std::min(e.roi.size.x, e.roi.size.y) / finest)));
    fail(ErrorKind::bad_input, where,
         "grid " + std::to_string(grid) + " has cells of " + fixed(cell * 1e3, 2) + " mm, finer than the beams' spacing of " +
             fixed(spacing * 1e3, 2) + " mm on the sample: many cells would hold no return and the factors could not "
             "reproduce the scan; use --grid " + std::to_string(most) + " or less");
}

SimGrids simulate_material(Engine &engine, const Layout &layout, const Material &m, const Corrections &c) {
    if (m.factors.cells != layout.cells()) throw Error(ErrorKind::bad_input, "material grid does not match the simulation grid");
    ParamSet p = material_params(m, c);
    return engine.simulate(layout, {&p, 1}, &m.factors);
}

bool physical_preferred(const BaseScore &phys, const BaseScore &single, std::string &why) {
    const auto standing = [](const BaseScore &s) {
        const double mre = s.in_sample.mean_mre;
        if (!std::isfinite(mre)) return 4;
        return (mre <= kReproduceMre ? 0 : 2) + (s.clipped_share > 0 ? 1 : 0);
    };
    const int sp = standing(phys), ss = standing(single);
    static const char *kStanding[] = {"reproduces its scan", "reproduces its scan with some factor texels clipped",
                                      "misses its scan by more than 2 %", "misses its scan by more than 2 % with factor texels clipped",
                                      "has no cell within the step limit"};
    const double mp = phys.in_sample.mean_mre, ms = single.in_sample.mean_mre;
    const double cp = phys.clipped_share, cs = single.clipped_share;
    bool physical = true;
    if (sp != ss) {
        physical = sp < ss;
        why = std::string("the ") + (physical ? "physical" : "single") + " base's material " + kStanding[std::min(sp, ss)] +
           " and the " + (physical ? "single" : "physical") + " base's " + kStanding[std::max(sp, ss)];
    } else if (sp == 0) {
        why = "the sample's physical model";
    } else if (sp == 1) {
        physical = !(cs < cp);
        why = std::string("both bases' materials reproduce their scan with some factor texels clipped; the ") +
           (physical ? "physical" : "single") + " base clips fewer";
    } else {
        physical = !(ms < mp);
        why = std::string("neither base's material reproduces its scan; the ") + (physical ? "physical" : "single") +
           " base's in-sample error is lower";
    }
    return physical;
}

namespace {

// One fit, stage by stage: the reference grids at the corrected angles, the paper's single
// base (grid search, NLopt, the final choice by the material's reward), the physical base
// against it, the factors, the held-out error and smoothing, what each encoding costs, and
// the report.
class FitRun {
public:
    FitRun(const Dataset &dataset, const FitOptions &options, Engine &eng, const std::function<void(const std::string &, double)> &prog)
        : d(dataset), e(dataset.experiment), o(options), corr(options.corrections), engine(eng), progress(prog) {}
    FitResult run();

private:
    void say(const std::string &s, double x) const { if (progress) progress(s, x); }
    void reference();
    void single_base_search();
    void choose_base();
    void factors();
    void held_out_and_smoothing();
    void encodings_and_own_fits();
    EncodingScore::OwnFit own_fit(Encoding enc, const EncodingScore &score);
    void report();

    const Dataset &d;
    const Experiment &e;
    const FitOptions &o;
    const Corrections &corr;
    Engine &engine;
    const std::function<void(const std::string &, double)> &progress;
    FitResult r;
    std::optional<Layout> L;
    ParamSet base;
    GridSearchSpec spec;
    FitSummary &sum = r.summary;
    std::uint32_t best_family = 0;
    double best_value = 0, best_rough = 0;
    Factors f;
};

FitResult FitRun::run() {
    reference();
    single_base_search();
    choose_base();
    factors();
    held_out_and_smoothing();
    encodings_and_own_fits();
    report();
    say("done", 1);
    return std::move(r);
}

// The reference grids. Under a corrected geometry each position sees another incidence
// angle than the nominal poses say: the factor curves are placed at the corrected angles.
void FitRun::reference() {
    check_grid_against_beams(e, o.grid, d.folder);
    r.reference = compute_grids(d, o.grid);
    L.emplace(make_layout(e, r.reference.spec, corr.apply(o.simulation)));
    if (corr.offset_deg == 0 && corr.tilt_deg == 0) return;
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

// The paper's base (sections 4.2-4.3): a grid search over two families, NLopt per family
// with multi-start within a share of the grid search's evaluations, then the final choice
// among their best candidates by the reward of the material itself (the searches score
// bases by a grid-level model of the material they make).
void FitRun::single_base_search() {
    base = corr.apply(base_params(kernel::FM_DIFFUSE_FUJII, 1, 0, e));
    const std::uint32_t diffuse = o.classic_diffuse ? kernel::FM_DIFFUSE_CLASSIC : kernel::FM_DIFFUSE_FUJII;
    const std::uint32_t glossy = bsdf_family(o.glossy).id;
    if (!bsdf_family(glossy).glossy) throw Error(ErrorKind::bad_input, "--glossy must name a glossy family");
    spec.families = {diffuse, glossy};
    spec.values = o.values;
    spec.roughnesses = o.roughnesses;
    spec.encoding = o.encoding;
    say("grid search", 0);
    r.search = grid_search(engine, *L, r.reference, base, spec, [&](double x) { say("grid search", x); });
    const int budget = std::max(8, int(o.optimizer_share * double(r.search.evaluations)) / int(spec.families.size()));
    sum.optimizers.push_back({"grid", r.search.best_family, r.search.best_value, r.search.best_roughness, r.search.best_reward,
                              long(r.search.evaluations), r.search.seconds});
    std::vector<Candidate> candidates = top_of_grid(r.search, kCandidatesPerFamily);
    for (std::uint32_t fam : spec.families) {
        say(o.optimizer + " " + bsdf_family(fam).name, 0);
        OptimizerRun run = optimize_base(engine, *L, r.reference, base, fam, o.optimizer, o.starts, budget, o.encoding);
        sum.optimizers.push_back({run.algorithm, fam, run.value, run.roughness, run.reward, long(run.evaluations), run.seconds});
        candidates.push_back({fam, run.value, run.roughness, run.algorithm});
    }
    say("choosing the base", 0);
    best_family = candidates.front().family;
    best_value = candidates.front().value, best_rough = candidates.front().roughness;
    double best_reward = -1;
    sum.chosen_by = candidates.front().by;
    for (const Candidate &c : candidates) {
        Material trial;
        trial.name = e.material;
        trial.grid = o.grid;
        trial.family = c.family;
        trial.value = float(c.value);
        trial.roughness = float(c.roughness);
        double reward = true_reward(engine, *L, r.reference, trial, o.encoding, corr);
        say("choosing the base", double(sum.finalists.size() + 1) / double(candidates.size()));
        sum.finalists.push_back({c.family, c.value, c.roughness, c.by, reward});
        if (reward > best_reward) {
            best_reward = reward;
            best_family = c.family;
            best_value = c.value;
            best_rough = c.roughness;
            sum.chosen_by = c.by;
        }
    }
}

// The physical base against the single one (physical_preferred).
void FitRun::choose_base() {
    const Material single = single_base(e.material, o.grid, best_family, best_value, best_rough);
    Material chosen_base = single;
    BaseComparison &b = sum.bases;
    b.why = "--base single";
    if (o.base == BaseMode::physical && !o.physical) b.why = "no physical model was fitted";
    if (o.base == BaseMode::physical && o.physical) {
        say("physical base", 0);
        const Material phys = physical_material(e.material, o.grid, *o.physical);
        b.physical = summarize(engine, *L, r.reference, phys, o.encoding, o.folds, corr);
        b.single = summarize(engine, *L, r.reference, single, o.encoding, o.folds, corr);
        b.physical_fitted = o.physical_report;
        if (physical_preferred(*b.physical, *b.single, b.why)) chosen_base = phys;
        if (b.physical->held_out && b.single->held_out && std::isfinite(b.physical->held_out->mre) && std::isfinite(b.single->held_out->mre))
            b.heldout_gain_of_physical = 1.0 - b.physical->held_out->mre / b.single->held_out->mre;
    }
    b.physical_chosen = !chosen_base.cell_scale.empty();
    r.material = chosen_base;
    r.material.encoding = o.encoding;
}

// The measured factors of the chosen base (paper section 4.2).
void FitRun::factors() {
    say("factors", 0);
    ParamSet chosen = material_params(r.material, corr);
    r.base_grids = engine.simulate(*L, {&chosen, 1}, nullptr);
    sum.base_only = compare_power(r.reference.power, std::span<const float>(r.base_grids.power), r.reference.cells(), r.reference.step_limit);
    f.table = fit_factors(engine, *L, r.reference, r.material, r.base_grids, corr);
    f.from_data = compute_factors(r.reference, r.base_grids, 0, kTextureRows).from_data;
}

// Held-out error per smoothing width, and the smoothing it recommends (--smoothing auto).
void FitRun::held_out_and_smoothing() {
    sum.smoothing_deg = std::max(0.0, o.smoothing_deg);
    if (o.folds >= 2) {
        say("held-out error", 0);
        HeldOutBySmoothing h;
        h.folds = o.folds;
        h.by_smoothing = held_out(engine, *L, r.reference, r.material, r.base_grids, o.encoding, o.folds, kSmoothingCandidates, corr);
        h.best_rmse_w = INFINITY;
        for (const SmoothingScore &w : h.by_smoothing)
            if (w.rmse_w < h.best_rmse_w) h.best_rmse_w = w.rmse_w, h.best_smoothing_deg = w.smoothing_deg;
        if (o.smoothing_deg < 0) sum.smoothing_deg = h.best_smoothing_deg;
        sum.held_out = std::move(h);
    }
    f.table = smooth(f.table, sum.smoothing_deg);
}

// What the encoding costs: the chosen base under each encoding (clipping and quantisation
// of the same factors), and, unless skipped, each encoding's own fit (its own base from a
// grid search on its own reward) with its gain over u8.
void FitRun::encodings_and_own_fits() {
    Material &m = r.material;
    for (Encoding enc : {Encoding::u8, Encoding::u16, Encoding::floating}) {
        EncodingCost cost;
        Material trial = m;
        store_factors(trial, f.table, enc, &cost);
        SimGrids sim = simulate_material(engine, *L, trial, corr);
        EncodingScore score;
        score.encoding = enc;
        score.clipped_share = cost.clipped_share;
        score.max_quantization = cost.max_quantization;
        score.in_sample = compare_power(r.reference.power, std::span<const float>(sim.power), r.reference.cells(), r.reference.step_limit);
        if (enc == o.encoding) {
            m.factors = trial.factors;
            m.cell_scale = trial.cell_scale;
            r.material_grids = std::move(sim);
            sum.in_sample = score.in_sample;
            sum.reproduction.clipped_share = score.clipped_share;
        }
        if (o.compare_encodings) score.own_fit = own_fit(enc, score);
        sum.encodings.push_back(std::move(score));
    }
    if (o.compare_encodings) {
        const double u8 = sum.encodings.front().own_fit->in_sample.mean_rmse;
        for (EncodingScore &en : sum.encodings) en.own_fit->gain_over_u8 = 1.0 - en.own_fit->in_sample.mean_rmse / u8;
    }
}

// Under another encoding than the fit's: its own grid search's best and the main fit's
// base compete on the material reward under that encoding.
EncodingScore::OwnFit FitRun::own_fit(Encoding enc, const EncodingScore &score) {
    const Material &m = r.material;
    if (enc == o.encoding) return {m, score.in_sample, 0.0};
    say("fit for " + encoding_name(enc), 0);
    GridSearchSpec es = spec;
    es.encoding = enc;
    GridSearchResult g = grid_search(engine, *L, r.reference, base, es, [&](double x) { say("fit for " + encoding_name(enc), x); });
    Material other = m;
    double other_best = -1;
    std::vector<Material> own_candidates;
    for (const Candidate &c : top_of_grid(g, kCandidatesPerFamily))
        own_candidates.push_back(single_base(e.material, o.grid, c.family, c.value, c.roughness));
    own_candidates.push_back(m);
    for (const Material &t : own_candidates) {
        double rw = true_reward(engine, *L, r.reference, t, enc, corr);
        say("fit for " + encoding_name(enc), 1);
        if (rw > other_best) { other_best = rw; other = t; }
    }
    ParamSet op = material_params(other, corr);
    store_factors(other, smooth(fit_factors(engine, *L, r.reference, other, engine.simulate(*L, {&op, 1}, nullptr), corr), sum.smoothing_deg), enc);
    SimGrids os = simulate_material(engine, *L, other, corr);
    return {other, compare_power(r.reference.power, std::span<const float>(os.power), r.reference.cells(), r.reference.step_limit), 0.0};
}

// The summary's last records and the material's metadata: the metrics as recorded and
// corrected, whether the material reproduces its scan (the paper's 2 %) and if not why, and
// the warnings.
void FitRun::report() {
    Material &m = r.material;
    sum.corrections = corr;
    sum.reflectance_absolute = e.sensor.radiometric_calibrated;
    sum.radiometric.constant = e.sensor.radiometric_constant;
    sum.radiometric.calibrated = e.sensor.radiometric_calibrated;
    // The material under the experiment as recorded, none of the corrections applied: what
    // a simulator that knows only the recorded poses and the datasheet would see.
    sum.in_sample_uncorrected = sum.in_sample;
    if (corr.any()) {
        const Layout nominal = make_layout(e, r.reference.spec, o.simulation);
        SimGrids us = simulate_material(engine, nominal, m, Corrections{});
        sum.in_sample_uncorrected = compare_power(r.reference.power, std::span<const float>(us.power), r.reference.cells(), r.reference.step_limit);
    }
    const double clipped = sum.reproduction.clipped_share;
    const double mre = sum.in_sample.mean_mre;
    if (clipped > 0)
        sum.warnings.push_back(fixed(100 * clipped, 3) + " % of the factor texels exceed what " + encoding_name(o.encoding) + " holds (" +
                               (o.encoding == Encoding::floating ? "the cap of 64" : "1.0") + ") and were clipped");
    Reproduction &rp = sum.reproduction;
    rp.mre = mre;
    rp.reproduces = std::isfinite(mre) && mre <= kReproduceMre;
    if (!rp.reproduces) {
        if (clipped > 0) rp.why = "factors clipped by the encoding";
        else if (!std::isfinite(mre)) rp.why = "no cell has a value within the step limit";
        else rp.why = "the factors cannot follow the scan between its windows (beams shared by neighbouring cells under eq. 3)";
        sum.warnings.push_back("the material does not reproduce its scan: in-sample MRE " + fixed(100 * mre, 2) +
                               " % is above the paper's 2 % (" + rp.why + ")");
    }
    if (!e.sensor.radiometric_calibrated)
        sum.warnings.push_back("the scan has no sensor.radiometric_constant: the reflectances are relative (fitmat calibrate)");
    if (!m.cell_scale.empty()) sum.chosen_by = "physical fit";
    sum.measured_texels = double(std::count(f.from_data.begin(), f.from_data.end(), 1)) / double(f.from_data.size());
    m.metadata = {{"corrections", corr.json()},
                  {"metrics", {{"in_sample_mre", sum.in_sample.mean_mre}, {"in_sample_rmse_w", sum.in_sample.mean_rmse}}},
                  {"fitted_by", "fitmat"}, {"diffuse_model", o.classic_diffuse ? "classic" : "fujii"},
                  {"reflectance", e.sensor.radiometric_calibrated
                                      ? "absolute (calibrated radiometric constant)"
                                      : "relative to K = " + fixed(e.sensor.radiometric_constant, 4) + " W m^2 sr (no calibrated radiometric constant)"},
                  {"sensor", {{"radiometric_constant", e.sensor.radiometric_constant}, {"power_scale", e.sensor.power_scale},
                              {"power_base", e.sensor.power_base}, {"max_digits", e.sensor.max_digits},
                              {"radiometric_calibrated", e.sensor.radiometric_calibrated}}}};
    if (e.sensor.law == DigitsLaw::linear) m.metadata["sensor"]["digits_law"] = "linear";
    if (e.sensor.law == DigitsLaw::table)
        m.metadata["sensor"].update({{"digits_law", "table"}, {"table_digits", e.sensor.table_digits}, {"table_power_w", e.sensor.table_power_w}});
}

} // namespace

FitResult fit_dataset(const Dataset &d, const FitOptions &o, Engine &engine, const std::function<void(const std::string &, double)> &progress) {
    return FitRun(d, o, engine, progress).run();
}

} // namespace fitmat
