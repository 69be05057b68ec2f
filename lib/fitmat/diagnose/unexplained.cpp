// The test ("Unexplained structure"):
//   residual   z = (M - S) / sigma per (step, cell) power term before the step limit, the
//              final model's expected grid S and the noise model's sigma (problem.h);
//   statistic  binned means: the covariate cut into `bins` quantile bins (ties kept in one
//              bin), T = sum_b n_b (mean_b - mean)^2 / s^2, s^2 the residuals' variance.
//              For independent residuals T ~ chi^2(bins - 1) whatever the covariate.
//   dependence neighbouring residuals are not independent: each return enters the windows
//              of up to four grid positions, and a cell's albedo is fitted to all of its
//              steps. The design effect deff = 1 + 2 sum_lag rho_lag over the lags
//              (0, 1), (1, 0), (1, 1), (1, -1) within a step and one step along the sweep,
//              rho from the residuals with this covariate's bin means removed, divides T;
//              it inflates nothing when neighbours are independent and is conservative
//              for covariates whose neighbours fall in different bins.
//   p-value    the share of `permutations` shuffles of the residuals (fixed seed) whose T
//              reaches T_obs / deff, with the add-one rule (Phipson and Smyth 2010).
//   family     Holm's step-down correction over the covariates tested.
//   flagged    adjusted p < alpha and a bin-means share of the variance >= min_share.
#include <fitmat/diagnose/unexplained.h>
#include <fitmat/grid/intensity_grid.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>

