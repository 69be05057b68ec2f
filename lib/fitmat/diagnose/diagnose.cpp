#include <fitmat/diagnose/diagnose.h>
#include <fitmat/diagnose/physical_base.h>
#include <fitmat/diagnose/knife_edge.h>
#include <fitmat/engine/layout.h>
#include <fitmat/core/error.h>
#include <fitmat/core/option_rules.h>
#include <fitmat/core/minimize.h>
#include <fitmat/model/bsdf.h>

#include <opencv2/core.hpp>

#include <algorithm>
#include <array>
#include <exception>
#include <functional>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <tuple>
#include <chrono>
#include <limits>
#include <cmath>
#include <cstdio>

namespace fitmat::diagnose {

// The baseline's sensor: the datasheet's ceiling, the survivors' speckle bias from the
// returns' spread (fm/sensor.h), no threshold, the nominal geometry.
Model datasheet_model(const Problem &P) {
    Model m;
    m.ceiling_digits = P.experiment().sensor.max_digits;
    m.datasheet_ceiling_digits = m.ceiling_digits;
    m.speckle_shift_digits = std::pow(P.noise().return_spread, 2) / std::log(P.experiment().sensor.power_base);
    return m;
}

namespace {

using Clock = std::chrono::steady_clock;
double since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

// The intervals of geometry_search's first grid over a geometric knob's range, and those
// of its finest (two refinements of a quarter each).
constexpr int kGeometryCoarse = 12;
constexpr int kGeometryFinest = kGeometryCoarse * 4 * 4;

// One continuous parameter the optimizer moves.
struct Knob {
    std::string name;
    double lo, hi;
    bool geometric;
    std::function<double(const Model &)> get;
    std::function<void(Model &, double)> set;
};

// The candidates that belong to the sensor, not to the sample or the geometry.
bool sensor_effect(const Effect &e) { return e.name == "saturation" || e.name == "detection_threshold"; }
// The candidates tested against a free angular shape before they are named: the ceiling and
// the geometry. A lobe is part of the sample's shape, which a free shape holds. The detection
// threshold is not: every receiver has one, and within the step limit, where the reader's
// grids stop before returns run out, what it leaves is mostly the survivors' bias along the
// angle, which a free curve takes up (a 1700-digit threshold beside an 1850-digit ceiling on
// white paint: 3.8 % held-out gain against the family, 0.3 % under the free shape).
bool shape_tested(const Effect &e) { return e.name == "saturation" || (e.geometric && e.name != "specular_lobe"); }

// A sensor effect's values in the receiver's own readings, where its law is not the
// engine's exponential one (empty otherwise, and for every other effect).
NamedValues readings_of(const Sensor &rs, const Effect &e, const Model &m) {
    if (rs.law == DigitsLaw::exponential || !sensor_effect(e)) return {};
    if (e.name == "detection_threshold") {
        const double thr = rs.digits_from_engine(m.threshold_digits);
        return {{"threshold_digits", thr}, {"noise_digits", rs.digits_noise_from_engine(m.noise_digits, thr)}};
    }
    return {{"ceiling_digits", rs.digits_from_engine(m.ceiling_digits)}};
}

// The value at which a sensor or geometric effect is absent (none for what belongs to the
// sample). A detection threshold at the receiver's lowest reading loses no return.
std::optional<double> null_value(const Effect &e, std::size_t i, const Evidence &ev) {
    if (e.name == "angle_offset" || e.name == "holder_tilt") return 0.0;
    if (e.name == "detection_threshold" && e.parameters[i].name == "threshold_digits") return ev.lowest_reading_digits;
    if (e.name == "saturation") return ev.datasheet_max_digits;
    return std::nullopt;
}

// Why a finding's 95 % interval (1.96 standard errors) holds its null value, if it does.
std::optional<std::string> holds_null(const Effect &e, const std::vector<double> &v, const std::vector<double> &u, const Evidence &ev) {
    for (std::size_t i = 0; i < v.size() && i < u.size(); ++i) {
        const auto null = null_value(e, i, ev);
        if (!null || std::abs(v[i] - *null) > 1.96 * u[i]) continue;
        char words[200];
        std::snprintf(words, sizeof words, "its 95%% interval, %s = %.4g +- %.2g, holds the value without the effect (%.4g)",
                      e.parameters[i].name.c_str(), v[i], 1.96 * u[i], *null);
        return std::string(words);
    }
    return std::nullopt;
}

Knob roughness_knob() {
    return {"roughness", 0.0, 1.0, false, [](const Model &m) { return m.roughness; }, [](Model &m, double x) { m.roughness = x; }};
}

std::vector<Knob> effect_knobs(const Effect &e, const Evidence &ev) {
    std::vector<Knob> k;
    for (std::size_t i = 0; i < e.parameters.size(); ++i) {
        const Parameter &p = e.parameters[i];
        const auto [lo, hi] = e.range ? e.range(ev, p) : std::pair<double, double>{p.lo, p.hi};
        k.push_back({p.name, lo, hi, e.geometric, [&e, i](const Model &m) { return e.get(m)[i]; },
                     [&e, i](Model &m, double x) {
                         auto v = e.get(m);
                         v[i] = x;
                         e.set(m, v);
                     }});
    }
    return k;
}

// The effects measured outside the grids where they can be, and then held: the beam on the
// plate's edges (knife_edge.h), the ceiling on the readings' plateau.
constexpr const char *kBeamDivergence = "beam_divergence";
constexpr const char *kSaturation = "saturation";
// A sensor that clips at C reads C for every return above it, so it piles returns onto one
// reading below max_digits, which no shape, family, geometry or beam of the expected power
// makes. The plateau is taken as measured where the top reading holds at least this many
// returns and kPlateauRatio times the mean of each of the five readings below it. Unclipped
// speckled readings put 5 or more returns on their top reading in 0.1 % of scans
// (studies/plateau_chance.py, effects/saturation.cpp); a smooth distribution of readings
// holds about as many on its top reading as on the next ones.
constexpr int kDecisivePlateau = 50;
constexpr double kPlateauRatio = 10;

// The knobs of a stage: the candidate's parameters first, then those of the effects the
// model already has, then the base roughness. `held`: effects measured outside the grids.
std::vector<Knob> stage_knobs(const Effect *candidate, const Model &current, const Evidence &ev, const std::vector<std::string> &held) {
    std::vector<Knob> k = effect_knobs(*candidate, ev);
    // Earlier geometry stays where its stage put it unless the candidate is geometry too:
    // each of its values costs a layout. Earlier sensor and material parameters always move.
    for (const auto &e : effects())
        if (&e != candidate && e.active(current) && (!e.geometric || candidate->geometric) &&
            std::find(held.begin(), held.end(), e.name) == held.end())
            for (auto &x : effect_knobs(e, ev)) k.push_back(std::move(x));
    k.push_back(roughness_knob());
    return k;
}

struct FitOut {
    Model model;
    std::vector<float> albedo;
    Score score;
    // Every point of a geometric search (the knobs, its profile chi^2), for the finding's
    // profile interval.
    std::vector<std::pair<std::vector<double>, double>> profile = {};
};

Model model_of(const Model &m0, const std::vector<Knob> &knobs, const std::vector<double> &x) {
    Model m = m0;
    for (std::size_t i = 0; i < knobs.size(); ++i) knobs[i].set(m, std::clamp(x[i], knobs[i].lo, knobs[i].hi));
    return m;
}

// NLopt Nelder-Mead over the knobs `which` of x, within their bounds; keeps the best.
void nelder_mead(const std::function<double(const std::vector<double> &)> &f, std::vector<double> &x, const std::vector<Knob> &knobs,
                 const std::vector<std::size_t> &which, double initial_step, int budget) {
    const std::size_t n = which.size();
    if (n == 0) return;
    std::vector<double> y(n), lo(n), hi(n), step(n), xtol(n);
    for (std::size_t i = 0; i < n; ++i) {
        const Knob &k = knobs[which[i]];
        lo[i] = k.lo;
        hi[i] = k.hi;
        step[i] = initial_step * (k.hi - k.lo);
        xtol[i] = 1e-4 * (k.hi - k.lo);
        y[i] = x[which[i]];
    }
    std::vector<double> z = x;
    const Minimum m = fitmat::nelder_mead(
        [&](const std::vector<double> &yy) {
            for (std::size_t i = 0; i < n; ++i) z[which[i]] = yy[i];
            return f(z);
        },
        y, lo, hi, step, xtol, budget);
    if (std::isfinite(m.f))
        for (std::size_t i = 0; i < n; ++i) x[which[i]] = m.x[i];
}

// The search of the geometric knobs `geo` of x through `profile` (which keeps the best
// point in x). A geometric knob's chi^2 is a staircase: the reader's missing fractions
// change a beam at a time as the geometry moves each beam's hit across a window's edge
// (Problem::score), and the power terms between the stairs are smooth and shallow
// (white paint, a 1 deg offset: the stair at the truth is 200 below the one at 0, the power
// part 20). Nelder-Mead stalls on whichever flat it starts on, so each knob is searched by
// grids: with `whole`, 13 points over its range (1 deg for an offset), then twice a grid of
// a quarter of the spacing, +-2 points around the best, which reach half way to the
// neighbours of the coarser grid; without (another round, or a fold's refit from the full
// fit), the finest grid alone. The returns' range terms (Problem::score) add a smooth
// parabola to the stairs, which a last point at its vertex reaches.
void geometry_search(const std::function<double(const std::vector<double> &)> &profile, const std::function<double()> &best,
                     std::vector<double> &x, const std::vector<Knob> &knobs, const std::vector<std::size_t> &geo, bool whole) {
    for (std::size_t gi = 0; gi < geo.size(); ++gi) {
        const std::size_t i = geo[gi];
        const Knob &k = knobs[i];
        double step = (k.hi - k.lo) / kGeometryCoarse;
        if (whole && gi == 0)
            for (int j = 0; j <= kGeometryCoarse; ++j) {
                std::vector<double> y = x;
                y[i] = k.lo + j * step;
                profile(y);
            }
        if (!whole) step /= 4;   // a refit starts at a point the finer grid has placed
        // The finest grid's centre (the best point when it began) and the chi^2 there and at
        // its neighbours.
        std::array<double, 3> near{};
        double centre = x[i];
        for (int level = whole ? 0 : 1; level < 2; ++level) {
            step /= 4;
            centre = x[i];
            near[1] = best();
            for (int j = -2; j <= 2; ++j) {
                if (j == 0) continue;
                std::vector<double> y = x;
                y[i] = std::clamp(centre + j * step, k.lo, k.hi);
                const double f = profile(y);
                if (level == 1 && std::abs(j) == 1) near[std::size_t(j + 1)] = f;
            }
        }
        // Between the finest grid's points: the vertex of the parabola through the centre and
        // its neighbours, where the centre stayed the best and the chi^2 curves up on both
        // sides. The range terms make the profile smooth at this scale (the offsets found on
        // black paint report 0.03-0.10 deg, against the grid's 0.0625 deg).
        const double curv = near[0] - 2 * near[1] + near[2];
        if (x[i] == centre && curv > 0) {
            std::vector<double> y = x;
            y[i] = std::clamp(centre + 0.5 * step * (near[0] - near[2]) / curv, k.lo, k.hi);
            profile(y);
        }
    }
}

// Whether the turntable turns about the sample's own +u axis (a sweep about the horizontal
// axis, FORMAT.md): then turning every step by d about that axis (angle_offset) is the
// pose times a rotation by d about +u (holder_tilt), and the two are one candidate twice.
// Within 1 deg of parallel.
bool offset_is_tilt(const Experiment &e) {
    const glm::dvec3 u = glm::normalize(glm::dvec3(e.steps[0].sample_to_sensor[0]));
    return std::abs(glm::dot(turntable_axis(e), u)) > std::cos(glm::radians(1.0));
}

// Coarse starts refined by Nelder-Mead (fit, below).
constexpr std::size_t kRefinedStarts = 3;

// job(i) for every i in [0, n): on several threads where the engine's calls may overlap
// (Problem::concurrent), else in turn; each job writes only its own results, which the
// caller then takes in order, so the outcome is the same either way. The first job's
// exception (by i) is rethrown once all have ended.
template <class F>
void each(const Problem &P, int n, const F &job) {
    std::vector<std::exception_ptr> failed(static_cast<std::size_t>(std::max(n, 0)));
    #pragma omp parallel for schedule(dynamic) if (P.concurrent() && n > 1)
    for (int i = 0; i < n; ++i) {
        try {
            job(i);
        } catch (...) {
            failed[std::size_t(i)] = std::current_exception();
        }
    }
    for (const auto &x : failed)
        if (x) std::rethrow_exception(x);
}

// Fits the knobs of m0 on the steps of `mask`: the coarse starts as one batch, then NLopt
// Nelder-Mead from the best kRefinedStarts of them, for `rounds` rounds (later rounds from
// the best so far), the albedo profiled after each.
// Knobs that change the rays (a layout per value) are searched by their profile, the
// others refitted at each point on that one layout: a grid over the range, then finer
// grids around the best point (geometry_search). `budget` bounds the evaluations of a
// flat search.
FitOut fit(Problem &P, const Model &m0, std::vector<float> albedo, const std::vector<Knob> &knobs,
           const std::vector<std::vector<double>> &starts, const std::vector<char> &mask, int budget, int rounds,
           double initial_step = 0.03) {
    const std::size_t n = knobs.size();
    std::vector<std::size_t> all, geo, flat;
    for (std::size_t i = 0; i < n; ++i) {
        all.push_back(i);
        (knobs[i].geometric ? geo : flat).push_back(i);
    }
    std::vector<double> x(n);
    for (std::size_t i = 0; i < n; ++i) x[i] = knobs[i].get(m0);
    Model best = m0;
    std::vector<std::pair<std::vector<double>, double>> seen;
    for (int round = 0; round < rounds; ++round) {
        auto chi2 = [&](const std::vector<double> &xx) {
            Model m = model_of(m0, knobs, xx);
            return P.evaluate({&m, 1}, albedo, mask, mask)[0].chi2();
        };
        if (!geo.empty()) {
            // The profile over the geometry: at each of its points the other knobs are
            // refitted on that one layout, from the best point so far.
            const int inner = 6 + 4 * int(flat.size());
            std::vector<double> inner_best = x;
            double best_f = 1e300;
            auto profile = [&](const std::vector<double> &xx) {
                std::vector<double> y = inner_best;
                for (std::size_t i : geo) y[i] = xx[i];
                nelder_mead(chi2, y, knobs, flat, initial_step, inner);
                double f = chi2(y);
                seen.emplace_back(y, f);
                if (f < best_f) best_f = f, inner_best = y;
                return f;
            };
            profile(x);   // the grid spans the effect's own starts
            geometry_search(profile, [&] { return best_f; }, inner_best, knobs, geo, round == 0 && !starts.empty());
            x = inner_best;
            best = model_of(m0, knobs, x);
            albedo = P.evaluate({&best, 1}, albedo, mask, mask)[0].albedo;
            continue;
        }
        if (round == 0 && !starts.empty()) {
            std::vector<Model> batch;
            for (const auto &s : starts) batch.push_back(model_of(m0, knobs, s));
            batch.push_back(model_of(m0, knobs, x));
            auto scores = P.evaluate(batch, albedo, mask, mask);
            std::vector<std::size_t> rank(scores.size());
            std::iota(rank.begin(), rank.end(), std::size_t(0));
            std::stable_sort(rank.begin(), rank.end(), [&](std::size_t a, std::size_t b) { return scores[a].chi2() < scores[b].chi2(); });
            // Nelder-Mead from the best few, the lowest end kept: from the best coarse
            // point alone a threshold fit settled in a second valley on silica black
            // (1293 digits with 25 digits of noise against 1301 and 15, in 4 of 18 null
            // scans), where a coarse grid step favours the wider noise.
            double best_f = 1e300;
            const std::vector<double> from = x;
            const std::size_t refined = std::min(kRefinedStarts, rank.size());
            std::vector<std::vector<double>> ys(refined);
            std::vector<double> fs(refined);
            each(P, int(refined), [&](int r) {
                std::vector<double> y = rank[std::size_t(r)] < starts.size() ? starts[rank[std::size_t(r)]] : from;
                nelder_mead(chi2, y, knobs, all, initial_step, budget);
                fs[std::size_t(r)] = chi2(y);
                ys[std::size_t(r)] = std::move(y);
            });
            for (std::size_t r = 0; r < refined; ++r)
                if (fs[r] < best_f) best_f = fs[r], x = ys[r];
            best = model_of(m0, knobs, x);
            albedo = P.evaluate({&best, 1}, albedo, mask, mask)[0].albedo;
            continue;
        }
        nelder_mead(chi2, x, knobs, all, initial_step, budget);
        best = model_of(m0, knobs, x);
        albedo = P.evaluate({&best, 1}, albedo, mask, mask)[0].albedo;
    }
    Score s = P.evaluate({&best, 1}, albedo, mask, mask)[0];
    return {best, s.albedo, s, std::move(seen)};
}

struct HeldOut {
    double rms = 0, rel_rmse = 0;
    std::vector<float> terms;   // every held-out squared residual, folds in order
    std::vector<double> fold_rms;
    std::vector<std::vector<double>> fold_x;
};

// k-fold over steps (step k in fold k mod K): each fold's knobs and albedo are fitted on
// the other steps, from the full fit, and scored on its own. The albedo starts from the
// full fit's, but is profiled on the training steps alone, which a per-cell scale makes
// the training steps' own best.
HeldOut held_out(Problem &P, const FitOut &full, const std::vector<Knob> &knobs, int folds, int budget) {
    HeldOut h;
    double chi2 = 0, rel = 0;
    long n = 0, np = 0;
    std::vector<FitOut> fitted(static_cast<std::size_t>(folds));
    std::vector<Score> scored(static_cast<std::size_t>(folds));
    each(P, folds, [&](int f) {
        std::vector<char> train(std::size_t(P.steps())), test(std::size_t(P.steps()));
        for (int k = 0; k < P.steps(); ++k) {
            test[std::size_t(k)] = char(k % folds == f);
            train[std::size_t(k)] = char(!test[std::size_t(k)]);
        }
        fitted[std::size_t(f)] = fit(P, full.model, full.albedo, knobs, {}, train, budget, 1, 0.01);
        scored[std::size_t(f)] = P.evaluate({&fitted[std::size_t(f)].model, 1}, fitted[std::size_t(f)].albedo, train, test, true)[0];
    });
    for (int f = 0; f < folds; ++f) {
        const FitOut &o = fitted[std::size_t(f)];
        const Score &t = scored[std::size_t(f)];
        h.terms.insert(h.terms.end(), t.terms.begin(), t.terms.end());
        chi2 += t.chi2_terms();
        n += t.n_terms();
        rel += t.rel_sq;
        np += t.n_power;
        h.fold_rms.push_back(t.rms());
        std::vector<double> x;
        for (const auto &k : knobs) x.push_back(k.get(o.model));
        h.fold_x.push_back(x);
    }
    h.rms = n > 0 ? std::sqrt(chi2 / double(n)) : 0;
    h.rel_rmse = np > 0 ? std::sqrt(rel / double(np)) : 0;
    return h;
}

Stage make_stage(const std::string &effect, const FitOut &f, const HeldOut &h, std::size_t first_param,
                 Clock::time_point t0) {
    Stage s;
    s.effect = effect;
    s.model = f.model;
    s.albedo = f.albedo;
    s.in_sample = f.score;
    s.heldout_rms = h.rms;
    s.heldout_rel_rmse = h.rel_rmse;
    s.fold_rms = h.fold_rms;
    s.heldout_terms = h.terms;
    for (const auto &x : h.fold_x) s.fold_params.emplace_back(x.begin() + std::ptrdiff_t(first_param), x.end());
    s.seconds = since(t0);
    return s;
}

// The paired test of two models' held-out squared residuals d_i = before_i - after_i
// (the same terms in the same order): mean(d) / (sd(d) / sqrt(n / 4)), n counting each
// return once (kTermsPerIndependentValue). Positive: the second model predicts better.
double paired_z(const std::vector<float> &before, const std::vector<float> &after) {
    if (before.size() != after.size() || before.size() < 2) throw Error(ErrorKind::internal, "diagnosis: held-out terms differ");
    double m = 0, m2 = 0;
    for (std::size_t i = 0; i < before.size(); ++i) {
        double d = double(before[i]) - double(after[i]);
        m += d;
        m2 += d * d;
    }
    const double n = double(before.size());
    m /= n;
    double sd = std::sqrt(std::max(0.0, m2 / n - m * m) * n / (n - 1));
    if (sd == 0) return m > 0 ? 1e9 : 0.0;
    return m / (sd / std::sqrt(n / kTermsPerIndependentValue));
}

// The profile interval of knob i from a geometric search's points: half the span of the
// values whose profile chi^2 lies within 4 phi of the best (-2 ln L = chi^2 / (4 phi), so a
// rise of 1 in -2 ln L, one standard error), and at least half the search's finest
// spacing. Over a staircase chi^2 the curvature reads a stair's edge as sharp, and the
// folds' refits land on the same grid point; this interval spans the flat instead.
double profile_halfwidth(const std::vector<std::pair<std::vector<double>, double>> &seen, std::size_t i, double phi, double finest) {
    double best = std::numeric_limits<double>::infinity();
    for (const auto &[x, f] : seen) best = std::min(best, f);
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const auto &[x, f] : seen)
        if (f <= best + 4 * phi) lo = std::min(lo, x[i]), hi = std::max(hi, x[i]);
    return hi >= lo ? std::max(0.5 * (hi - lo), 0.5 * finest) : 0.5 * finest;
}

// Standard errors from the curvature of the chi^2 at the fit: chi^2 ~ min + d^T H d / 2
// and -2 ln L = chi^2 / (4 phi) (each return counted once, phi the overdispersion), so
// cov = 8 phi H^-1. H by central differences of 1% of each knob's range, all points one
// batch; the albedo is profiled at every point (a profile likelihood over it).
std::vector<double> curvature_se(Problem &P, const FitOut &f, const std::vector<Knob> &knobs, double phi) {
    const std::size_t n = knobs.size();
    std::vector<double> x(n), h(n);
    for (std::size_t i = 0; i < n; ++i) {
        x[i] = knobs[i].get(f.model);
        h[i] = 0.01 * (knobs[i].hi - knobs[i].lo);
        x[i] = std::clamp(x[i], knobs[i].lo + h[i], knobs[i].hi - h[i]);
    }
    std::vector<Model> pts;
    auto add = [&](std::size_t i, double si, std::size_t j, double sj) {
        std::vector<double> y = x;
        y[i] += si * h[i];
        y[j] += sj * h[j];
        pts.push_back(model_of(f.model, knobs, y));
    };
    pts.push_back(model_of(f.model, knobs, x));
    for (std::size_t i = 0; i < n; ++i) {
        add(i, 1, i, 0);
        add(i, -1, i, 0);
    }
    for (std::size_t i = 0; i < n; ++i)
        for (std::size_t j = i + 1; j < n; ++j) {
            add(i, 1, j, 1);
            add(i, 1, j, -1);
            add(i, -1, j, 1);
            add(i, -1, j, -1);
        }
    auto sc = P.evaluate(pts, f.albedo);
    auto c = [&](std::size_t q) { return sc[q].chi2(); };
    cv::Mat H = cv::Mat::zeros(int(n), int(n), CV_64F);
    std::size_t q = 1 + 2 * n;
    for (std::size_t i = 0; i < n; ++i) H.at<double>(int(i), int(i)) = (c(1 + 2 * i) - 2 * c(0) + c(2 + 2 * i)) / (h[i] * h[i]);
    for (std::size_t i = 0; i < n; ++i)
        for (std::size_t j = i + 1; j < n; ++j, q += 4) {
            double v = (c(q) - c(q + 1) - c(q + 2) + c(q + 3)) / (4 * h[i] * h[j]);
            H.at<double>(int(i), int(j)) = H.at<double>(int(j), int(i)) = v;
        }
    std::vector<double> se(n, kNoValue);
    cv::Mat cov;
    bool ok = cv::invert(H, cov, cv::DECOMP_CHOLESKY) != 0;
    for (std::size_t i = 0; i < n; ++i) {
        double v = ok ? cov.at<double>(int(i), int(i)) : (H.at<double>(int(i), int(i)) > 0 ? 1 / H.at<double>(int(i), int(i)) : -1);
        if (v > 0) se[i] = std::sqrt(8 * phi * v);
    }
    return se;
}

// Jackknife standard error over folds: sqrt((K - 1) / K sum (x_f - mean)^2).
double jackknife(const std::vector<std::vector<double>> &fx, std::size_t i) {
    const double K = double(fx.size());
    if (K < 2) return kNoValue;
    double mean = 0;
    for (const auto &x : fx) mean += x[i];
    mean /= K;
    double ss = 0;
    for (const auto &x : fx) ss += (x[i] - mean) * (x[i] - mean);
    return std::sqrt((K - 1) / K * ss);
}

// The effects whose one geometric parameter is fitted under the free angular shape
// (Problem::free_shape_folds) rather than under the base family: a turntable offset and a
// holder tilt move every step along the curve, which is also what a family's misfit of a
// real shape asks for, so under a family their fit lands wherever the misfit is smallest
// (a MERL alumina oxide with a hidden -1.5 deg offset: +0.45 deg).
bool shape_searched(const Effect &e) { return e.name == "angle_offset" || e.name == "holder_tilt"; }

// The free shape's search for an offset or a tilt: a grid of this spacing over the
// parameter's range, then two finer grids of a quarter of the spacing each, +-3 points
// around the best.
constexpr double kShapeCoarseDeg = 0.5;

// A threshold's search under the free shape: about the base family's value, every 30 digits
// of the paper's law (eq. 1: 13 % in power) out to 240, then two finer grids of a quarter of
// the spacing each, +-3 points around the best.
constexpr double kThresholdStepDigits = 30, kThresholdReachDigits = 240;

// One parameter searched under the free shape (shape_search): how a value enters the model,
// the value at which the effect is absent (the held-out gain's reference), the first grid,
// the finer grids' spacings, the parameter's range and the uncertainty's floor.
struct ShapeGrid {
    std::string parameter;
    std::function<void(Model &, double)> set;
    double null_value = 0;
    std::vector<double> coarse;
    std::vector<double> finer;
    double lo = 0, hi = 0, floor = 0;
};

ShapeGrid geometry_grid(const Effect &e) {
    const Parameter &par = e.parameters[0];
    ShapeGrid g{par.name, [&e](Model &m, double v) { e.set(m, std::vector<double>{v}); }, 0.0, {}, {kShapeCoarseDeg / 4, kShapeCoarseDeg / 16},
                par.lo, par.hi, kShapeCoarseDeg / 32};
    for (double v = par.lo; v <= par.hi + 1e-9; v += kShapeCoarseDeg) g.coarse.push_back(v);
    return g;
}

// Nested k-fold: per value, the free shape and the albedo are fitted on each fold's training
// steps (free_shape_folds); each fold then takes the value its training steps score best and
// is scored on its own steps at that value, against the same at the null value. So the
// held-out gain includes the choice of the value, as a fold's refit includes its knobs.
// The uncertainty is the larger of the folds' jackknife and the profile's: half the span of
// the values whose chi^2 over all steps lies within 4 phi of the best (one unit of -2 ln L,
// Score::chi2), the training sums standing for it (each step counted K - 1 times).
ShapeSearch shape_search(Problem &P, const ShapeGrid &grid, const Model &cur, const std::vector<float> &albedo, int K) {
    const auto t0 = Clock::now();
    struct Point {
        double v;
        std::vector<Problem::ShapeFold> folds;
        double train_chi2 = 0, train_n = 0;
    };
    std::vector<Point> pts;
    // The values not yet searched, each searched on its own (in parallel where the engine
    // allows it: every value of a geometry is a geometry of its own, and its folds' free
    // shapes a string of small simulations), kept in the order given.
    auto at = [&](const std::vector<double> &values, bool clamp) {
        std::vector<double> todo;
        for (double v : values) {
            if (clamp) v = std::clamp(v, grid.lo, grid.hi);
            auto near = [v](double w) { return std::abs(w - v) < 1e-9; };
            if (std::none_of(pts.begin(), pts.end(), [&](const Point &p) { return near(p.v); }) && std::none_of(todo.begin(), todo.end(), near))
                todo.push_back(v);
        }
        std::vector<Point> got(todo.size());
        each(P, int(todo.size()), [&](int i) {
            Model m = cur;
            grid.set(m, todo[std::size_t(i)]);
            Point p{todo[std::size_t(i)], P.free_shape_folds(m, albedo, K)};
            for (const auto &f : p.folds) p.train_chi2 += f.train.chi2(), p.train_n += f.train.n();
            got[std::size_t(i)] = std::move(p);
        });
        for (auto &p : got) pts.push_back(std::move(p));
    };
    auto best_all = [&]() {
        return std::min_element(pts.begin(), pts.end(), [](const Point &a, const Point &b) { return a.train_chi2 < b.train_chi2; })->v;
    };
    // The null value first (it may lie outside the range: no threshold at all).
    at({grid.null_value}, false);
    at(grid.coarse, true);
    for (double step : grid.finer) {
        const double b = best_all();
        std::vector<double> around;
        for (int i = -3; i <= 3; ++i)
            if (i != 0) around.push_back(b + i * step);
        at(around, true);
    }
    ShapeSearch out;
    out.parameter = grid.parameter;
    out.points = int(pts.size());
    out.value = best_all();
    std::vector<float> before, after;
    double c0 = 0, c1 = 0, l0 = 0, l1 = 0;
    long n0 = 0, n1 = 0;
    for (int f = 0; f < K; ++f) {
        const Point *b = &pts[0];
        for (const auto &p : pts)
            if (p.folds[std::size_t(f)].train.chi2() < b->folds[std::size_t(f)].train.chi2()) b = &p;
        out.fold_values.push_back(b->v);
        const Score &s0 = pts[0].folds[std::size_t(f)].test, &s1 = b->folds[std::size_t(f)].test;
        before.insert(before.end(), s0.terms.begin(), s0.terms.end());
        after.insert(after.end(), s1.terms.begin(), s1.terms.end());
        c0 += s0.chi2_terms(), n0 += s0.n_terms();
        c1 += s1.chi2_terms(), n1 += s1.n_terms();
        l0 += s0.chi2(), l1 += s1.chi2();
        out.range_chi2_before += s0.chi2_range, out.range_chi2_after += s1.chi2_range;
    }
    out.rms_before = n0 > 0 ? std::sqrt(c0 / double(n0)) : 0;
    out.rms_after = n1 > 0 ? std::sqrt(c1 / double(n1)) : 0;
    out.gain = out.rms_before > 0 ? 1 - out.rms_after / out.rms_before : 0;
    out.gain_likelihood = l0 > 0 ? 1 - std::sqrt(l1 / l0) : 0;
    out.z = paired_z(before, after);
    const Point &b = *std::min_element(pts.begin(), pts.end(), [](const Point &x, const Point &y) { return x.train_chi2 < y.train_chi2; });
    const double phi = std::max(1.0, b.train_n > 0 ? b.train_chi2 / b.train_n : 1.0);
    double lo = b.v, hi = b.v;
    for (const auto &p : pts)
        if ((p.train_chi2 - b.train_chi2) / double(K - 1) <= 4 * phi) lo = std::min(lo, p.v), hi = std::max(hi, p.v);
    std::vector<std::vector<double>> fx;
    for (double v : out.fold_values) fx.push_back({v});
    out.uncertainty = std::max({(hi - lo) / 2, grid.floor, jackknife(fx, 0)});
    out.seconds = since(t0);
    return out;
}

// One trial of a stage: a candidate fitted beside the current model, with its held-out score.
struct Trial {
    const Effect *e;
    FitOut fit;
    HeldOut held;
    double gain, in_gain, dbic, z, seconds;
    std::optional<ShapeSearch> shape;   // fitted under the free shape (shape_searched)
};

// The candidates a diagnosis tries in its stages, and those it tests on the returns after
// the selection (returns_effects: no expected grid of a per-cell albedo can show them).
// A scan whose every window reads the same, within a digit (a sensor clipped at every
// angle), says only that the sample is brighter than the ceiling everywhere. A model bright
// enough to be clipped wherever the data are fits it exactly, whatever else it carries (a
// lobe, an offset, a tilt or a sub-cell feature beside the ceiling). Only the sensor's
// candidates (the ceiling, the threshold) are tried there, and nothing is searched in the
// returns.
std::pair<std::vector<const Effect *>, std::vector<const ReturnsEffect *>> candidate_set(const Problem &P, const Options &o) {
    std::vector<const Effect *> staged;
    std::vector<const ReturnsEffect *> in_returns;
    const bool clipped = P.evidence().max_digits - P.evidence().min_digits < 1.0;
    auto add = [&](const Effect &e) {
        if (!clipped || sensor_effect(e)) staged.push_back(&e);
    };
    if (o.candidates.empty()) {
        for (const auto &e : effects()) add(e);
        for (const auto &e : returns_effects())
            if (!clipped) in_returns.push_back(&e);
    } else {
        for (const auto &n : o.candidates)
            if (const ReturnsEffect *r = find_returns_effect(n)) {
                if (!clipped) in_returns.push_back(r);
            } else {
                add(find_effect(n));
            }
    }
    return {staged, in_returns};
}

// The selection, stage by stage: the state one diagnosis carries from the baseline to its
// report, and one member function per stage.
class Selection {
public:
    Selection(Problem &problem, const Options &options, const Progress &report_progress)
        : P(problem), o(options), progress(report_progress), K(options.folds) {}
    Diagnosis run();

private:
    void say(const std::string &s, double x) const { if (progress) progress(s, x); }
    void measure_beam();
    void baseline();
    void beam_finding();
    bool plateau_measured() const;
    // The staged candidate of this name, or candidates.end().
    std::vector<const Effect *>::const_iterator candidate(const char *name) const {
        return std::find_if(candidates.begin(), candidates.end(), [name](const Effect *e) { return e->name == name; });
    }
    void ceiling_finding();
    bool stage(int n);   // false when no candidate passes
    Trial try_searched(const Effect &e, const Stage &cur, const std::vector<Knob> &knobs);
    Trial try_fitted(const Effect &e, const Stage &cur, const std::vector<Knob> &knobs, int n);
    ShapeSearch threshold_under_shape(const Trial &family);
    std::vector<const Trial *> ranked(const std::vector<Trial> &trials) const;
    std::vector<double> uncertainty(const Trial &t, const Stage &cur);
    const Trial *pick(const std::vector<const Trial *> &ranked, const Stage &cur, int n, std::vector<double> &pick_uncertainty,
                      std::map<const Trial *, FreeShapeTest> &shape_tests);
    void record(const std::vector<Trial> &trials, const Trial *pick, const Stage &cur, int n,
                const std::map<const Trial *, FreeShapeTest> &shape_tests);
    bool revises_instead(const Trial &pick, const Stage &cur, int n, Clock::time_point ts);
    Finding finding(const Trial &pick, const Stage &cur, const std::vector<double> &u,
                    const std::map<const Trial *, FreeShapeTest> &shape_tests) const;
    void refit_family_under_geometry(const Trial &pick, int n);
    void in_returns();
    void unexplained_structure();
    void summary();

