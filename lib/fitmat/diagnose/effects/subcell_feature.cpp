// subcell_feature: structure smaller than a grid cell, such as a scratch or a
// metal finger. A per-cell albedo averages it away, so no expected grid can show it; the
// returns within a cell show it, because those that land on it disagree with the rest
// beyond the noise, at every step that puts a beam on it.
//
//   return     its footprint centre (u, v) is where its beam's central ray meets the surface
//              plane (the raster direction is exact, the range is noisy), and its residual
//              rho = ln(P / S) against the final model's expected grid S of the nearest
//              cell at that step. Steps past 60 deg incidence, where the footprint is more
//              than twice as long as wide, are left out.
//   outlier    |rho - median| > 5 robust sigma (1.4826 MAD of all rho): beyond speckle and
//              texture; Gaussian noise gives one such return in 1.7 million.
//   feature    a square of side 2 * kBox_m whose returns are outliers more often than the
//              scan's own outlier rate allows: the binomial tail of its count, Bonferroni
//              over every box tried, below kAlpha, with outliers from at least kMinSteps
//              steps (a feature is fixed on the sample; noise is not).
//   estimate   centre: mean of the outliers' footprint centres; width: their extent along
//              the axis the sweep moves the beams across (the other is sampled only at the
//              raster's rows), at least the footprint; contrast: exp(median rho of the
//              outliers - median rho of the other returns of their cells) - 1.
//   gain       k-fold over steps: the feature estimated on the other steps predicts the
//              held-out steps' returns near it (rho = ln(1 + contrast) inside the square,
//              0 outside) against the cell model's rho = 0; RMS in robust sigmas. rho is
//              taken about each cell's median over all steps (a robust cell albedo).
#include <fitmat/diagnose/subcell.h>
#include <fitmat/core/stats.h>
#include <fitmat/grid/intensity_grid.h>

#include <glm/geometric.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <numbers>