namespace fitmat::diagnose {

namespace {

// Covariates whose rank correlation in a scan exceeds this cannot be told apart by it.
constexpr double kMoveTogether = 0.9;
// Sweeps of the backfit of the kept groups' bin means (additive; converged to 1e-3 of the
// residual variance within three on the drift scans of tests/unit/test_diagnose.cpp).
constexpr int kBackfitSweeps = 4;

struct Covariate {
    std::string name, unit, words;   // words: how a person reads it
    std::string hint;                // what a dependence on it points at
    std::vector<double> x;           // per term
};

// Spearman's rank correlation, average ranks for ties.
std::vector<double> ranks(const std::vector<double> &x) {
    std::vector<std::size_t> idx(x.size());
    std::iota(idx.begin(), idx.end(), 0);
    std::sort(idx.begin(), idx.end(), [&](std::size_t a, std::size_t b) { return x[a] < x[b]; });
    std::vector<double> r(x.size());
    for (std::size_t i = 0; i < idx.size();) {
        std::size_t j = i;
        while (j + 1 < idx.size() && x[idx[j + 1]] == x[idx[i]]) ++j;
        for (std::size_t q = i; q <= j; ++q) r[idx[q]] = 0.5 * double(i + j);
        i = j + 1;
    }
    return r;
}

double pearson(const std::vector<double> &a, const std::vector<double> &b) {
    const double n = double(a.size());
    if (n < 3) return 0;
    double ma = std::accumulate(a.begin(), a.end(), 0.0) / n, mb = std::accumulate(b.begin(), b.end(), 0.0) / n;
    double sab = 0, saa = 0, sbb = 0;
    for (std::size_t i = 0; i < a.size(); ++i) {
        sab += (a[i] - ma) * (b[i] - mb);
        saa += (a[i] - ma) * (a[i] - ma);
        sbb += (b[i] - mb) * (b[i] - mb);
    }
    return saa > 0 && sbb > 0 ? sab / std::sqrt(saa * sbb) : 0.0;
}

double spearman(const std::vector<double> &a, const std::vector<double> &b) { return pearson(ranks(a), ranks(b)); }

// Quantile bins with ties in one bin: the cut points are the values at ranks b n / B.
std::vector<int> quantile_bins(const std::vector<double> &x, int B, int &used) {
    std::vector<double> s = x;
    std::sort(s.begin(), s.end());
    std::vector<double> cuts;
    for (int b = 1; b < B; ++b) {
        double c = s[std::size_t(double(b) * double(s.size()) / B)];
        if (cuts.empty() || c > cuts.back()) cuts.push_back(c);
    }
    // A cut equal to the smallest value would leave its bin empty.
    if (!cuts.empty() && cuts.front() <= s.front()) cuts.erase(cuts.begin());
    std::vector<int> bin(x.size());
    for (std::size_t i = 0; i < x.size(); ++i) bin[i] = int(std::upper_bound(cuts.begin(), cuts.end(), x[i]) - cuts.begin());
    used = int(cuts.size()) + 1;
    return bin;
}

double between(const std::vector<double> &z, const std::vector<int> &bin, int B, double mean) {
    std::vector<double> sum(std::size_t(B), 0);
    std::vector<long> n(std::size_t(B), 0);
    for (std::size_t i = 0; i < z.size(); ++i) {
        sum[std::size_t(bin[i])] += z[i];
        ++n[std::size_t(bin[i])];
    }
    double t = 0;
    for (int b = 0; b < B; ++b)
        if (n[std::size_t(b)] > 0) {
            double m = sum[std::size_t(b)] / double(n[std::size_t(b)]) - mean;
            t += double(n[std::size_t(b)]) * m * m;
        }
    return t;
}

// Shuffles z `permutations` times in turn with rng (each shuffle of the one before) and
// counts, per test t < tests, the shuffles for which reaches(t, shuffled) holds. The shuffles
// are made one after another, kChunk of them kept, and those evaluated in parallel: the
// counts are those of evaluating each shuffle as it is made.
template <class Reaches>
std::vector<long> count_reaching(std::vector<double> z, std::mt19937_64 &rng, int permutations, std::size_t tests, const Reaches &reaches) {
    constexpr int kChunk = 32;
    std::vector<long> reached(tests, 0);
    std::vector<std::vector<double>> chunk(std::size_t(std::min(kChunk, std::max(permutations, 0))));
    std::vector<char> hit(chunk.size() * tests);
    for (int done = 0; done < permutations;) {
        const int m = std::min(kChunk, permutations - done);
        for (int c = 0; c < m; ++c) {
            std::shuffle(z.begin(), z.end(), rng);
            chunk[std::size_t(c)] = z;
        }
        #pragma omp parallel for schedule(dynamic)
        for (long ct = 0; ct < long(m) * long(tests); ++ct)
            hit[std::size_t(ct)] = char(reaches(std::size_t(ct) % tests, chunk[std::size_t(ct) / tests]));
        for (long ct = 0; ct < long(m) * long(tests); ++ct) reached[std::size_t(ct) % tests] += hit[std::size_t(ct)];
        done += m;
    }
    return reached;
}

std::string num(double v, const char *f = "%.3g") {
    char b[64];
    std::snprintf(b, sizeof b, f, v);
    return b;
}

std::string range_words(const CovariateTest::Bin &b, const std::string &unit) {
    return num(b.lo) + "-" + num(b.hi) + (unit.empty() ? "" : " " + unit);
}

std::string over_under(double rel) {
    return num(std::abs(100 * rel), "%.2g") + "% " + (rel >= 0 ? "above" : "below") + " the model";
}

// What the residual does along the covariate, in words.
std::string describe(const CovariateTest &t, const Covariate &c) {
    const auto &bins = t.bins;
    std::vector<double> centre, mean;
    for (const auto &b : bins) {
        centre.push_back(0.5 * (b.lo + b.hi));
        mean.push_back(b.mean_relative);
    }
    const double trend = spearman(centre, mean);
    std::string s;
    if (std::abs(trend) >= 0.8) {
        s = "the measured power " + std::string(trend > 0 ? "rises" : "falls") + " against the model as " + c.words + " grows: " +
            over_under(bins.front().mean_relative) + " at " + range_words(bins.front(), c.unit) + ", " +
            over_under(bins.back().mean_relative) + " at " + range_words(bins.back(), c.unit);
    } else {
        std::size_t hi = 0, lo = 0;
        for (std::size_t b = 1; b < bins.size(); ++b) {
            if (bins[b].mean_relative > bins[hi].mean_relative) hi = b;
            if (bins[b].mean_relative < bins[lo].mean_relative) lo = b;
        }
        s = "the measured power departs from the model along " + c.words + " without a steady trend: " +
            over_under(bins[hi].mean_relative) + " at " + range_words(bins[hi], c.unit) + ", " + over_under(bins[lo].mean_relative) +
            " at " + range_words(bins[lo], c.unit);
    }
    std::string profile;
    for (const auto &b : bins) profile += (profile.empty() ? "" : ", ") + num(100 * b.mean_relative, "%+.2g");
    return s + " (" + num(100 * t.share, "%.2g") + "% of the residual variance; by " + std::to_string(bins.size()) +
           " equal-count bins from low to high, measured over model - 1 in %: " + profile + "). " + c.hint;
}

} // namespace

namespace {

// The terms of the test and their covariates, then its stages in order: the marginal test of
// each covariate, permutation p-values with Holm's adjustment, the groups of flagged
// covariates that move together, the conditional tests of the groups, and the words.
class Test {
public:
    Test(Problem &P, const Model &model, const std::vector<float> &albedo, const UnexplainedOptions &o) : P_(P), o_(o) {
        collect(model, albedo);
    }