    // The significance rule (docs/method.md): held-out z, held-out gain, quasi-BIC, and a
    // held-out gain that the in-sample gain accounts for.
    bool significant(double z, double gain, double dbic, double in_gain) const {
        return z > o.min_z && gain >= o.min_gain && dbic < -o.min_bic_drop && gain <= o.max_gain_ratio * in_gain;
    }
    // An offset or a tilt searched under the free shape (its interval is checked after).
    // Its gain in the likelihood's weights must reach min_shape_gain (and --min-gain); and
    // either its paired z under the free shape exceeds min_z and it either pays for itself in
    // the base family's model at its value (the quasi-BIC falls by more than min_bic_drop,
    // as for every candidate, and it gains shape_gain_with_family under the free shape) or
    // gains shape_gain_without_family under the free shape, or
    // its free-shape gain alone reaches shape_gain_alone. `dbic`: the family's. A real shape
    // lies in no family, and where the family's misfit took up part of a true offset at 0,
    // the family fits worse at the true value (a MERL green metallic paint: a hidden
    // +0.69 deg found at 0.72 +- 0.12, z 10.5 and 1.7 % of the likelihood under the free
    // shape, the family's held-out RMS 4 % worse there).
    // And the returns' ranges, which see the plate's pose directly, must not fit the held-out
    // steps worse at its value than at 0: under the free shape the power and the missing
    // fractions of a glossy shape beside a threshold can favour a pose the ranges refute (a
    // MERL chrome's null scan: a 6.2 deg tilt gaining 28 % under the free shape, its range
    // chi^2 2239 -> 5400; a hidden 2.2 deg tilt: 19851 -> 15876).
    bool shape_passes(const ShapeSearch &s, double dbic) const {
        return !(s.range_chi2_after > s.range_chi2_before) && s.gain_likelihood >= std::max(o.min_shape_gain, o.min_gain) &&
               ((s.z > o.min_z && ((dbic < -o.min_bic_drop && s.gain_likelihood >= o.shape_gain_with_family) ||
                                   s.gain_likelihood >= o.shape_gain_without_family)) ||
                s.gain >= o.shape_gain_alone);
    }