namespace fitmat::diagnose {

namespace {

constexpr double kMaxIncidenceDeg = 60;
constexpr double kOutlierSigmas = 5;
constexpr double kBox_m = 0.002;        // half-side of a box tried for a feature
constexpr double kAlpha = 1e-6;         // family-wise, over the boxes
constexpr int kMinSteps = 5;

struct Return {
    int step, cell;
    double u, v, rho;
    int sign = 0;   // +1, -1: an outlier above or below; 0: not one
};

// ln P(X >= k) for X ~ Binomial(n, p), by summing the terms from k (log-space).
double log_binomial_tail(long k, long n, double p) {
    if (k <= 0) return 0;
    if (p <= 0) return -1e300;
    double acc = -1e300;
    for (long i = k; i <= n; ++i) {
        double t = std::lgamma(double(n) + 1) - std::lgamma(double(i) + 1) - std::lgamma(double(n - i) + 1) + double(i) * std::log(p) +
                   double(n - i) * std::log1p(-p);
        acc = std::max(acc, t) + std::log1p(std::exp(-std::abs(acc - t)));
        if (t < acc - 40) break;
    }
    return acc;
}

struct Feature {
    double u = 0, v = 0, width = 0, contrast = 0;
    double log_p = 0;
    int steps = 0;
    long outliers = 0;
    bool found = false;
};

// The most significant box of outliers of one sign among `use`d steps' returns.
Feature find_feature(const std::vector<Return> &r, const std::vector<char> &use, double footprint_m, const Roi &roi, int sign) {
    Feature best;
    long n_all = 0, out_all = 0;
    for (const auto &x : r)
        if (use[std::size_t(x.step)]) ++n_all, out_all += x.sign == sign;
    if (n_all == 0) return best;
    const double rate = std::max(double(out_all), 1.0) / double(n_all);
    const int nb_u = int(std::ceil(roi.size.x / kBox_m)), nb_v = int(std::ceil(roi.size.y / kBox_m));
    const double boxes = double(nb_u) * nb_v;
    // Counts on a grid of kBox_m; each box of 2 x 2 grid squares is tried (overlapping).
    std::vector<long> cnt(std::size_t(nb_u) * nb_v, 0), out(cnt.size(), 0);
    auto square = [&](double u, double v, int &a, int &b) {
        a = int(std::floor((u - roi.lo().x) / kBox_m));
        b = int(std::floor((v - roi.lo().y) / kBox_m));
        return a >= 0 && b >= 0 && a < nb_u && b < nb_v;
    };
    for (const auto &x : r) {
        int a, b;
        if (!use[std::size_t(x.step)] || !square(x.u, x.v, a, b)) continue;
        ++cnt[std::size_t(b) * nb_u + a];
        out[std::size_t(b) * nb_u + a] += x.sign == sign;
    }
    double best_lp = std::log(kAlpha / 2 / boxes);
    int ba = -1, bb = -1;
    for (int b = 0; b + 1 < nb_v; ++b)
        for (int a = 0; a + 1 < nb_u; ++a) {
            long n = 0, k = 0;
            for (int db = 0; db < 2; ++db)
                for (int da = 0; da < 2; ++da) {
                    n += cnt[std::size_t(b + db) * nb_u + a + da];
                    k += out[std::size_t(b + db) * nb_u + a + da];
                }
            if (k < kMinSteps) continue;
            double lp = log_binomial_tail(k, n, rate);
            if (lp < best_lp) best_lp = lp, ba = a, bb = b;
        }
    if (ba < 0) return best;
    const double u0 = roi.lo().x + ba * kBox_m, v0 = roi.lo().y + bb * kBox_m;
    auto inside = [&](const Return &x) { return x.u >= u0 && x.u < u0 + 2 * kBox_m && x.v >= v0 && x.v < v0 + 2 * kBox_m; };
    std::vector<double> rho_in, rho_near, us, vs;
    std::vector<char> step_seen(use.size(), 0);
    std::vector<int> cells;
    for (const auto &x : r) {
        if (!use[std::size_t(x.step)] || !inside(x) || x.sign != sign) continue;
        rho_in.push_back(x.rho);
        us.push_back(x.u);
        vs.push_back(x.v);
        step_seen[std::size_t(x.step)] = 1;
        if (std::find(cells.begin(), cells.end(), x.cell) == cells.end()) cells.push_back(x.cell);
    }
    for (const auto &x : r)
        if (use[std::size_t(x.step)] && x.sign == 0 && std::find(cells.begin(), cells.end(), x.cell) != cells.end())
            rho_near.push_back(x.rho);
    best.steps = int(std::count(step_seen.begin(), step_seen.end(), 1));
    if (best.steps < kMinSteps) return best;
    best.found = true;
    best.log_p = best_lp + std::log(2 * boxes);   // Bonferroni-adjusted, over both signs
    best.outliers = long(rho_in.size());
    for (double x : us) best.u += x;
    for (double x : vs) best.v += x;
    best.u /= double(us.size());
    best.v /= double(vs.size());
    // The extent along the axis the sweep moves the beams across: the larger of the two.
    const auto [umin, umax] = std::minmax_element(us.begin(), us.end());
    const auto [vmin, vmax] = std::minmax_element(vs.begin(), vs.end());
    best.width = std::max({*umax - *umin, *vmax - *vmin, footprint_m});
    best.contrast = std::exp(median(rho_in, 0.0) - median(rho_near, 0.0)) - 1;
    return best;
}

// The returns on the plate within kMaxIncidenceDeg, each with ln(P / S) against the expected
// power S of the cell it lands in.
std::vector<Return> plate_returns(Problem &P, const SimGrids &sim) {
    const GridSet &g = P.reference();
    const Experiment &e = P.experiment();
    const Sensor &s = e.sensor;
    const int n = g.spec.n, naz = s.azimuth.count();
    const glm::dvec2 lo = g.spec.roi.lo(), t = g.spec.spacing();
    std::vector<Return> r;
    for (int k = 0; k < g.step_limit; ++k) {
        const Step &step = e.steps[std::size_t(k)];
        const glm::dvec3 o = optical_centre_in_sample(step);
        const glm::dmat3 rot(glm::inverse(step.sample_to_sensor));
        for (const auto &p : P.returns()[std::size_t(k)].points) {
            if (p.beam < 0 || !(p.power > 0)) continue;
            glm::dvec3 d = rot * s.beam_direction(s.azimuth.value(p.beam % naz), s.elevation.value(p.beam / naz));
            if (d.z >= 0) continue;
            const double along = -o.z / d.z;
            const glm::dvec2 uv(o.x + along * d.x, o.y + along * d.y);
            if (!g.spec.roi.contains(uv)) continue;
            if (incidence_angle_deg(o, uv) > kMaxIncidenceDeg) continue;
            int j = std::clamp(int((uv.x - lo.x) / t.x), 0, n - 1), i = std::clamp(int((uv.y - lo.y) / t.y), 0, n - 1);
            double S = sim.power[sim.at(0, k, i * n + j)];
            if (!(std::isfinite(S) && S > 0)) continue;
            r.push_back({k, i * n + j, uv.x, uv.y, std::log(double(p.power) / S)});
        }
    }
    return r;
}

// Each cell's returns against their own median: the cell's albedo, and so S, holds the
// feature's share of the cell, which would make the rest of the cell look dark beside a
// bright feature (bright beside a dark one). The median belongs to the rest. Then the
// returns' robust spread (out.sigma) and each one's outlier sign; returns their median.
double standardise(std::vector<Return> &r, int cells, Subcell &out) {
    std::vector<std::vector<double>> per_cell(static_cast<std::size_t>(cells));
    for (const auto &x : r) per_cell[std::size_t(x.cell)].push_back(x.rho);
    std::vector<double> centre(per_cell.size(), 0);
    for (std::size_t c = 0; c < per_cell.size(); ++c) centre[c] = median(per_cell[c], 0.0);
    for (auto &x : r) x.rho -= centre[std::size_t(x.cell)];
    std::vector<double> rho;
    for (const auto &x : r) rho.push_back(x.rho);
    const double med = median(rho, 0.0);
    for (auto &x : rho) x = std::abs(x - med);
    out.sigma = std::max(1e-6, kMadToSigma * median(rho, 0.0));
    for (auto &x : r) x.sign = std::abs(x.rho - med) > kOutlierSigmas * out.sigma ? (x.rho > med ? 1 : -1) : 0;
    return med;
}

// Jackknife standard error over the folds that found the feature, floored at what the
// sampling allows.
double jackknife_floored(const std::vector<double> &x, double floor) {
    if (x.size() < 2) return floor;
    double mean = 0, ss = 0;
    for (double v : x) mean += v;
    mean /= double(x.size());
    for (double v : x) ss += (v - mean) * (v - mean);
    return std::max(floor, std::sqrt((double(x.size()) - 1) / double(x.size()) * ss));
}

// Held-out, k-fold over steps: each fold's feature found on the other steps predicts its own
// steps' returns near the feature f, against no feature; and the parameters' jackknife over
// the folds (u is swept densely, a footprint; v only at the raster's rows).
void held_out(const std::vector<Return> &r, const Feature &f, const std::function<Feature(const std::vector<char> &)> &either, int steps,
              int folds, double med, glm::dvec2 t, double footprint, Subcell &out) {
    double before = 0, after = 0;
    long m = 0;
    std::vector<double> fu, fv, fw, fc;
    for (int q = 0; q < folds; ++q) {
        std::vector<char> train(std::size_t(steps), 0);
        for (int k = 0; k < steps; ++k) train[std::size_t(k)] = char(k % folds != q);
        Feature h = either(train);
        if (h.found) {
            fu.push_back(h.u);
            fv.push_back(h.v);
            fw.push_back(h.width);
            fc.push_back(h.contrast);
        }
        for (const auto &x : r) {
            if (train[std::size_t(x.step)]) continue;
            if (std::abs(x.u - f.u) > f.width + t.x || std::abs(x.v - f.v) > f.width + t.y) continue;
            double z0 = (x.rho - med) / out.sigma, pred = 0;
            if (h.found && std::abs(x.u - h.u) <= 0.5 * h.width && std::abs(x.v - h.v) <= 0.5 * h.width) pred = std::log1p(h.contrast);
            double z1 = (x.rho - med - pred) / out.sigma;
            before += z0 * z0;
            after += z1 * z1;
            ++m;
        }
    }
    out.heldout_rmse_before = m ? std::sqrt(before / double(m)) : 0;
    out.heldout_rmse_after = m ? std::sqrt(after / double(m)) : 0;
    out.gain = out.heldout_rmse_before > 0 ? 1 - out.heldout_rmse_after / out.heldout_rmse_before : 0;
    out.u_sigma = jackknife_floored(fu, footprint / 2);
    out.v_sigma = jackknife_floored(fv, out.raster_spacing_m / std::sqrt(12.0));
    out.width_sigma = jackknife_floored(fw, footprint / 2);
    out.contrast_sigma = jackknife_floored(fc, out.sigma);
}

} // namespace

Subcell find_subcell_feature(Problem &P, const Model &model, const std::vector<float> &albedo, int folds) {
    Subcell out;
    const GridSet &g = P.reference();
    const Experiment &e = P.experiment();
    const Sensor &s = e.sensor;
    std::vector<Return> r = plate_returns(P, P.simulate(model, albedo));
    out.returns = long(r.size());
    if (r.size() < 100) return out;
    const double med = standardise(r, g.cells(), out);
    // The footprint at normal incidence: the 1/e^2 diameter at the scan's range.
    const double range = glm::length(optical_centre_in_sample(e.steps.front()));
    const double footprint = s.beam_divergence_mrad * 1e-3 * range;
    std::vector<char> all(std::size_t(g.steps()), 1);
    // A bright feature or a dark one: the more significant box of the two (each test at
    // kAlpha / 2, so the family stays at kAlpha).
    auto either = [&](const std::vector<char> &use) {
        Feature bright = find_feature(r, use, footprint, g.spec.roi, 1), dark = find_feature(r, use, footprint, g.spec.roi, -1);
        if (!dark.found || (bright.found && bright.log_p <= dark.log_p)) return bright;
        return dark;
    };
    Feature f = either(all);
    if (!f.found) return out;
    out.found = true;
    out.u_m = f.u;
    out.v_m = f.v;
    out.width_m = f.width;
    out.contrast = f.contrast;
    out.log10_p = f.log_p / std::log(10.0);
    out.steps_seen = f.steps;
    out.outliers = f.outliers;
    // The grid that resolves it: two cells across it (sampling at half its width).
    const double roi = std::max(g.spec.roi.size.x, g.spec.roi.size.y);
    out.resolving_grid = int(std::ceil(2 * roi / f.width));
    // Beams are as far apart on the sample as the raster's step at the scan's range.
    out.raster_spacing_m = range * s.azimuth.step_deg * std::numbers::pi / 180;
    held_out(r, f, either, g.steps(), folds, med, g.spec.spacing(), footprint, out);
    return out;
}

ReturnsEffect subcell_feature_effect() {
    ReturnsEffect e;
    e.name = "subcell_feature";
    e.meaning = "structure smaller than a grid cell, found in the returns that land on it; the finding gives its place and the grid "
                "that would resolve it";
    e.parameters = {{"u_m", "m", -1, 1, "the feature's centre along u"},
                    {"v_m", "m", -1, 1, "the feature's centre along v"},
                    {"width_m", "m", 0, 1, "its width"},
                    {"contrast", "1", -1, 10, "its reading over the rest of its cells', less 1"}};
    // Kept when the box test passes and the feature predicts held-out steps' returns near
    // it better than the cell model does.
    e.find = [](Problem &P, const Model &model, const std::vector<float> &albedo, int folds) -> std::optional<Finding> {
        const Subcell f = find_subcell_feature(P, model, albedo, folds);
        if (!(f.found && f.gain > 0)) return std::nullopt;
        Finding fnd;
        fnd.effect = "subcell_feature";
        fnd.parameters = {{"u_m", f.u_m}, {"v_m", f.v_m}, {"width_m", f.width_m}, {"contrast", f.contrast}};
        fnd.uncertainty = {{"u_m", f.u_sigma}, {"v_m", f.v_sigma}, {"width_m", f.width_sigma}, {"contrast", f.contrast_sigma}};
        fnd.heldout_rmse_before = f.heldout_rmse_before;
        fnd.heldout_rmse_after = f.heldout_rmse_after;
        fnd.gain = f.gain;
        fnd.meaning = "structure smaller than a grid cell: the returns that land on it disagree with the rest of the cell beyond the noise";
        fnd.subcell = f;
        const double spacing = std::max(P.reference().spec.roi.size.x, P.reference().spec.roi.size.y) / f.resolving_grid;
        char words[256];
        std::snprintf(words, sizeof words, "a %d x %d grid resolves it (cells of half its width)%s", f.resolving_grid, f.resolving_grid,
                      spacing < f.raster_spacing_m ? "; they are finer than the beams' spacing on the sample, so a closer scan or a "
                                                     "finer raster is needed as well"
                                                   : "");
        fnd.resolution = words;
        return fnd;
    };
    return e;
}

} // namespace fitmat::diagnose