    std::vector<CovariateTest> run() {
        N_ = z_.size();
        if (N_ < 50) return {};
        mean_ = std::accumulate(z_.begin(), z_.end(), 0.0) / double(N_);
        for (double v : z_) s2_ += (v - mean_) * (v - mean_);
        s2_ /= double(N_);
        if (!(s2_ > 0)) return {};
        neighbour_pairs();
        for (std::size_t q = 0; q < cov_.size(); ++q) marginal(q);
        permutation_p_values();
        holm();
        group_flagged();
        conditional_tests();
        for (std::size_t q : tested_) describe_result(q);
        return std::move(out_);
    }

private:
    struct Prepared { std::vector<int> bin; int B; };

    Problem &P_;
    const UnexplainedOptions &o_;
    std::vector<double> z_, rel_;
    std::vector<long> place_;                       // (step, cell) -> term, -1: none
    std::vector<Covariate> cov_;
    std::size_t N_ = 0;
    double mean_ = 0, s2_ = 0;
    std::vector<std::pair<long, long>> pairs_[5];   // neighbouring terms, per lag
    std::vector<Prepared> prep_;
    std::vector<std::size_t> tested_, flagged_;
    std::vector<CovariateTest> out_;
    std::vector<std::vector<std::size_t>> groups_;  // flagged covariates that move together
    std::vector<std::size_t> lead_;                 // each group's member of largest share

    // The residual z per (step, cell) power term before the step limit, and its covariates.
    void collect(const Model &model, const std::vector<float> &albedo) {
        const GridSet &g = P_.reference();
        const SimGrids sim = P_.simulate(model, albedo);
        const Sensor &sensor = P_.experiment().sensor;
        const int n = g.spec.n, C = g.cells(), L = g.step_limit;
        place_.assign(std::size_t(g.steps()) * C, -1);
        cov_ = {
            {"incidence_angle_deg", "deg", "the incidence angle", "The base BSDF's angular shape or the poses differ from the data in a way no named effect describes.", {}},
            {"u_m", "m", "u", "A pattern across the sample that a per-cell albedo does not absorb: structure that changes with angle along u (a finish, a tilt about v).", {}},
            {"v_m", "m", "v", "A pattern across the sample that a per-cell albedo does not absorb: structure that changes with angle along v (a finish, a tilt about u).", {}},
            {"range_m", "m", "the range", "The range law (1/R^2) or a range-dependent receiver gain; a scan at another range tells which.", {}},
            {"time_s", "s", "acquisition time", "The sensor's response or the source's power drifts during the scan (warm-up); a scan in the reverse order tells it from angle.", {}},
            {"intensity_digits", "digits", "the intensity level", "The digits law (eq. 1) is off at these levels: the receiver is not the datasheet's exponential.", {}},
            {"missing_fraction", "1", "the missing fraction", "Cells near dropouts are biased in a way the detection threshold does not describe.", {}},
            {"returns", "returns", "the number of returns in a cell", "Cells with few returns are biased: the eq. 2-3 average or the footprint is not what the model assumes.", {}},
        };
        for (int k = 0; k < L; ++k) {
            const glm::dvec3 oc = optical_centre_in_sample(P_.experiment().steps[std::size_t(k)]);
            for (int c = 0; c < C; ++c) {
                const std::size_t at = g.at(k, c);
                const double sg = P_.noise().sigma[at], m = g.power[at];
                if (!std::isfinite(sg) || !std::isfinite(m)) continue;
                double s = sim.power[sim.at(0, k, c)];
                s = std::isfinite(s) ? s : 0.0;
                place_[at] = long(z_.size());
                z_.push_back((m - s) / sg);
                rel_.push_back(s > 0 ? (m - s) / s : NAN);
                const glm::dvec2 uv = g.spec.position(c / n, c % n);
                cov_[0].x.push_back(g.theta_deg[at]);
                cov_[1].x.push_back(uv.x);
                cov_[2].x.push_back(uv.y);
                cov_[3].x.push_back(glm::length(oc - glm::dvec3(uv, 0)));
                cov_[4].x.push_back(g.time_s[std::size_t(k)]);
                // The model's level, not the measured one: the measurement's own noise would
                // correlate with its residual by construction.
                cov_[5].x.push_back(s > 0 ? sensor.digits(s) : 0.0);
                cov_[6].x.push_back(std::isfinite(g.missing_fraction[at]) ? g.missing_fraction[at] : 0.0);
                cov_[7].x.push_back(double(g.hits[at]));
            }
        }
    }