    Problem &P;
    const Options &o;
    const Progress &progress;
    const int K;
    const Clock::time_point t_start = Clock::now();
    std::vector<const Effect *> candidates;
    std::vector<const ReturnsEffect *> returns_candidates;
    std::vector<std::string> held;   // findings held out of the later stages' knobs
    KnifeEdge edge;
    bool want_beam = false;
    std::vector<FitOut> per_family;  // the baseline's fit of every family
    std::vector<const FitOut *> close;
    Diagnosis out;
    HeldOut h0;
    // Candidates ruled out for the rest of the selection, and why; those ruled out by their
    // 95 % intervals, tried again after the next sensor or geometry finding (stage()).
    std::map<std::string, std::string> excluded;
    std::set<std::string> retry;
    void rule_out_by_interval(const std::string &name, const std::string &why) {
        excluded[name] = why;
        retry.insert(name);
    }
    // Free-shape searches of a pose by what they see of the model (its ceiling and geometry,
    // try_searched): a stage that changed neither (a lobe, a threshold) leaves them as they were.
    std::map<std::tuple<std::string, double, double, double, double>, ShapeSearch> searched;
};

Diagnosis Selection::run() {
    std::tie(candidates, returns_candidates) = candidate_set(P, o);
    measure_beam();
    baseline();
    if (edge.wider()) beam_finding();
    if (plateau_measured()) ceiling_finding();
    for (int n = 1; n <= int(candidates.size()); ++n)
        if (!stage(n)) break;
    in_returns();
    unexplained_structure();
    summary();
    say("done", 1);
    return std::move(out);
}

// The beam's width, measured on the plate's edges where the scan reaches them, and only
// there: it is never fitted to the grids. A wider beam there mixes neighbouring cells, as
// texture at the grid's spacing does (docs/limits.md), and as a family's misfit of a real shape
// along the grazing steps does: on the measured shapes' rate studies (grid 8, docs/method.md)
// the grids' beam was named on 4 scans with no wider beam, each where a raised threshold took
// the edges' returns, and found none of the 53 hidden ones (the edges measured 49, the grids
// missed the other 4); on the bench's threshold scan (grid 16) it named 4.6 mrad for synth's 1.
void Selection::measure_beam() {
    const auto beam = candidate(kBeamDivergence);
    want_beam = beam != candidates.end();
    if (!want_beam) return;
    candidates.erase(beam);
    say("beam width at the plate's edges", 0);
    const auto t0 = Clock::now();
    edge = measure_knife_edge(P.experiment(), P.returns(), {});
    out.timing.push_back({"beam width at the edges", since(t0)});
}

// Baseline: every family, roughness by a coarse batch then Nelder-Mead, albedo profiled.
void Selection::baseline() {
    const auto t0 = Clock::now();
    say("baseline", 0);
    std::vector<std::uint32_t> families = o.families;
    if (families.empty())
        for (const auto &f : bsdf_families()) families.push_back(f.id);
    const Model base = datasheet_model(P);
    const std::vector<Knob> rough = {roughness_knob()};
    std::vector<std::vector<double>> rough_starts;
    for (int i = 0; i <= 10; ++i) rough_starts.push_back({0.1 * i});
    std::vector<FitOut> fitted(families.size());
    each(P, int(families.size()), [&](int i) {
        Model m = base;
        m.family = families[std::size_t(i)];
        fitted[std::size_t(i)] = fit(P, m, std::vector<float>(std::size_t(P.cells()), 0.5f), rough, rough_starts, {}, 30, 2);
    });
    per_family.reserve(families.size());
    std::size_t best = 0;
    for (std::size_t i = 0; i < families.size(); ++i) {
        FitOut &f = fitted[i];
        out.families_tried.push_back({families[i], f.model.roughness, f.score.rms()});
        if (per_family.empty() || f.score.chi2() < per_family[best].score.chi2()) best = per_family.size();
        per_family.push_back(std::move(f));
    }
    // Families the baseline cannot tell apart (quasi-BIC within min_bic_drop of the best)
    // stay in the race: an effect missing from the model can favour the wrong one of two
    // close shapes (the two Oren-Nayar generations), and each candidate is fitted with each
    // of them.
    const FitOut &b = per_family[best];
    const double phi = std::max(1.0, b.score.chi2() / double(b.score.n()));
    for (const auto &f : per_family)
        if ((f.score.chi2() - b.score.chi2()) / (kTermsPerIndependentValue * phi) < o.min_bic_drop) close.push_back(&f);
    h0 = held_out(P, b, rough, K, 16);
    out.stages.push_back(make_stage("", b, h0, 1, t0));
    out.timing.push_back({"baseline", out.stages.back().seconds});
}

// The measured beam enters the model before the selection, held there; the base is
// refitted under it. Its gain is the edge's: the grids' own is reported beside it.
void Selection::beam_finding() {
    say("beam width: " + std::to_string(edge.divergence_mrad) + " mrad", 0);
    const auto tb = Clock::now();
    const std::vector<Knob> rough = {roughness_knob()};
    const Stage &base = out.stages.back();
    Model m = base.model;
    m.divergence_mrad = edge.divergence_mrad;
    FitOut f = fit(P, m, base.albedo, rough, {{m.roughness}}, {}, 30, 1);
    HeldOut h = held_out(P, f, rough, K, 16);
    out.stages.push_back(make_stage(kBeamDivergence, f, h, 1, tb));
    held.push_back(kBeamDivergence);
    const Effect &e = find_effect(kBeamDivergence);
    // The interval as a standard error: its larger side over 1.96, since a percentile interval
    // need not be centred on the fit (an RGL golden yellow paint, 2.58 mrad hidden: 2.18 mrad,
    // interval 2.18-2.59), and at least half the fit's grid step (an eighth of an octave).
    const double se = std::max(std::max(edge.hi_mrad - edge.divergence_mrad, edge.divergence_mrad - edge.lo_mrad) / 1.96,
                               edge.divergence_mrad * (std::exp2(1.0 / 8) - 1) / 2);
    Finding fnd;
    fnd.effect = e.name;
    fnd.meaning = e.meaning;
    fnd.parameters = {{"divergence_mrad", edge.divergence_mrad}};
    fnd.uncertainty = {{"divergence_mrad", se}};
    fnd.heldout_rmse_before = edge.heldout_rmse_datasheet;
    fnd.heldout_rmse_after = edge.heldout_rmse_measured;
    fnd.gain = edge.gain;
    fnd.edge = edge;
    fnd.grid_heldout_rmse_before = h0.rms;
    fnd.grid_heldout_rmse_after = h.rms;
    out.findings.push_back(std::move(fnd));
    out.timing.push_back({kBeamDivergence, out.stages.back().seconds});
}

// Whether the ceiling is a candidate and the readings' plateau measures it (kDecisivePlateau).
bool Selection::plateau_measured() const {
    const Evidence &ev = P.evidence();
    return candidate(kSaturation) != candidates.end() && ev.max_return_digits < ev.datasheet_max_digits - ev.half_reading && ev.max_return_count >= kDecisivePlateau &&
           double(ev.max_return_count) >= kPlateauRatio * std::max(ev.below_top_count, 1.0);
}

// The ceiling at the plateau's reading, named and held (its value is read, not fitted); the
// grids' ceiling candidate is not tried. Its uncertainty is half a reading. The base is
// chosen again under it, every family of the baseline from its own roughness and albedo: a
// clipped scan can make a rough glossy base stand in for a diffuse body, as in a stage's
// trial of a sensor effect (try_fitted).
void Selection::ceiling_finding() {
    const Evidence &ev = P.evidence();
    say("ceiling at the readings' plateau", 0);
    const auto tc = Clock::now();
    const std::vector<Knob> rough = {roughness_knob()};
    const Stage before = out.stages.back();
    FitOut f;
    bool fitted = false;
    for (const FitOut &pf : per_family) {
        Model m = before.model;
        m.family = pf.model.family;
        m.roughness = pf.model.roughness;
        m.ceiling_digits = ev.max_return_digits;
        FitOut g = fit(P, m, pf.albedo, rough, {{m.roughness}}, {}, 30, 2);
        if (!fitted || g.score.chi2() < f.score.chi2()) f = std::move(g), fitted = true;
    }
    HeldOut h = held_out(P, f, rough, K, 16);
    out.stages.push_back(make_stage(kSaturation, f, h, 1, tc));
    held.push_back(kSaturation);
    candidates.erase(candidate(kSaturation));
    const Effect &e = find_effect(kSaturation);
    Finding fnd;
    fnd.effect = e.name;
    fnd.meaning = e.meaning;
    fnd.parameters = {{"ceiling_digits", ev.max_return_digits}};
    fnd.uncertainty = {{"ceiling_digits", ev.half_reading}};
    fnd.heldout_rmse_before = before.heldout_rms;
    fnd.heldout_rmse_after = h.rms;
    fnd.gain = before.heldout_rms > 0 ? 1 - h.rms / before.heldout_rms : 0;
    fnd.readings = readings_of(P.reading_sensor(), e, out.stages.back().model);
    fnd.plateau = std::make_pair(ev.max_return_count, ev.below_top_count);
    out.findings.push_back(std::move(fnd));
    out.timing.push_back({kSaturation, out.stages.back().seconds});
}

// Stage n: every candidate not yet in the model is tried beside it; the significant one
// with the largest gain that also passes the free shape's test (where it applies) is named.
bool Selection::stage(int n) {
    const Stage cur = out.stages.back();
    const auto ts = Clock::now();
    std::vector<Trial> trials;
    int done = 0;
    for (const Effect *e : candidates) {
        ++done;
        if (e->active(cur.model) || excluded.count(e->name)) continue;
        say("stage " + std::to_string(n) + ": " + e->name, double(done) / double(candidates.size()));
        // The candidate's parameters, the earlier findings' (refitted with it: an effect
        // found first may have absorbed part of this one) and the base roughness.
        const std::vector<Knob> knobs = stage_knobs(e, cur.model, P.evidence(), held);
        // A candidate whose range the data has closed (a ceiling at the datasheet's
        // max_digits) cannot change the model.
        if (std::any_of(knobs.begin(), knobs.begin() + std::ptrdiff_t(e->parameters.size()),
                        [](const Knob &k) { return !(k.hi > k.lo); }))
            continue;
        trials.push_back(shape_searched(*e) ? try_searched(*e, cur, knobs) : try_fitted(*e, cur, knobs, n));
    }
    std::vector<double> u;
    std::map<const Trial *, FreeShapeTest> shape_tests;
    const Trial *p = pick(ranked(trials), cur, n, u, shape_tests);
    record(trials, p, cur, n, shape_tests);
    std::optional<ShapeSearch> threshold_search;
    if (p && p->e->name == "detection_threshold") {
        say("stage " + std::to_string(n) + ": detection_threshold under a free angular shape", 1.0);
        threshold_search = threshold_under_shape(*p);
        const double dt = p->fit.model.threshold_digits - threshold_search->value;
        u[0] = std::sqrt(u[0] * u[0] + dt * dt / 2);
        for (auto &c : out.candidates)
            if (c.stage == n && c.kept) c.free_shape = FreeShape{std::nullopt, *threshold_search, true};
    }
    out.timing.push_back({"stage " + std::to_string(n), since(ts)});
    if (!p) return false;
    if (revises_instead(*p, cur, n, ts)) return true;
    out.stages.push_back(make_stage(p->e->name, p->fit, p->held, 0, ts));
    out.findings.push_back(finding(*p, cur, u, shape_tests));
    if (threshold_search) out.findings.back().free_shape = FreeShape{std::nullopt, *threshold_search, true};
    // A sensor or geometry finding changes what the candidates ruled out by their intervals
    // were fitted beside: each is tried again (a tungsten carbide's raised threshold, fitted at
    // 0 +- 87 digits beside its unmodelled -2 deg offset, lies at 1615 +- 139 beside the
    // offset; synth's 1656). One the free shape explained stays out.
    if (sensor_effect(*p->e) || p->e->geometric) {
        for (const auto &name : retry) excluded.erase(name);
        retry.clear();
    }
    if (p->e->geometric) refit_family_under_geometry(*p, n);
    return true;
}

// An offset or a tilt: its value from the free shape; the base family's model then refitted
// at that value (the other sensor and material knobs and the roughness; earlier geometry
// held), for the stages after it. The search sees only the model's ceiling and geometry: a
// pose is searched under a linear receiver's free shape on every step, a detection threshold
// in the model or not. What a threshold does to the grids (lost returns, the survivors' bias
// near the vanishing angle) no pose explains, and with the threshold in the free shape a
// glossy sample's fit there, where the survivors' mean hardly constrains s, moved a pose's
// score by more than the pose's own signature (an RGL golden yellow paint's hidden -1.11 deg
// tilt, -1.09 +- 0.03 before synth's threshold was named, came out at 0.5 +- 1.5 and -0.66 +-
// 0.69 after it and was missed; a tungsten carbide's -2.01 deg offset at -1.31 +- 0.54). On
// the measured shapes' rate studies (grid 8) the linear receiver's search at the first stage,
// before any threshold was named, passed none of the 486 poses that a scan did not hide and
// 147 of the 154 hidden ones (docs/method.md).
Trial Selection::try_searched(const Effect &e, const Stage &cur, const std::vector<Knob> &knobs) {
    const auto tc = Clock::now();
    const auto key = std::make_tuple(e.name, cur.model.ceiling_digits, cur.model.offset_deg, cur.model.tilt_deg, cur.model.divergence_mrad);
    auto seen = searched.find(key);
    if (seen == searched.end()) {
        seen = searched.emplace(key, shape_search(P, geometry_grid(e), cur.model.without_threshold(), cur.albedo, K)).first;
    }
    ShapeSearch ss = seen->second;
    Model start = cur.model;
    e.set(start, std::vector<double>{ss.value});
    std::vector<Knob> rest;
    for (std::size_t i = e.parameters.size(); i < knobs.size(); ++i)
        if (!knobs[i].geometric) rest.push_back(knobs[i]);
    FitOut g = fit(P, start, cur.albedo, rest, {}, {}, 30 + 15 * int(rest.size()), 1);
    HeldOut h = held_out(P, g, rest, K, 6 + 4 * int(rest.size()));
    const double n = double(g.score.n()) / kTermsPerIndependentValue;
    const double phi = std::max(1.0, cur.in_sample.chi2() / double(cur.in_sample.n()));
    const double dbic = (g.score.chi2() - cur.in_sample.chi2()) / (kTermsPerIndependentValue * phi) + double(e.parameters.size()) * std::log(n);
    // Its gain, like every trial's, is the base family's held-out gain at that value (what
    // the finding's held-out RMS before and after show); its z and its rule are the free
    // shape's.
    const double gain = 1 - h.rms / cur.heldout_rms, z = ss.z, in_gain = 1 - g.score.rms() / cur.in_sample.rms();
    return {&e, std::move(g), std::move(h), gain, in_gain, dbic, z, since(tc), std::move(ss)};
}

// A threshold, once picked, searched again under the free shape (shape_search, the noise
// held at the family's). The family's threshold is where the family's predicted power near it
// meets the data, and a real shape in no family puts that power off, and the threshold with
// it (a MERL black phenolic with a hidden 1940-digit threshold: 1764 +- 40 under the family,
// 1931 under the free shape). The free shape's own fit near the vanishing angle is no better
// in general (a MERL specular yellow phenolic, 1960 hidden: 1897 under the family, 1865
// under the free shape), so neither value is preferred: the finding keeps the family's, in
// whose model its gain was measured, and the two models' difference dT enters its
// uncertainty as a model-form error of dT / sqrt 2 in each.
ShapeSearch Selection::threshold_under_shape(const Trial &family) {
    const Effect &e = *family.e;
    const double unit = P.evidence().paper_digit();   // a digit of the paper's law, in this law's
    const auto [lo, hi] = e.range(P.evidence(), e.parameters[0]);
    const double t = family.fit.model.threshold_digits;
    ShapeGrid grid{e.parameters[0].name, [](Model &m, double v) { m.threshold_digits = v; }, -1e30, {},
                   {kThresholdStepDigits * unit / 4, kThresholdStepDigits * unit / 16}, lo, hi, kThresholdStepDigits * unit / 32};
    for (double d = -kThresholdReachDigits; d <= kThresholdReachDigits + 1e-9; d += kThresholdStepDigits) grid.coarse.push_back(t + d * unit);
    return shape_search(P, grid, family.fit.model, family.fit.albedo, K);
}

// Every other candidate: fitted under the base family, from its own starts.
Trial Selection::try_fitted(const Effect &e, const Stage &cur, const std::vector<Knob> &knobs, int n) {
    const auto tc = Clock::now();
    std::vector<std::vector<double>> starts;
    for (auto s : e.starts(P.evidence(), cur.model)) {
        for (std::size_t i = s.size(); i < knobs.size(); ++i) s.push_back(knobs[i].get(cur.model));
        starts.push_back(s);
    }
    const int dim = int(knobs.size());
    FitOut f;
    bool fitted = false;
    // An effect of the sensor or the material changes which base is right (a clipped or a
    // glossy scan made a rough glossy base stand in for a diffuse body): the diffuse
    // families are tried with it too. Geometry, whose every value costs a layout, keeps the
    // current family and the close ones.
    const FitOut current{cur.model, cur.albedo, cur.in_sample};
    std::vector<const FitOut *> bases = {&current};
    // Once a stage has settled the family, only a lobe reopens it.
    const bool reopen = n == 1 || e.name == "specular_lobe";
    for (const auto &pf : per_family) {
        if (!reopen) break;
        const bool diffuse = pf.model.family == kernel::FM_DIFFUSE_CLASSIC || pf.model.family == kernel::FM_DIFFUSE_FUJII;
        if (pf.model.family != cur.model.family && (std::count(close.begin(), close.end(), &pf) || (!e.geometric && diffuse)))
            bases.push_back(&pf);
    }
    std::vector<FitOut> per_base(bases.size());
    each(P, int(bases.size()), [&](int b) {
        // The current model, and each other family from its own baseline roughness and albedo.
        Model start = cur.model;
        const FitOut &from = *bases[std::size_t(b)];
        start.family = from.model.family;
        start.roughness = from.model.roughness;
        std::vector<std::vector<double>> st = starts;
        for (auto &x : st) x.back() = start.roughness;
        per_base[std::size_t(b)] = fit(P, start, from.albedo, knobs, st, {}, 30 + 15 * dim, n == 1 ? 2 : 1);
    });
    for (FitOut &g : per_base)
        if (!fitted || g.score.chi2() < f.score.chi2()) f = std::move(g), fitted = true;
    HeldOut h = held_out(P, f, knobs, K, 6 + 4 * dim);
    const double gain = 1 - h.rms / cur.heldout_rms;
    const double z = paired_z(cur.heldout_terms, h.terms);
    const double m = double(f.score.n()) / kTermsPerIndependentValue;
    const double phi = std::max(1.0, cur.in_sample.chi2() / double(cur.in_sample.n()));
    const double dbic = (f.score.chi2() - cur.in_sample.chi2()) / (kTermsPerIndependentValue * phi) + double(e.parameters.size()) * std::log(m);
    const double in_gain = 1 - f.score.rms() / cur.in_sample.rms();
    return {&e, std::move(f), std::move(h), gain, in_gain, dbic, z, since(tc), std::nullopt};
}

// The significant trials, the largest gain first. A searched offset or tilt ranks by its
// free-shape gain: the family's at its value is what the family cannot follow of it.
std::vector<const Trial *> Selection::ranked(const std::vector<Trial> &trials) const {
    std::vector<const Trial *> r;
    for (const auto &t : trials)
        if (t.shape ? shape_passes(*t.shape, t.dbic) : significant(t.z, t.gain, t.dbic, t.in_gain)) r.push_back(&t);
    auto rank_gain = [](const Trial *t) { return t->shape ? t->shape->gain : t->gain; };
    std::stable_sort(r.begin(), r.end(), [&](const Trial *a, const Trial *b) { return rank_gain(a) > rank_gain(b); });
    return r;
}

// The larger of the curvature's and the folds' (jackknife) standard errors of a trial's
// parameters: the first misses what the folds disagree on, the second what they all share.
// Floored at a thousandth of the range: the folds' fits stop at a tenth of that.
std::vector<double> Selection::uncertainty(const Trial &t, const Stage &cur) {
    const double phi = std::max(1.0, t.fit.score.chi2() / double(t.fit.score.n()));
    const std::vector<Knob> kn = stage_knobs(t.e, cur.model, P.evidence(), held);
    const auto se = curvature_se(P, t.fit, kn, phi);
    // A sensor effect fitted under the base family: also the jackknife over contiguous runs
    // of steps. The interleaved folds each span every angle and agree however the family
    // misfits the shape along the angle; leaving out one run of angles moves the fit as
    // that misfit does (a residual correlated along the steps).
    std::vector<std::vector<double>> runs;
    if (sensor_effect(*t.e)) {
        const int L = P.step_limit();
        runs.resize(std::size_t(K));
        each(P, K, [&](int b) {
            std::vector<char> train(std::size_t(P.steps()), 1);
            for (int k = b * L / K; k < (b + 1) * L / K; ++k) train[std::size_t(k)] = 0;
            const FitOut refit = fit(P, t.fit.model, t.fit.albedo, kn, {}, train, 6 + 4 * int(kn.size()), 1, 0.01);
            for (const auto &k : kn) runs[std::size_t(b)].push_back(k.get(refit.model));
        });
    }
    std::vector<double> u(t.e->parameters.size());
    for (std::size_t i = 0; i < u.size(); ++i) {
        double jk = jackknife(t.held.fold_x, i);
        if (!runs.empty()) jk = std::max(jk, jackknife(runs, i));
        const Parameter &pp = t.e->parameters[i];
        double x = std::isfinite(se[i]) ? std::max(se[i], jk) : jk;
        if (t.e->geometric) x = std::max(x, profile_halfwidth(t.fit.profile, i, phi, (pp.hi - pp.lo) / kGeometryFinest));
        u[i] = std::max(x, 1e-3 * (kn[i].hi - kn[i].lo));
    }
    return u;
}

// The first ranked trial that survives its checks. A sensor or geometric effect is tested
// against a free angular shape (Problem::free_shape_heldout): it is named only where it
// explains what no curve along the angle can. A real surface never lies in one of the
// model's families, and an offset or a ceiling soaks up the difference between its shape and
// the family's; under a free shape there is no difference left to soak up. One the free
// shape explains is not tried again; one, shape-tested or not, whose 95 % interval holds
// its null is not tried again before the next sensor or geometry finding.
const Trial *Selection::pick(const std::vector<const Trial *> &ranked, const Stage &cur, int n, std::vector<double> &pick_uncertainty,
                             std::map<const Trial *, FreeShapeTest> &shape_tests) {
    std::optional<Score> shape_before;
    for (const Trial *t : ranked) {
        if (t->shape) {
            std::vector<double> u = {t->shape->uncertainty};
            if (const auto bad = holds_null(*t->e, {t->shape->value}, u, P.evidence())) {
                rule_out_by_interval(t->e->name, *bad);
                continue;
            }
            pick_uncertainty = std::move(u);
            return t;
        }
        if (!shape_tested(*t->e)) {
            std::vector<double> u = uncertainty(*t, cur);
            if (const auto bad = holds_null(*t->e, t->e->get(t->fit.model), u, P.evidence())) {
                rule_out_by_interval(t->e->name, *bad);
                continue;
            }
            pick_uncertainty = std::move(u);
            return t;
        }
        say("stage " + std::to_string(n) + ": " + t->e->name + " against a free angular shape", 1.0);
        const auto tt = Clock::now();
        if (!shape_before) {
            const Model null = cur.model;
            shape_before = P.free_shape_heldout({&null, 1}, cur.albedo, K);
        }
        const std::vector<Knob> knobs = stage_knobs(t->e, cur.model, P.evidence(), held);
        std::vector<Model> per_fold;
        for (const auto &x : t->held.fold_x) per_fold.push_back(model_of(t->fit.model, knobs, x));
        const Score after = P.free_shape_heldout(per_fold, t->fit.albedo, K);
        const double gain = 1 - after.rms() / shape_before->rms(), z = paired_z(shape_before->terms, after.terms);
        const bool passes = z > o.min_z && gain >= o.min_shape_gain;
        shape_tests[t] = {shape_before->rms(), after.rms(), gain, z, o.min_shape_gain, passes, since(tt)};
        if (!passes) {
            excluded[t->e->name] = "a free angular shape of the sample explains what it gains";
            continue;
        }
        // Its 95 % interval must leave out the value at which the effect is absent.
        std::vector<double> u = uncertainty(*t, cur);
        if (const auto bad = holds_null(*t->e, t->e->get(t->fit.model), u, P.evidence())) {
            rule_out_by_interval(t->e->name, *bad);
            continue;
        }
        pick_uncertainty = std::move(u);
        return t;
    }
    return nullptr;
}

// Every trial of the stage into the diagnosis's candidates, the kept one marked.
void Selection::record(const std::vector<Trial> &trials, const Trial *pick, const Stage &cur, int n,
                       const std::map<const Trial *, FreeShapeTest> &shape_tests) {
    for (const auto &t : trials) {
        CandidateRecord c;
        c.stage = n;
        c.effect = t.e->name;
        auto v = t.e->get(t.fit.model);
        for (std::size_t i = 0; i < v.size(); ++i) c.parameters.push_back({t.e->parameters[i].name, v[i]});
        c.base_roughness = t.fit.model.roughness;
        c.gain = t.gain;
        c.delta_bic = t.dbic;
        c.z = t.z;
        c.seconds = t.seconds;
        c.rmse = t.fit.score.rms();
        c.rmse_before = cur.in_sample.rms();
        c.in_sample_gain = t.in_gain;
        c.heldout_rmse_after = t.held.rms;
        c.fold_rmse = t.held.fold_rms;
        c.kept = &t == pick;
        if (auto it = shape_tests.find(&t); it != shape_tests.end()) c.free_shape = FreeShape{it->second, std::nullopt, it->second.passes};
        if (t.shape) c.free_shape = FreeShape{std::nullopt, *t.shape, shape_passes(*t.shape, t.dbic)};
        if (&t != pick && excluded.count(t.e->name)) c.why_not = excluded.at(t.e->name);
        out.candidates.push_back(std::move(c));
    }
}

// A lobe trial reopens the base family. When its lobe's weight comes out below what a fit
// can tell from zero (the 1e-3-of-range floor of the uncertainties), the gain belongs to the
// refitted base, not to a lobe: the revised base is adopted, reported as a revision, and
// nothing is named.
bool Selection::revises_instead(const Trial &pick, const Stage &cur, int n, Clock::time_point ts) {
    if (pick.e->name != "specular_lobe") return false;
    const Parameter &w = pick.e->parameters[0];
    if (pick.fit.model.lobe_weight > 1e-3 * (w.hi - w.lo)) return false;
    FitOut revised = pick.fit;
    revised.model.lobe_family = kernel::FM_NO_LOBE;
    revised.model.lobe_weight = 0;
    out.stages.push_back(make_stage(kBaseRevision, revised, pick.held, 0, ts));
    Revision rv;
    rv.stage = n;
    rv.from = cur.model;
    rv.to = revised.model;
    rv.heldout_rmse_before = cur.heldout_rms;
    rv.heldout_rmse_after = out.stages.back().heldout_rms;
    rv.gain = pick.gain;
    rv.delta_bic = pick.dbic;
    rv.why = "the specular_lobe trial, which refits the base family, won with a lobe of weight " + std::to_string(pick.fit.model.lobe_weight) +
             ": its gain is the base's, so the base is revised and no lobe is named";
    out.revisions.push_back(std::move(rv));
    return true;
}

// The finding: its values and uncertainties, its held-out RMS before and after, and what
// applies to it (the lobe's BSDF, a sensor's own readings, the free shape's figures, the
// rotation a tilt shares with an offset).
Finding Selection::finding(const Trial &pick, const Stage &cur, const std::vector<double> &u,
                           const std::map<const Trial *, FreeShapeTest> &shape_tests) const {
    const Stage &now = out.stages.back();
    Finding f;
    f.effect = pick.e->name;
    f.meaning = pick.e->meaning;
    auto v = pick.e->get(now.model);
    for (std::size_t i = 0; i < v.size(); ++i) {
        f.parameters.push_back({pick.e->parameters[i].name, v[i]});
        f.uncertainty.push_back({pick.e->parameters[i].name, u[i]});
    }
    f.heldout_rmse_before = cur.heldout_rms;
    f.heldout_rmse_after = now.heldout_rms;
    f.gain = pick.gain;
    f.delta_bic = pick.dbic;
    if (pick.e->name == "specular_lobe") f.bsdf = bsdf_family(now.model.lobe_family).name;
    f.readings = readings_of(P.reading_sensor(), *pick.e, now.model);
    if (auto it = shape_tests.find(&pick); it != shape_tests.end()) f.free_shape = FreeShape{it->second, std::nullopt, it->second.passes};
    if (pick.shape) f.free_shape = FreeShape{std::nullopt, *pick.shape, true};
    if ((pick.e->name == "angle_offset" || pick.e->name == "holder_tilt") && offset_is_tilt(P.experiment()))
        f.same_rotation_as = pick.e->name == "angle_offset" ? "holder_tilt" : "angle_offset";
    return f;
}

// Geometry keeps the family it is found under, but that family was chosen under the
// nominal poses: an offset bends every cell's curve along the angle, and a base picked to
// follow the bend is wrong once the geometry is in the model. So every other family is
// refitted under the new geometry, with the sensor and material effects, and one that
// passes the candidates' rule (z, quasi-BIC with no added parameter, gain) revises the base.
void Selection::refit_family_under_geometry(const Trial &pick, int n) {
    say("stage " + std::to_string(n) + ": base family under the new geometry", 1.0);
    const auto tr = Clock::now();
    const Stage &now = out.stages.back();
    std::vector<Knob> knobs;
    for (const auto &e : effects())
        if (e.active(now.model) && !e.geometric)
            for (auto &x : effect_knobs(e, P.evidence())) knobs.push_back(std::move(x));
    knobs.push_back(roughness_knob());
    FitOut alt;
    bool have_alt = false;
    for (const auto &pf : per_family) {
        if (pf.model.family == now.model.family) continue;
        Model start = now.model;
        start.family = pf.model.family;
        start.roughness = pf.model.roughness;
        FitOut g = fit(P, start, now.albedo, knobs, {}, {}, 30 + 15 * int(knobs.size()), 2);
        if (!have_alt || g.score.chi2() < alt.score.chi2()) alt = std::move(g), have_alt = true;
    }
    const double phi_now = std::max(1.0, now.in_sample.chi2() / double(now.in_sample.n()));
    const double dbic = have_alt ? (alt.score.chi2() - now.in_sample.chi2()) / (kTermsPerIndependentValue * phi_now) : 0.0;
    if (have_alt && dbic < -o.min_bic_drop) {
        HeldOut h = held_out(P, alt, knobs, K, 6 + 4 * int(knobs.size()));
        const double gain = 1 - h.rms / now.heldout_rms, z = paired_z(now.heldout_terms, h.terms);
        if (significant(z, gain, dbic, 1 - alt.score.rms() / now.in_sample.rms())) {
            const Stage before = now;
            out.stages.push_back(make_stage(kBaseRevision, alt, h, 0, tr));
            Revision rv;
            rv.stage = n;
            rv.from = before.model;
            rv.to = alt.model;
            rv.heldout_rmse_before = before.heldout_rms;
            rv.heldout_rmse_after = h.rms;
            rv.gain = gain;
            rv.delta_bic = dbic;
            rv.z = z;
            rv.whole_model = true;
            rv.why = "after the " + pick.e->name + " finding, the " + bsdf_family(alt.model.family).name +
                     " base fits the data better than the one chosen under the nominal geometry";
            out.revisions.push_back(std::move(rv));
        }
    }
    out.timing.push_back({"stage " + std::to_string(n) + " base family", since(tr)});
}

// The candidates found in the returns (returns_effects), each against the final model.
void Selection::in_returns() {
    for (const ReturnsEffect *e : returns_candidates) {
        say(e->name, 0.98);
        const auto t = Clock::now();
        const Stage &last = out.stages.back();
        if (std::optional<Finding> f = e->find(P, last.model, last.albedo, K)) out.findings.push_back(std::move(*f));
        out.timing.push_back({e->name, since(t)});
    }
}

// Unexplained structure: the final model's residuals against every covariate.
void Selection::unexplained_structure() {
    say("unexplained structure", 0.99);
    const auto tu = Clock::now();
    out.covariate_tests = unexplained(P, out.stages.back().model, out.stages.back().albedo, o.unexplained);
    out.timing.push_back({"unexplained", since(tu)});
}

// What the records leave out: the scan, the options, the beam, the noise and the cost.
void Selection::summary() {
    out.material = P.experiment().material;
    out.grid = P.reference().spec.n;
    out.options = o;
    out.options.folds = K;
    for (auto f : close) out.families_kept.push_back(f->model.family);
    if (want_beam) out.beam_width = edge;
    out.return_spread = P.noise().return_spread;
    out.step_scale = P.noise().step_scale;
    out.range_sigma_m = P.noise().range_sigma_median;
    out.simulations = P.simulations();
    out.backend = P.engine().name();
    out.seconds = since(t_start);
}

} // namespace