    // Neighbour pairs for the design effect: the lags of the file's header.
    void neighbour_pairs() {
        const GridSet &g = P_.reference();
        const int n = g.spec.n, L = g.step_limit;
        const int lag[5][3] = {{0, 0, 1}, {0, 1, 0}, {0, 1, 1}, {0, 1, -1}, {1, 0, 0}};
        for (int k = 0; k < L; ++k)
            for (int i = 0; i < n; ++i)
                for (int j = 0; j < n; ++j) {
                    long a = place_[g.at(k, i * n + j)];
                    if (a < 0) continue;
                    for (int q = 0; q < 5; ++q) {
                        int k2 = k + lag[q][0], i2 = i + lag[q][1], j2 = j + lag[q][2];
                        if (k2 >= L || i2 >= n || j2 < 0 || j2 >= n) continue;
                        long b = place_[g.at(k2, i2 * n + j2)];
                        if (b >= 0) pairs_[q].push_back({a, b});
                    }
                }
    }

    // Covariate q's bins, their means and ranges, design effect, statistic and share.
    void marginal(std::size_t q) {
        CovariateTest t;
        t.covariate = cov_[q].name;
        t.unit = cov_[q].unit;
        const auto [mn, mx] = std::minmax_element(cov_[q].x.begin(), cov_[q].x.end());
        int B = 0;
        std::vector<int> bin;
        if (*mx > *mn) bin = quantile_bins(cov_[q].x, o_.bins, B);
        if (B < 2) {
            t.description = "not tested: " + cov_[q].words + " is the same for every term of this scan";
            prep_.push_back({{}, 0});
            out_.push_back(t);
            return;
        }
        std::vector<double> sum(std::size_t(B), 0), sum_rel(std::size_t(B), 0), lo(std::size_t(B), 1e300), hi(std::size_t(B), -1e300);
        std::vector<long> cnt(std::size_t(B), 0), cnt_rel(std::size_t(B), 0);
        for (std::size_t i = 0; i < N_; ++i) {
            auto b = std::size_t(bin[i]);
            sum[b] += z_[i];
            ++cnt[b];
            if (std::isfinite(rel_[i])) sum_rel[b] += rel_[i], ++cnt_rel[b];
            lo[b] = std::min(lo[b], cov_[q].x[i]);
            hi[b] = std::max(hi[b], cov_[q].x[i]);
        }
        for (std::size_t b = 0; b < std::size_t(B); ++b)
            if (cnt[b] > 0) t.bins.push_back({lo[b], hi[b], sum[b] / double(cnt[b]), cnt_rel[b] ? sum_rel[b] / double(cnt_rel[b]) : 0.0, cnt[b]});
        std::vector<double> r(N_);
        for (std::size_t i = 0; i < N_; ++i) r[i] = z_[i] - sum[std::size_t(bin[i])] / double(cnt[std::size_t(bin[i])]);
        t.design_effect = design_effect(r);
        const double between_ss = between(z_, bin, B, mean_);
        t.share = between_ss / (s2_ * double(N_));
        t.statistic = between_ss / s2_ / t.design_effect;
        t.spearman = spearman(cov_[q].x, z_);
        prep_.push_back({std::move(bin), B});
        tested_.push_back(q);
        out_.push_back(t);
    }

    // deff = 1 + 2 sum_lag rho_lag of residuals r (the covariate's bin means removed), >= 1.
    double design_effect(const std::vector<double> &r) const {
        double rr = 0;
        for (double v : r) rr += v * v;
        rr /= double(N_);
        double rho_sum = 0;
        for (const auto &pl : pairs_) {
            if (pl.size() < 10) continue;
            double s = 0;
            for (const auto &[a, b] : pl) s += r[std::size_t(a)] * r[std::size_t(b)];
            rho_sum += rr > 0 ? s / double(pl.size()) / rr : 0.0;
        }
        return std::max(1.0, 1 + 2 * rho_sum);
    }

    // The same shuffles for every covariate, with the add-one rule.
    void permutation_p_values() {
        std::mt19937_64 rng(o_.seed);
        const std::vector<long> reach = count_reaching(z_, rng, o_.permutations, tested_.size(), [&](std::size_t t, const std::vector<double> &zp) {
            const std::size_t q = tested_[t];
            return between(zp, prep_[q].bin, prep_[q].B, mean_) / s2_ >= out_[q].statistic;
        });
        for (std::size_t t = 0; t < tested_.size(); ++t) out_[tested_[t]].p_value = double(1 + reach[t]) / double(1 + o_.permutations);
    }

    // Holm's step-down adjustment over the covariates tested, and the flags.
    void holm() {
        std::vector<std::size_t> order = tested_;
        std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return out_[a].p_value < out_[b].p_value; });
        double running = 0;
        for (std::size_t i = 0; i < order.size(); ++i) {
            running = std::max(running, std::min(1.0, double(order.size() - i) * out_[order[i]].p_value));
            out_[order[i]].p_adjusted = running;
        }
        for (std::size_t q : tested_) {
            CovariateTest &t = out_[q];
            t.unexplained = t.p_adjusted < o_.alpha && t.share >= o_.min_share;
            if (t.unexplained) flagged_.push_back(q);
        }
    }

    // Flagged covariates that move together (|rank correlation| > kMoveTogether), joined
    // transitively; each group is reported on its member with the largest share.
    void group_flagged() {
        std::vector<std::size_t> parent(out_.size());
        std::iota(parent.begin(), parent.end(), 0);
        auto root = [&](std::size_t q) {
            while (parent[q] != q) q = parent[q] = parent[parent[q]];
            return q;
        };
        for (std::size_t a : flagged_)
            for (std::size_t b : flagged_)
                if (a < b && std::abs(spearman(cov_[a].x, cov_[b].x)) > kMoveTogether) parent[root(a)] = root(b);
        for (std::size_t q : flagged_) {
            const std::size_t r = root(q);
            auto it = std::find_if(groups_.begin(), groups_.end(), [&](const auto &members) { return root(members.front()) == r; });
            if (it == groups_.end()) groups_.push_back({q});
            else it->push_back(q);
        }
        for (auto &members : groups_) {
            std::sort(members.begin(), members.end(), [&](std::size_t a, std::size_t b) { return out_[a].share > out_[b].share; });
            lead_.push_back(members.front());
            for (std::size_t q : members)
                for (std::size_t q2 : members)
                    if (q2 != q) out_[q].moves_with.push_back(cov_[q2].name);
            for (std::size_t i = 1; i < members.size(); ++i) {
                out_[members[i]].reported_with = cov_[members.front()].name;
                out_[members[i]].unexplained = false;
            }
        }
    }

    std::vector<double> bin_means(const std::vector<double> &r, std::size_t q) const {
        std::vector<double> sum(std::size_t(prep_[q].B), 0.0);
        std::vector<long> cnt(std::size_t(prep_[q].B), 0);
        for (std::size_t i = 0; i < N_; ++i) sum[std::size_t(prep_[q].bin[i])] += r[i], ++cnt[std::size_t(prep_[q].bin[i])];
        for (std::size_t b = 0; b < sum.size(); ++b) sum[b] = cnt[b] ? sum[b] / double(cnt[b]) : 0.0;
        return sum;
    }

    // z less the kept groups' additive structure: each kept group's bin means refitted on
    // what the others leave, kBackfitSweeps times.
    std::vector<double> backfitted(const std::vector<std::size_t> &kept) const {
        std::vector<std::vector<double>> effect(kept.size());
        std::vector<double> r = z_;
        for (int sweep = 0; sweep < kBackfitSweeps; ++sweep)
            for (std::size_t j = 0; j < kept.size(); ++j) {
                const std::vector<int> &bin = prep_[kept[j]].bin;
                if (!effect[j].empty())
                    for (std::size_t i = 0; i < N_; ++i) r[i] += effect[j][std::size_t(bin[i])];
                effect[j] = bin_means(r, kept[j]);
                for (std::size_t i = 0; i < N_; ++i) r[i] -= effect[j][std::size_t(bin[i])];
            }
        return r;
    }