Diagnosis diagnose(Problem &P, const Options &o, const Progress &progress) {
    if (auto e = rules::folds(o.folds, false); !e.empty()) throw Error(ErrorKind::bad_input, "diagnose: folds " + e);
    if (auto e = rules::min_gain(o.min_gain); !e.empty()) throw Error(ErrorKind::bad_input, "diagnose: min_gain " + e);
    return Selection(P, o, progress).run();
}

Diagnosis diagnose(ScaledScan &s, const Options &o, const Progress &progress) {
    Diagnosis r = diagnose(*s.problem, o, progress);
    r.radiometric = s.scale;
    r.timing.insert(r.timing.begin(), StageTime{"radiometric scale", s.scale.seconds});
    return r;
}

Diagnosis diagnose(const Dataset &d, const Options &o, Engine &engine, const Progress &progress) {
    auto t0 = Clock::now();
    ScaledScan s = scale_scan(d, o.grid, engine, o.simulation, progress);
    Diagnosis r = diagnose(s, o, progress);
    r.seconds_with_grids = since(t0);
    return r;
}

ForFit diagnose_for_fit(const Dataset &d, int grid, Engine &engine, const Progress &progress) {
    Options o;
    o.grid = grid;
    ForFit r;
    r.scaled = scale_scan(d, grid, engine, o.simulation, progress);
    r.diagnosis = diagnose(r.scaled, o, progress);
    return r;
}

Corrections corrections(const Diagnosis &d) {
    Corrections c;
    if (d.stages.empty()) return c;
    const Model &final = d.stages.back().model;
    for (std::size_t i = 1; i < d.stages.size(); ++i) {
        if (d.stages[i].effect == kBaseRevision) continue;  // the base is the fit's own to choose
        const Effect &e = find_effect(d.stages[i].effect);
        if (!e.correct) continue;
        e.correct(final, c);
        c.effects.push_back(e.name);
    }
    return c;
}

} // namespace fitmat::diagnose