    // The groups in order of share; each is tested on the residuals less the structure of
    // the groups kept before it, by the same permutation test, and kept where its
    // Holm-adjusted p (a step-down in that fixed order) stays below alpha and its share of
    // those residuals is at least min_share. The first is kept as flagged.
    void conditional_tests() {
        std::vector<std::size_t> order(groups_.size());
        std::iota(order.begin(), order.end(), 0);
        std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return out_[lead_[a]].share > out_[lead_[b]].share; });
        std::vector<std::size_t> kept;
        const std::size_t remaining = groups_.empty() ? 0 : groups_.size() - 1;
        std::size_t holm_rank = 0;
        double holm_running = 0;
        for (std::size_t gi = 0; gi < order.size(); ++gi) {
            const std::size_t q = lead_[order[gi]];
            CovariateTest &t = out_[q];
            if (kept.empty()) {
                kept.push_back(q);
                continue;
            }
            const std::vector<double> r = backfitted(kept);
            const double rm = std::accumulate(r.begin(), r.end(), 0.0) / double(N_);
            double rv = 0;
            for (double v : r) rv += (v - rm) * (v - rm);
            rv /= double(N_);
            if (!(rv > 0)) continue;
            const double obs = between(r, prep_[q].bin, prep_[q].B, rm);
            const double stat = obs / rv / t.design_effect, share = obs / (rv * double(N_));
            std::mt19937_64 rng(o_.seed + 1 + gi);
            const long reached = count_reaching(r, rng, o_.permutations, 1, [&](std::size_t, const std::vector<double> &rp) {
                return between(rp, prep_[q].bin, prep_[q].B, rm) / rv >= stat;
            })[0];
            const double pc = double(1 + reached) / double(1 + o_.permutations);
            holm_running = std::max(holm_running, std::min(1.0, double(remaining - holm_rank) * pc));
            ++holm_rank;
            t.p_conditional = holm_running;
            if (t.p_conditional < o_.alpha && share >= o_.min_share) {
                kept.push_back(q);
                continue;
            }
            t.unexplained = false;
            for (std::size_t k : kept) t.explained_by += (t.explained_by.empty() ? "" : ", ") + cov_[k].name;
            for (std::size_t m : groups_[order[gi]])
                if (m != q) out_[m].explained_by = t.explained_by;
        }
    }

    std::size_t index_of(const std::string &name) const {
        return std::size_t(std::find_if(cov_.begin(), cov_.end(), [&](const Covariate &c) { return c.name == name; }) - cov_.begin());
    }

    void describe_result(std::size_t q) {
        CovariateTest &t = out_[q];
        if (t.unexplained) {
            t.description = describe(t, cov_[q]);
            // Covariates that move together in this scan cannot be told apart by it.
            for (std::size_t q2 : tested_) {
                if (q2 == q) continue;
                const double r = spearman(cov_[q].x, cov_[q2].x);
                if (std::abs(r) > kMoveTogether)
                    t.description += " In this scan " + cov_[q].words + " and " + cov_[q2].words + " move together (rank correlation " +
                                     num(r, "%.2f") + "), so it cannot tell the two apart.";
            }
        } else if (!t.reported_with.empty()) {
            t.description = "moves with " + t.reported_with + " in this scan (rank correlation " +
                            num(spearman(cov_[q].x, cov_[index_of(t.reported_with)].x), "%.2f") + "): one structure, reported there" +
                            (t.explained_by.empty() ? "" : ", and explained by " + t.explained_by);
        } else if (!t.explained_by.empty()) {
            t.description = "its structure is explained by " + t.explained_by + ": removed, what is left along " + cov_[q].words +
                            " is not significant (conditional adjusted p = " + num(t.p_conditional, "%.2g") + ")";
        }
    }
};

} // namespace

std::vector<CovariateTest> unexplained(Problem &P, const Model &model, const std::vector<float> &albedo, const UnexplainedOptions &o) {
    return Test(P, model, albedo, o).run();
}

} // namespace fitmat::diagnose
