// The knife-edge measurement of the beam (knife_edge.h).
//
//   return     where its beam's central ray meets the surface plane under the model's pose
//              (the raster direction is exact, the range is noisy), x its signed distance
//              beyond the edge, and s the footprint's spread across the edge per radian of
//              beam angle: |d x / d alpha| over the beam's two transverse angles, at that
//              hit. A Gaussian beam of 1/e^2 full angle D has sigma = D / 4 in each angle
//              (as lib/fitmat/engine/layout.cpp samples it), so to first order the share of its
//              power on the plate is F = Phi(-x / (s D / 4)).
//   window     a step's returns within kWindow_m of the edge: y = A F + B (1 - F), with A
//              and B (plate and beyond, each step its own: both change with the angle)
//              fitted on relative residuals, y the return's power over its step's median
//              on that side. The readings at a ceiling's plateau (clipped) are censored
//              readings (Sums, below); the raster's beams there with no echo (lost under
//              the threshold) count for their side but are no term of the fit (Censor). Steps whose widest candidate footprint
//              (kMaxDivergence) would not fit in the window are left out, and so are steps
//              without returns, read or censored, at least a third of the window from the
//              edge on each side.
//   tie        where one side of a step's window has no read return, its level is only
//              bounded; there B = rho A, ln rho linear in the angle, fitted with the
//              divergence and then held.
//   edge       found along each of the ROI's four sides, in the reach the reader keeps
//              beyond it: the position whose step function explains the most of the
//              windows' variance; kept where it explains at least kMinExplained of it.
//   fit        the divergence on a log grid (an eighth of an octave) and the edge on a
//              grid of kFine_m, least squares over the steps; the turntable offset and
//              the holder's tilt, which move the edges across the sample with the angle,
//              are searched too (kPoseHalfDeg about the model's) and then held.
//   interval   95% percentile interval of the divergence over kBootstrap resamples of
//              blocks of kBlock consecutive steps (neighbouring steps see the same texture
//              at the edge), the edges refitted in each, and a tie's ratio over kTieShifts.
#include <fitmat/diagnose/knife_edge.h>
#include <fitmat/core/error.h>
#include <fitmat/core/minimize.h>
#include <fitmat/core/stats.h>
#include <fitmat/engine/layout.h>

#include <glm/geometric.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/gtc/matrix_inverse.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <random>

namespace fitmat::diagnose {

bool KnifeEdge::wider() const { return measured && lo_mrad > kWiderThanDatasheet * datasheet_mrad && gain > 0; }

namespace {

constexpr double kWindow_m = 0.015;
constexpr double kMaxDivergence = 16;       // mrad, beam_divergence's range
constexpr int kPerOctave = 8;
constexpr double kBelowDatasheet = 4;        // the grid starts at the datasheet / 4
constexpr double kCoarse_m = 5e-4, kFine_m = 1e-4, kFineHalf_m = 3e-3;
constexpr int kRefineStride = 3;             // refine(): every third fine position first
constexpr double kPoseHalfDeg = 3, kPoseStepDeg = 0.1;
constexpr int kPoseStride = 3;               // the pose searched every 0.3 deg first
constexpr double kMinExplained = 0.8;
constexpr int kMinSteps = 8;
// A step's side is clipped when this share of its returns (and 3 at least) read its one
// brightest value: unclipped readings, with speckle, rarely repeat a digit that often.
constexpr double kPlateau = 0.05;
// Clipped returns are censored readings, at or above the ceiling. kStray is the chance that
// a reading is clipped for a reason the model does not know, so that one such return costs
// no more than a 3.7 sigma residual: 2 ln(1 / kStray) = 3.7^2.
constexpr double kStray = 1e-3;
constexpr double kSpreadFallback = 0.05;     // relative, where no step has kSpreadMin returns in the ROI
constexpr int kSpreadMin = 20;
constexpr long kMaxRaster = 1L << 22;         // beams per step walked for the lost ones
constexpr double kRatioReach = 2.772588722239781;   // ln 16: the tied levels' ratio from 1/16 to 16
constexpr double kSlopeReach = 2, kSlopeStep = 0.25;   // its ln per 45 deg
// NLopt's Nelder-Mead within an octave (half an octave) of the best: 1% in the ratio, a
// ninth of the divergence grid's spacing, in as many evaluations as 8 golden sections took.
constexpr double kRatioTol = 0.01;
constexpr int kRatioBudget = 10;
constexpr int kBootstrap = 400, kBlock = 5;
// The tied ratio's alternatives in the bootstrap, ln ratio about its fit: from 0.67 to 1.5
// times it, finer near it. A resample takes the one that fits it best.
constexpr double kTieShifts[] = {-0.4, -0.2, -0.1, 0.1, 0.2, 0.4};
constexpr double kAngleProbe = 1e-4;         // rad, for the footprint's spread
constexpr double kProfileReach = 24;         // the profile's bins: +-24 datasheet sigmas
constexpr int kProfileBins = 96;

// A return's censoring: read; lost (a raster beam with no echo: below the threshold); clipped
// at or above the ceiling (y the ceiling). A lost beam is no term of the fit: its probability,
// Phi((threshold - mu) / sigma), with the threshold fitted, biased the datasheet's beam up on
// scans with only a raised threshold (white paint at 1700 digits: 1.3 and 1.4 mrad for 1, a
// held-out gain of 9-13 %), a misfit of that model not yet found. It counts for its side of
// the window: a side whose beams were all lost has its level tied (below).
enum Censor : signed char { kRead = 0, kLost = 1, kClipped = 2 };

struct Return {
    int k;
    float y;
    glm::vec3 dir;    // unit beam direction in S
    Censor cens = kRead;
    bool at_top = false;   // read at the scan's brightest value
};

struct Side {
    int axis = 0, sign = 0;   // edge of coordinate `axis` at the ROI's low (-1) or high (+1) end
    double roi_end = 0;
    std::vector<Return> r;
    std::vector<char> clipped;   // per step: its brightest reading a plateau (kPlateau)
    double sigma_rel = 0;        // the readings' relative 1-sigma (speckle and texture)
    std::vector<double> tie;     // as Placed's
};

struct Hit {
    double x, s;      // beyond the edge coordinate's value (not yet less the edge), spread m/rad
    bool along;       // within the ROI's span along the edge
};

class Geometry {
public:
    explicit Geometry(const Experiment &e) : e_(e) {}

    // The poses turned by a turntable offset, the sample tilted about its own +u axis first
    // (as model/corrections.cpp applies a holder tilt), deg.
    void set_pose(double offset_deg, double tilt_deg) {
        to_sample_.clear();
        const glm::dmat4 tilt = glm::rotate(glm::dmat4(1), glm::radians(tilt_deg), glm::dvec3(1, 0, 0));
        for (int k = 0; k < int(e_.steps.size()); ++k) to_sample_.push_back(glm::affineInverse(turned_pose(e_, k, offset_deg) * tilt));
    }

    Hit hit(int k, glm::dvec3 dir, const Side &side) const {
        const glm::dmat4 &m = to_sample_[std::size_t(k)];
        const glm::dvec3 o(m * glm::dvec4(0, 0, 0, 1));
        const glm::dmat3 r(m);
        auto meet = [&](glm::dvec3 d) {
            d = r * d;
            const double t = d.z < 0 ? -o.z / d.z : -1;
            return t > 0 ? glm::dvec2(o.x + t * d.x, o.y + t * d.y) : glm::dvec2(std::numeric_limits<double>::quiet_NaN());
        };
        const auto [a, b] = beam_axes(dir);
        const glm::dvec2 h = meet(dir), ha = meet(dir + kAngleProbe * a), hb = meet(dir + kAngleProbe * b);
        const int ax = side.axis, other = 1 - ax;
        Hit out;
        out.x = side.sign * h[ax];
        out.s = std::hypot(ha[ax] - h[ax], hb[ax] - h[ax]) / kAngleProbe;
        out.along = std::abs(h[other] - e_.roi.center[other]) < 0.45 * e_.roi.size[other];
        if (!std::isfinite(out.x) || !std::isfinite(out.s)) out.along = false;
        return out;
    }

private:
    const Experiment &e_;
    std::vector<glm::dmat4> to_sample_;
};

// One side's returns under one pose: distance beyond the ROI's end and spread per return.
struct Placed {
    std::vector<double> x, s;
    std::vector<int> k;
    std::vector<float> y;
    std::vector<Censor> cens;
    double sigma_rel = 0;
    // Per step, the beyond level over the plate's where one side of a step's window has no
    // read return (its level only bounded by the censoring); empty: both levels free.
    const std::vector<double> *tie = nullptr;
};

Placed place(const Geometry &g, const Side &side) {
    Placed p;
    p.sigma_rel = side.sigma_rel, p.tie = &side.tie;
    for (const Return &q : side.r) {
        Hit h = g.hit(q.k, glm::dvec3(q.dir), side);
        if (!h.along) continue;
        p.x.push_back(h.x - side.sign * side.roi_end);
        p.s.push_back(h.s);
        p.k.push_back(q.k);
        p.y.push_back(q.y);
        p.cens.push_back(q.cens);
    }
    return p;
}

// Per-step fit of y = A F + B (1 - F). Read returns enter by least squares on relative
// residuals, (y - mu) / y (weights 1 / y^2: the speckle is multiplicative, so a reading's
// 1-sigma is sigma_rel times its level), through the sums of the 2 x 2 normal equations.
// Clipped ones enter by their probability (a Tobit model, Tobin 1958): the reading reached
// the ceiling c, P = Phi((mu - c) / sigma_c), sigma_c = sigma_rel c. The objective is
//     Q(A, B) = sum_read ((y - mu) / y)^2 + 2 sigma_rel^2 sum_censored -ln(kStray + (1 - kStray) P),
// -2 sigma_rel^2 times the log-likelihood; with nothing censored it is the weighted
// least-squares sse, and A, B are its closed form. Newton's method finds the rest.
struct Cens {
    float F, c;
    Censor how;
};

struct Sums {
    double ff = 0, fg = 0, gg = 0, yf = 0, yg = 0, yy = 0, y = 0;
    long n = 0, plate = 0, beyond = 0;   // n: read returns
    double sigma_rel = 0;                // the readings' relative 1-sigma
    std::vector<Cens> cens;
    double tie = -1;                     // >= 0: B = tie A (the side with no read return's level), else both free
    long plate_read = 0, beyond_read = 0;
    double wsum = 0;                     // the read returns' weights
    void add(double F, double y_, double x, Censor how = kRead) {
        if (x < -kWindow_m / 3) ++plate;
        if (x > kWindow_m / 3) ++beyond;
        if (how != kRead) {
            cens.push_back({float(F), float(y_), how});
            return;
        }
        if (x < -kWindow_m / 3) ++plate_read;
        if (x > kWindow_m / 3) ++beyond_read;
        const double G = 1 - F, w = 1 / (y_ * y_);
        ff += w * F * F, fg += w * F * G, gg += w * G * G, yf += w * y_ * F, yg += w * y_ * G, yy += w * y_ * y_, y += w * y_;
        wsum += w;
        ++n;
    }
    // The returns with a term in Q: the read and the clipped ones (a lost beam has none).
    long count() const { return n + long(std::count_if(cens.begin(), cens.end(), [](const Cens &c) { return c.how != kLost; })); }
    // The fitted plate and beyond levels (A, B); false where the two are not told apart
    // (every return on one side).
    bool levels(double &A, double &B) const {
        double q = 0;
        return solve(A, B, q, tie);
    }
    double sse() const { return sse_tied(tie); }
    // The sse with the levels tied by `t` instead (-1: both free).
    double sse_tied(double t) const {
        double A = 0, B = 0, q = 0;
        return solve(A, B, q, t) ? q : const_sse();
    }
    double const_sse() const {
        if (cens.empty()) return n ? std::max(0.0, yy - y * y / wsum) : 0.0;
        double m = n ? y / wsum : double(cens.front().c), q = 0;
        const double common[2] = {1, 1};
        newton(&m, nullptr, common, q);
        return q;
    }

private:
    bool solve(double &A, double &B, double &q, double t) const {
        A = B = 0;
        if (t >= 0) {
            // The levels tied, B = t A: one level, the plate's.
            const double dir[2] = {1, t}, hh = ff + 2 * t * fg + t * t * gg;
            double a = hh > 0 ? std::max(0.0, (yf + t * yg) / hh) : (cens.empty() ? 0.0 : double(cens.front().c));
            if (cens.empty()) {
                if (!(hh > 0)) return false;
                q = std::max(0.0, yy - a * (yf + t * yg));
            } else {
                newton(&a, nullptr, dir, q);
            }
            A = a, B = t * a;
            return true;
        }
        const double det = ff * gg - fg * fg;
        const bool told = det > 1e-12 * (ff * gg + 1e-300);
        if (told) A = (yf * gg - yg * fg) / det, B = (yg * ff - yf * fg) / det;
        if (cens.empty()) {
            if (told) q = std::max(0.0, yy - A * yf - B * yg);
            return told;
        }
        // The plate and beyond sides each need a return, read or censored.
        bool on_plate = false, beyond_ = false;
        for (const Cens &c : cens) on_plate |= c.F > 0.5, beyond_ |= c.F <= 0.5;
        if (!((ff > 0 || on_plate) && (gg > 0 || beyond_))) return false;
        if (!told || !(A >= 0) || !(B >= 0)) {
            // The side the reads are on starts at their mean; the other at its censored
            // returns' bound, where their probability has a slope (far beyond it, at
            // kStray, it has none).
            const bool reads_on_plate = ff >= gg;
            double bound = 0;
            long nb = 0;
            for (const Cens &c : cens)
                if ((c.F > 0.5) != reads_on_plate) bound += double(c.c), ++nb;
            const double m = n ? std::max(0.0, y / wsum) : double(cens.front().c), other = nb ? bound / double(nb) : m;
            A = reads_on_plate ? m : other, B = reads_on_plate ? other : m;
        }
        newton(&A, &B, nullptr, q);
        return true;
    }
    // Q's value and its derivatives in (A, B).
    void objective(double A, double B, double &q, double g[2], double h[3]) const {
        const double s2 = sigma_rel * sigma_rel;
        q = yy - 2 * (A * yf + B * yg) + A * A * ff + 2 * A * B * fg + B * B * gg;
        g[0] = 2 * (A * ff + B * fg - yf), g[1] = 2 * (A * fg + B * gg - yg);
        h[0] = 2 * ff, h[1] = 2 * fg, h[2] = 2 * gg;
        // A term depends on its (F, c) alone: a step side's clipped returns all read its
        // ceiling, and those further than 8 footprint sigmas from the edge have F exactly 1
        // or 0. The last few (F, c) seen keep their values, reused for the terms that repeat
        // them, each added in its place.
        struct Term {
            float F, c;
            bool counts;
            double log_term, d1, d2;
        };
        constexpr int kKept = 4;
        Term kept[kKept];
        int n_kept = 0, next = 0;
        for (const Cens &c : cens) {
            if (c.how == kLost) continue;   // no term (Sums, above)
            const double F = double(c.F), G = 1 - F;
            const Term *t = nullptr;
            for (int i = 0; i < n_kept; ++i)
                if (kept[i].F == c.F && kept[i].c == c.c) t = &kept[i];
            if (!t) {
                Term fresh{c.F, c.c, false, 0, 0, 0};
                const double mu = A * F + B * G;
                const double sc = sigma_rel * double(c.c) + 1e-12, z = (mu - double(c.c)) / sc;   // at or above c
                fresh.counts = !(z > 8);   // else P = 1 - 6e-16: no term
                if (fresh.counts) {
                    const double P = kStray + (1 - kStray) * 0.5 * std::erfc(-z / std::sqrt(2.0));
                    const double lambda = (1 - kStray) * std::exp(-0.5 * z * z) / std::sqrt(2 * M_PI) / P;
                    fresh.log_term = -2 * s2 * std::log(P);
                    fresh.d1 = -2 * s2 * lambda / sc;                                        // dQ / dmu
                    fresh.d2 = 2 * s2 * std::max(0.0, lambda * (lambda + z)) / (sc * sc);   // its curvature, kept >= 0
                }
                Term *slot = &kept[next];   // the oldest once all are in use
                if (n_kept < kKept) slot = &kept[n_kept++];
                else next = (next + 1) % kKept;
                *slot = fresh;
                t = slot;
            }
            if (!t->counts) continue;
            q += t->log_term;
            g[0] += t->d1 * F, g[1] += t->d1 * G;
            h[0] += t->d2 * F * F, h[1] += t->d2 * F * G, h[2] += t->d2 * G * G;
        }
    }
    // Projected Newton with backtracking, the levels >= 0 (powers): in (A, B), or where `dir`
    // is given in one level a, (A, B) = a dir.
    void newton(double *A, double *B, const double *dir, double &q) const {
        double a = *A, b = dir ? 0.0 : *B, g[2] = {0, 0}, h[3] = {0, 0, 0};
        auto eval = [&](double a_, double b_, double &q_, double *g_, double *h_) {
            if (!dir) return objective(a_, b_, q_, g_, h_);
            double g2[2] = {0, 0}, h2[3] = {0, 0, 0};
            objective(a_ * dir[0], a_ * dir[1], q_, g2, h2);
            g_[0] = dir[0] * g2[0] + dir[1] * g2[1];
            h_[0] = dir[0] * dir[0] * h2[0] + 2 * dir[0] * dir[1] * h2[1] + dir[1] * dir[1] * h2[2];
        };
        eval(a, b, q, g, h);
        for (int it = 0; it < 50; ++it) {
            double da, db = 0;
            if (dir) {
                da = h[0] > 0 ? -g[0] / h[0] : -g[0];
            } else {
                const double ridge = 1e-9 * (h[0] + h[2]) + 1e-300, h0 = h[0] + ridge, h2 = h[2] + ridge, det = h0 * h2 - h[1] * h[1];
                if (!(det > 0)) break;
                da = -(h2 * g[0] - h[1] * g[1]) / det, db = -(h0 * g[1] - h[1] * g[0]) / det;
            }
            // The quadratic model's decrease along the full step, -(g . d) / 2 (the Newton
            // decrement, Boyd & Vandenberghe 2004, sec. 9.5.1): below the tolerance the step
            // cannot gain what the test after a step asks, so it is not evaluated.
            if (-0.5 * (g[0] * da + g[1] * db) <= 1e-10 * (1 + std::abs(q))) break;
            double t = 1, qn = q, an = a, bn = b, gn[2] = {0, 0}, hn[3] = {0, 0, 0};
            for (int back = 0; back < 30; ++back, t *= 0.5) {
                an = std::max(0.0, a + t * da), bn = dir ? 0.0 : std::max(0.0, b + t * db);
                eval(an, bn, qn, gn, hn);
                if (qn <= q) break;
            }
            if (!(qn <= q)) break;
            const bool done = q - qn <= 1e-10 * (1 + std::abs(q));
            a = an, b = bn, q = qn;
            std::copy(gn, gn + 2, g), std::copy(hn, hn + 3, h);
            if (done) break;
        }
        *A = a;
        if (!dir) *B = b;
    }
};

// The share of a footprint of spread s (m/rad) on the plate at x beyond the edge, for a beam of
// the divergence (its 1/e^2 full width, so sigma a quarter of it): Phi(-x / sigma).
double plate_share(double x, double s, double divergence_mrad) {
    const double z = x / (s * divergence_mrad * 1e-3 / 4);
    if (std::abs(z) > 8) return z > 0 ? 0.0 : 1.0;   // erfc(8 / sqrt 2) / 2 = 6e-16
    return 0.5 * std::erfc(z / std::sqrt(2.0));
}

// Whether a step's levels take the tied ratio: a side of its window with fewer than two read
// returns.
bool takes_tie(const Sums &s) { return s.plate_read < 2 || s.beyond_read < 2; }

// Each step's sums for an edge at `edge` (beyond the ROI's end) and one divergence; with
// `only`, those of its steps alone (the others stay empty).
std::vector<Sums> step_sums(const Placed &p, double edge, double divergence, int steps, const std::vector<char> *only = nullptr) {
    std::vector<Sums> s(static_cast<std::size_t>(steps));
    for (int k = 0; k < steps; ++k) {
        s[std::size_t(k)].sigma_rel = p.sigma_rel;
    }
    for (std::size_t i = 0; i < p.x.size(); ++i) {
        const double x = p.x[i] - edge;
        if (std::abs(x) > kWindow_m || (only && !(*only)[std::size_t(p.k[i])])) continue;
        s[std::size_t(p.k[i])].add(plate_share(x, p.s[i], divergence), p.y[i], x, p.cens[i]);
    }
    if (p.tie && !p.tie->empty())
        for (int k = 0; k < steps; ++k)
            if (takes_tie(s[std::size_t(k)])) s[std::size_t(k)].tie = (*p.tie)[std::size_t(k)];
    return s;
}

// Whether `tie` ties this step's levels (step_sums' rule).
bool tie_applies(const Sums &s, const std::vector<double> *tie) { return tie && !tie->empty() && takes_tie(s); }

// A step's sse under `tie`, given its sums without one and their sse.
double sse_under(const Sums &s, double untied_sse, const std::vector<double> *tie, int k) {
    return tie_applies(s, tie) ? s.sse_tied((*tie)[std::size_t(k)]) : untied_sse;
}

// The steps a side can use: both sides of its window populated, and the widest candidate
// beam's footprint (2.5 sigma either side) inside the window.
std::vector<char> usable_steps(const Placed &p, double edge, int steps) {
    std::vector<Sums> s = step_sums(p, edge, 1.0, steps);
    std::vector<double> widest(std::size_t(steps), 0);
    for (std::size_t i = 0; i < p.x.size(); ++i)
        if (std::abs(p.x[i] - edge) <= kWindow_m)
            widest[std::size_t(p.k[i])] = std::max(widest[std::size_t(p.k[i])], 2.5 * p.s[i] * kMaxDivergence * 1e-3 / 4);
    std::vector<char> use(std::size_t(steps), 0);
    for (int k = 0; k < steps; ++k)
        use[std::size_t(k)] = s[std::size_t(k)].n >= 2 && s[std::size_t(k)].plate >= 2 && s[std::size_t(k)].beyond >= 2 && widest[std::size_t(k)] <= kWindow_m;
    return use;
}

struct EdgeScore { double sse = 0, const_sse = 0; int steps = 0; };

EdgeScore score(const Placed &p, double edge, double divergence, const std::vector<char> &use, bool with_const = false) {
    EdgeScore e;
    std::vector<Sums> s = step_sums(p, edge, divergence, int(use.size()), &use);
    for (std::size_t k = 0; k < use.size(); ++k)
        if (use[k]) e.sse += s[k].sse(), e.const_sse += with_const ? s[k].const_sse() : 0.0, ++e.steps;
    return e;
}

// refine()'s positions about an edge: kFine_m apart, kFineHalf_m either side.
std::vector<double> fine_positions(double edge) {
    std::vector<double> xs;
    for (double x = edge - kFineHalf_m; x <= edge + kFineHalf_m + 1e-12; x += kFine_m) xs.push_back(x);
    return xs;
}

std::vector<double> divergence_grid(double datasheet) {
    std::vector<double> d;
    for (int j = 0;; ++j) {
        const double v = datasheet / kBelowDatasheet * std::pow(2.0, double(j) / kPerOctave);
        if (v > kMaxDivergence * (1 + 1e-9)) break;
        d.push_back(v);
    }
    return d;
}

// The best of `values` by `sse`, in parallel.
template <class F>
double argmin(const std::vector<double> &values, const F &sse) {
    std::vector<double> r(values.size());
    #pragma omp parallel for schedule(dynamic)
    for (int i = 0; i < int(values.size()); ++i) r[std::size_t(i)] = sse(values[std::size_t(i)]);
    return values[std::size_t(std::min_element(r.begin(), r.end()) - r.begin())];
}

// The index of the least of n values, r[i] (ties to the first), computed by run(indices)
// for every stride-th index first (and the last), then for those beside the best of them:
// for a function smooth on the scale of the stride. -1 where n is 0.
template <class Run>
int coarse_fine_best(int n, int stride, std::vector<double> &r, const Run &run) {
    r.assign(std::size_t(std::max(n, 0)), std::numeric_limits<double>::quiet_NaN());
    auto best = [&] {
        int b = -1;
        for (int i = 0; i < n; ++i)
            if (!std::isnan(r[std::size_t(i)]) && (b < 0 || r[std::size_t(i)] < r[std::size_t(b)])) b = i;
        return b;
    };
    if (n == 0) return -1;
    std::vector<int> coarse;
    for (int i = 0; i < n; i += stride) coarse.push_back(i);
    if (coarse.back() != n - 1) coarse.push_back(n - 1);
    run(coarse);
    const int c = best();
    std::vector<int> fine;
    for (int d = 1; d < stride; ++d)
        for (int i : {c - d, c + d})
            if (i >= 0 && i < n && std::isnan(r[std::size_t(i)])) fine.push_back(i);
    run(fine);
    return best();
}

// argmin over every stride-th value first, then beside the best (coarse_fine_best), in parallel.
template <class F>
double argmin_coarse_fine(const std::vector<double> &values, int stride, const F &sse) {
    std::vector<double> r;
    const int b = coarse_fine_best(int(values.size()), stride, r, [&](const std::vector<int> &at) {
        #pragma omp parallel for schedule(dynamic)
        for (int i = 0; i < int(at.size()); ++i) r[std::size_t(at[std::size_t(i)])] = sse(values[std::size_t(at[std::size_t(i)])]);
    });
    return values[std::size_t(b)];
}

// One measurement, stage by stage: the readings' levels, the returns beside each side of
// the ROI, the edges, the pose and the tied levels, the table of every step's sse over the
// divergences and positions, and from it the fit, the interval and the held-out gain.
class EdgeFit {
public:
    EdgeFit(const Experiment &experiment, const std::vector<StepPoints> &step_returns, const KnifeEdgeOptions &options)
        : e(experiment), returns(step_returns), o(options), sensor(experiment.sensor), S(int(experiment.steps.size())), g(experiment) {}
    KnifeEdge run();

private:
    using Table = std::vector<std::vector<double>>;
    struct Found { std::size_t side; double edge; std::vector<char> use; double explained; };

    void levels();
    void collect();
    bool find_edges();
    void fit_pose_and_divergence();
    // One geometry and divergence: each found edge's sums at refine()'s positions about it,
    // every used step's, and their sse without a tie. A tie changes only the solve of the
    // steps it applies to, so refine_at() under many ties accumulates the sums once.
    struct FineSums {
        std::vector<std::vector<double>> xs;                    // [edge] positions
        std::vector<std::vector<std::vector<Sums>>> sums;       // [edge][position] per step
        std::vector<std::vector<std::vector<double>>> untied;   // [edge][position] per step (NaN where a tie applies)
    };
    FineSums fine_sums(const Geometry &geo, double divergence) const;
    double refine_at(const FineSums &fs, const std::vector<double> *tie) const;
    std::vector<Table> make_tables(const std::vector<const std::vector<double> *> &ties_list);
    int solve(const Table &tb, const std::vector<double> &w, int only_j, std::vector<int> *pos, double *sse) const;
    void describe_edges(const std::vector<int> &pos);
    void interval();
    void held_out();
    double refine(const Geometry &geo, double divergence, std::vector<double> *where, const std::vector<double> *tie = nullptr) const;
    std::vector<double> ties(double a, double b) const;

    const Experiment &e;
    const std::vector<StepPoints> &returns;
    const KnifeEdgeOptions &o;
    const Sensor &sensor;
    const int S;
    KnifeEdge out;
    std::vector<double> grid;   // the divergences, mrad
    int J = 0, j0 = 0, I = 0;   // divergences, the datasheet's index, fine positions
    float top = 0;              // the brightest reading's power
    double sigma_rel = 0;
    Geometry g;
    std::vector<Side> sides;
    bool lost = false, clipped = false, any_tied = false;
    std::vector<Found> found;
    double divergence = 0, r0 = 0, r1 = 0, mean_angle = 0;
    std::vector<double> centre;
    std::vector<long> n_step;
    Table table;
    std::vector<Table> tables;   // table, then one per kTieShifts where levels are tied
};

KnifeEdge EdgeFit::run() {
    out.datasheet_mrad = e.sensor.beam_divergence_mrad;
    out.offset_deg = o.angle_offset_deg;
    if (returns.size() != e.steps.size()) throw Error(ErrorKind::internal, "knife edge: returns for a different number of steps");
    if (!(out.datasheet_mrad > 0) || out.datasheet_mrad > kMaxDivergence) {
        out.reason = "the datasheet gives no usable beam divergence";
        return out;
    }
    grid = divergence_grid(out.datasheet_mrad);
    J = int(grid.size()), j0 = int(std::lround(std::log2(kBelowDatasheet) * kPerOctave));
    levels();
    collect();
    if (!find_edges()) return out;
    fit_pose_and_divergence();
    // The table: per used edge, step, divergence and fine position, the step's sse.
    I = int(std::lround(2 * kFineHalf_m / kFine_m)) + 1;
    centre.assign(found.size(), 0.0);
    refine(g, divergence, &centre);
    n_step.assign(std::size_t(S), 0);
    // The tied ratio's alternatives for the interval share the table's sums.
    std::vector<std::vector<double>> shifted;
    if (any_tied)
        for (double shift : kTieShifts) shifted.push_back(ties(r0 + shift, r1));
    std::vector<const std::vector<double> *> ties_list = {nullptr};
    for (const auto &t : shifted) ties_list.push_back(&t);
    tables = make_tables(ties_list);
    table = tables.front();
    std::vector<int> pos;
    const std::vector<double> all(std::size_t(S), 1.0);
    out.divergence_mrad = grid[std::size_t(solve(table, all, -1, &pos, nullptr))];
    describe_edges(pos);
    interval();
    held_out();
    out.measured = true;
    return out;
}

// The scan's ceiling, where its brightest reading is a plateau (kPlateau, on any step's side
// below), and the readings' relative spread: each step's robust spread of ln power over its
// returns in the ROI, median over the steps (speckle and the texture; the angle's trend
// across the ROI is small beside them at most steps).
void EdgeFit::levels() {
    std::vector<double> spreads;
    for (const StepPoints &st : returns) {
        std::vector<double> lp;
        for (const SamplePoint &q : st.points) {
            if (!(q.power > 0)) continue;
            top = std::max(top, q.power);
            if (e.roi.contains({q.u, q.v})) lp.push_back(std::log(double(q.power)));
        }
        if (int(lp.size()) < kSpreadMin) continue;
        const double med = median(lp);
        for (double &v : lp) v = std::abs(v - med);
        spreads.push_back(kMadToSigma * median(lp));
    }
    sigma_rel = spreads.empty() ? kSpreadFallback : std::max(1e-3, median(spreads));
}

// The returns beyond each of the ROI's four sides, within the reach the reader keeps, and the
// raster's beams there that returned nothing (lost below the threshold). A raster too large
// to walk (a real scanner's whole field) counts no lost beams.
void EdgeFit::collect() {
    g.set_pose(o.angle_offset_deg, o.tilt_deg);
    for (int axis : {0, 1})
        for (int sign : {-1, 1}) {
            Side sd;
            sd.axis = axis, sd.sign = sign, sd.roi_end = sign > 0 ? e.roi.hi()[axis] : e.roi.lo()[axis], sd.sigma_rel = sigma_rel;
            sides.push_back(std::move(sd));
        }
    const long raster = long(sensor.azimuth.count()) * long(sensor.elevation.count());
    const bool walk = raster > 0 && raster <= kMaxRaster;
    struct Got { float power; glm::vec3 dir; Censor cens; };
    for (int k = 0; k < S; ++k) {
        std::array<std::vector<Got>, 4> got;
        auto add = [&](int beam, float power, Censor cens) {
            const int ia = beam % sensor.azimuth.count(), ie = beam / sensor.azimuth.count();
            const glm::dvec3 dir = sensor.beam_direction(sensor.azimuth.value(ia), sensor.elevation.value(ie));
            for (std::size_t i = 0; i < sides.size(); ++i) {
                Hit h = g.hit(k, dir, sides[i]);
                const double beyond = h.x - sides[i].sign * sides[i].roi_end;
                if (h.along && beyond > -kWindow_m && beyond < e.roi.size[sides[i].axis]) got[i].push_back({power, glm::vec3(dir), cens});
            }
        };
        std::vector<char> echoed(walk ? std::size_t(raster) : 0, 0);
        for (const SamplePoint &q : returns[std::size_t(k)].points) {
            if (q.beam < 0 || !(q.power > 0)) continue;
            if (walk) echoed[std::size_t(q.beam)] = 1;
            add(q.beam, q.power, kRead);
        }
        if (walk) {
            for (std::int32_t b : returns[std::size_t(k)].off_surface)
                if (b >= 0 && b < raster) echoed[std::size_t(b)] = 1;
            for (long b = 0; b < raster; ++b)
                if (!echoed[std::size_t(b)]) add(int(b), 0.0f, kLost);
        }
        for (std::size_t i = 0; i < sides.size(); ++i) {
            Side &sd = sides[i];
            sd.clipped.push_back(0);
            std::vector<float> p;
            for (const Got &q : got[i])
                if (q.cens == kRead) p.push_back(q.power);
            if (p.empty()) continue;
            // A clipped side reads its ceiling on every return it clips, one whole digit
            // (eq. 1: the same power).
            const auto at_top = std::count(p.begin(), p.end(), top);
            sd.clipped.back() = char(at_top >= 3 && double(at_top) >= kPlateau * double(p.size()));
            const float med = median(p);
            for (const Got &q : got[i]) sd.r.push_back({k, q.power / med, q.dir, q.cens, q.cens == kRead && q.power == top});
        }
    }
    lost = std::any_of(sides.begin(), sides.end(), [](const Side &sd) {
        return std::any_of(sd.r.begin(), sd.r.end(), [](const Return &q) { return q.cens == kLost; });
    });
    // A ceiling plateau on any step's side makes every reading at it censored, on all sides.
    clipped = std::any_of(sides.begin(), sides.end(), [](const Side &sd) { return std::count(sd.clipped.begin(), sd.clipped.end(), 1) > 0; });
    out.ceiling_digits = clipped ? sensor.digits(top) : std::numeric_limits<double>::quiet_NaN();
    if (clipped)
        for (Side &sd : sides)
            for (Return &q : sd.r)
                if (q.at_top) q.cens = kClipped;
}

// Each side's edge: the coarse position that explains the most, at twice the datasheet.
// Censored returns are no residuals but probabilities, and one on the wrong side of a wrong
// beam's crossing costs as much as a large residual: there the datasheet's beam, and twice
// and four times it, are tried, and the best taken. False, with the reason, where none
// explains enough.
bool EdgeFit::find_edges() {
    std::vector<double> coarse_beams = {2 * out.datasheet_mrad};
    if (lost || clipped) coarse_beams = {out.datasheet_mrad, 2 * out.datasheet_mrad, std::min(kMaxDivergence, 4 * out.datasheet_mrad)};
    for (std::size_t i = 0; i < sides.size(); ++i) {
        Placed p = place(g, sides[i]);
        const double reach = e.roi.size[sides[i].axis];
        Found best{i, 0, {}, -1};
        std::vector<double> edges;
        for (double edge = kWindow_m / 3; edge < reach - kWindow_m; edge += kCoarse_m) edges.push_back(edge);
        // Each position's share explained per beam, in parallel; then the first best in order.
        const std::size_t nb = coarse_beams.size();
        std::vector<std::vector<char>> uses(edges.size());
        std::vector<double> explained(edges.size() * nb, std::numeric_limits<double>::quiet_NaN());   // NaN: too few steps
        #pragma omp parallel for schedule(dynamic)
        for (int q = 0; q < int(edges.size()); ++q) {
            uses[std::size_t(q)] = usable_steps(p, edges[std::size_t(q)], S);
            for (std::size_t b = 0; b < nb; ++b) {
                EdgeScore sc = score(p, edges[std::size_t(q)], coarse_beams[b], uses[std::size_t(q)], true);
                if (sc.steps < kMinSteps || !(sc.const_sse > 0)) continue;
                explained[std::size_t(q) * nb + b] = 1 - sc.sse / sc.const_sse;
            }
        }
        for (std::size_t q = 0; q < edges.size(); ++q)
            for (std::size_t b = 0; b < nb; ++b)
                if (const double ex = explained[q * nb + b]; !std::isnan(ex) && ex > best.explained) best = {i, edges[q], uses[q], ex};
        if (best.explained >= kMinExplained) found.push_back(best);
    }
    if (!found.empty()) return true;
    out.reason = "no edge of the plate within reach of the ROI explains " + std::to_string(int(100 * kMinExplained)) +
                 "% of the returns' variance across it at " + std::to_string(kMinSteps) + " steps or more";
    if (lost || clipped)
        out.reason += std::string(" (") + (lost ? "the beams lost under the threshold counted for their sides" : "") +
                      (lost && clipped ? ", " : "") + (clipped ? "the readings clipped at the ceiling counted as censored readings" : "") + ")";
    return false;
}

// Every edge refined at one divergence under one geometry: the total sse, and where.
double EdgeFit::refine(const Geometry &geo, double div, std::vector<double> *where, const std::vector<double> *tie) const {
    double total = 0;
    for (std::size_t f = 0; f < found.size(); ++f) {
        Placed p = place(geo, sides[found[f].side]);
        if (tie) p.tie = tie;
        const std::vector<double> xs = fine_positions(found[f].edge);
        // Every kRefineStride-th position, then the finest steps beside the best of them: the
        // sse is smooth over a footprint (a quarter of the datasheet's divergence or more).
        std::vector<double> sse;
        const int b = coarse_fine_best(int(xs.size()), kRefineStride, sse, [&](const std::vector<int> &at) {
            for (int i : at) sse[std::size_t(i)] = score(p, xs[std::size_t(i)], div, found[f].use).sse;
        });
        if (where) (*where)[f] = b >= 0 && sse[std::size_t(b)] < std::numeric_limits<double>::infinity() ? xs[std::size_t(b)] : found[f].edge;
        total += b >= 0 ? sse[std::size_t(b)] : std::numeric_limits<double>::infinity();
    }
    return total;
}

EdgeFit::FineSums EdgeFit::fine_sums(const Geometry &geo, double div) const {
    FineSums fs;
    for (std::size_t f = 0; f < found.size(); ++f) {
        Placed p = place(geo, sides[found[f].side]);
        p.tie = nullptr;
        fs.xs.push_back(fine_positions(found[f].edge));
        auto &sums = fs.sums.emplace_back();
        auto &untied = fs.untied.emplace_back();
        for (double x : fs.xs.back()) {
            sums.push_back(step_sums(p, x, div, S, &found[f].use));
            // Untied sses only where a tie does not apply: refine_at() always has one.
            std::vector<double> u(std::size_t(S), std::numeric_limits<double>::quiet_NaN());
            for (int k = 0; k < S; ++k)
                if (found[f].use[std::size_t(k)] && !takes_tie(sums.back()[std::size_t(k)])) u[std::size_t(k)] = sums.back()[std::size_t(k)].sse();
            untied.push_back(std::move(u));
        }
    }
    return fs;
}

// refine()'s total sse (its `where` not kept) from the sums, under `tie` (not empty).
double EdgeFit::refine_at(const FineSums &fs, const std::vector<double> *tie) const {
    if (!tie || tie->empty()) throw Error(ErrorKind::internal, "knife edge: refine_at without a tie");
    double total = 0;
    for (std::size_t f = 0; f < found.size(); ++f) {
        std::vector<double> sse;
        const int b = coarse_fine_best(int(fs.xs[f].size()), kRefineStride, sse, [&](const std::vector<int> &at) {
            for (int i : at) {
                double acc = 0;   // score()'s sum, step by step in order
                for (int k = 0; k < S; ++k)
                    if (found[f].use[std::size_t(k)])
                        acc += sse_under(fs.sums[f][std::size_t(i)][std::size_t(k)], fs.untied[f][std::size_t(i)][std::size_t(k)], tie, k);
                sse[std::size_t(i)] = acc;
            }
        });
        total += b >= 0 ? sse[std::size_t(b)] : std::numeric_limits<double>::infinity();
    }
    return total;
}

// The tied levels' ratio per step: ln rho = a + b (theta - mean) / 45 deg.
std::vector<double> EdgeFit::ties(double a, double b) const {
    std::vector<double> t(static_cast<std::size_t>(S));
    for (int k = 0; k < S; ++k) t[std::size_t(k)] = std::exp(a + b * (e.steps[std::size_t(k)].angle_deg - mean_angle) / 45.0);
    return t;
}

// The offset, then the tilt, each with the rest held, then the divergence; twice. The offset
// moves the edges across u by u tan(theta) per radian; the tilt puts the plate's rows at
// depths v sin(tilt), which move their hits across u by that times tan(theta), and either
// smears a straight edge into a wide one. Within kPoseHalfDeg of the model's: a sweep that
// moves no edge across the beams leaves them free, and they must not wander.
// Steps where one side of the window reads nothing (every beam there lost, or every reading
// clipped) have that side's level only bounded, and the crossing's one or two read columns
// would let the level absorb it. There the beyond level is tied to the plate's by a ratio
// smooth in the angle, ln rho = r0 + r1 (theta - mean) / 45 deg (both surfaces' returns
// change slowly with it), fitted with the pose and then held.
void EdgeFit::fit_pose_and_divergence() {
    divergence = 2 * out.datasheet_mrad;
    out.offset_deg = o.angle_offset_deg;
    out.tilt_deg = o.tilt_deg;
    auto around = [](double c) {
        std::vector<double> v;
        for (double d = -kPoseHalfDeg; d <= kPoseHalfDeg + 1e-9; d += kPoseStepDeg) v.push_back(c + d);
        return v;
    };
    const std::vector<double> offsets = around(o.angle_offset_deg), tilts = around(o.tilt_deg);
    for (const Found &f : found) {
        const std::vector<Sums> ss = step_sums(place(g, sides[f.side]), f.edge, 2 * out.datasheet_mrad, S);
        for (int k = 0; k < S; ++k)
            any_tied |= f.use[std::size_t(k)] && (ss[std::size_t(k)].plate_read < 2 || ss[std::size_t(k)].beyond_read < 2);
    }
    for (const Step &st : e.steps) mean_angle += st.angle_deg / double(S);
    std::vector<double> r1s;
    for (double v = -kSlopeReach; v <= kSlopeReach + 1e-9; v += kSlopeStep) r1s.push_back(v);
    for (int round = 0; round < (o.fit_pose || any_tied ? 2 : 0); ++round) {
        if (o.fit_pose) {
            out.offset_deg = argmin_coarse_fine(offsets, kPoseStride, [&](double d) {
                Geometry geo(e);
                geo.set_pose(d, out.tilt_deg);
                return refine(geo, divergence, nullptr);
            });
            out.tilt_deg = argmin_coarse_fine(tilts, kPoseStride, [&](double t) {
                Geometry geo(e);
                geo.set_pose(out.offset_deg, t);
                return refine(geo, divergence, nullptr);
            });
            g.set_pose(out.offset_deg, out.tilt_deg);
        }
        if (!any_tied) {
            divergence = argmin(grid, [&](double d) { return refine(g, d, nullptr); });
            continue;
        }
        // The ratio and the divergence trade along a valley (a brighter hidden level wants a
        // narrower beam), so each divergence gets its own best ratio and the pair with the
        // least sse wins; then the slope. The first round takes every other divergence and
        // the ratio by octaves, then Nelder-Mead within an octave of the best; the second the
        // divergences beside the first's and Nelder-Mead within half an octave.
        std::vector<int> js;
        for (int j = 0; j < J; ++j)
            if (round == 0 ? j % 2 == 0 : std::abs(grid[std::size_t(j)] / divergence - 1) < 0.3) js.push_back(j);
        std::vector<double> best_r0(js.size()), best_q(js.size());
        #pragma omp parallel for schedule(dynamic)
        for (int m = 0; m < int(js.size()); ++m) {
            const double d = grid[std::size_t(js[std::size_t(m)])];
            const FineSums fs = fine_sums(g, d);
            auto q_at = [&](double v) {
                const std::vector<double> t = ties(v, r1);
                return refine_at(fs, &t);
            };
            double at = r0, qa = std::numeric_limits<double>::infinity(), half = 0.5 * std::log(2.0);
            if (round == 0) {
                for (double v = -kRatioReach; v <= kRatioReach + 1e-9; v += std::log(2.0))
                    if (const double q = q_at(v); q < qa) qa = q, at = v;
                half = std::log(2.0);
            }
            const Minimum r = nelder_mead([&](const std::vector<double> &v) { return q_at(v[0]); }, {at}, {at - half}, {at + half},
                                          {0.5 * half}, {kRatioTol}, kRatioBudget);
            if (r.f < qa) qa = r.f, at = r.x[0];
            best_r0[std::size_t(m)] = at, best_q[std::size_t(m)] = qa;
        }
        const std::size_t jb = std::size_t(std::min_element(best_q.begin(), best_q.end()) - best_q.begin());
        divergence = grid[std::size_t(js[jb])], r0 = best_r0[jb];
        const FineSums fs = fine_sums(g, divergence);
        r1 = argmin(r1s, [&](double v) {
            const std::vector<double> t = ties(r0, v);
            return refine_at(fs, &t);
        });
        for (Side &sd : sides) sd.tie = ties(r0, r1);
    }
    if (any_tied) out.tie = {true, std::exp(r0), r1};
}

// Per used edge, step, divergence and fine position about the edge's refined centre, the
// step's sse: one table per entry of ties_list (nullptr: the sides' own tie), from the same
// sums; also each step's count of terms (n_step).
std::vector<EdgeFit::Table> EdgeFit::make_tables(const std::vector<const std::vector<double> *> &ties_list) {
    std::vector<Table> tb(ties_list.size(), Table(found.size(), std::vector<double>(std::size_t(S) * J * I, 0.0)));
    for (std::size_t f = 0; f < found.size(); ++f) {
        // Its sums without a tie; each table then applies its own.
        Placed p = place(g, sides[found[f].side]);
        const std::vector<double> *own_tie = p.tie;
        p.tie = nullptr;
        #pragma omp parallel for schedule(dynamic)
        for (int j = 0; j < J; ++j)
            for (int i = 0; i < I; ++i) {
                const std::vector<Sums> s = step_sums(p, centre[f] - kFineHalf_m + i * kFine_m, grid[std::size_t(j)], S, &found[f].use);
                for (int k = 0; k < S; ++k) {
                    if (!found[f].use[std::size_t(k)]) continue;
                    const Sums &q = s[std::size_t(k)];
                    // The untied sse only where a table leaves this step's levels free.
                    double untied = std::numeric_limits<double>::quiet_NaN();
                    for (std::size_t t = 0; t < ties_list.size(); ++t) {
                        const std::vector<double> *tie = ties_list[t] ? ties_list[t] : own_tie;
                        const bool tied = tie_applies(q, tie);
                        if (!tied && std::isnan(untied)) untied = q.sse();
                        tb[t][f][(std::size_t(k) * J + j) * I + i] = tied ? q.sse_tied((*tie)[std::size_t(k)]) : untied;
                    }
                }
            }
        std::vector<Sums> s = step_sums(p, centre[f], grid[std::size_t(j0)], S);
        for (int k = 0; k < S; ++k)
            if (found[f].use[std::size_t(k)]) n_step[std::size_t(k)] += s[std::size_t(k)].count();
    }
    return tb;
}

// The divergence (index) and each edge's position index that minimise the sse, steps
// weighted by w; only_j >= 0 holds the divergence at that index.
int EdgeFit::solve(const Table &tb, const std::vector<double> &w, int only_j, std::vector<int> *pos, double *sse) const {
    double best = std::numeric_limits<double>::infinity();
    int at = only_j;
    const int j_lo = only_j >= 0 ? only_j : 0, j_hi = only_j >= 0 ? only_j + 1 : J;
    // Per edge, every (divergence, position)'s weighted sum over the steps, step by step in
    // order: a table's rows are contiguous per step.
    const std::size_t JI = std::size_t(J) * std::size_t(I);
    std::vector<std::vector<double>> sums(found.size(), std::vector<double>(JI, 0.0));
    for (std::size_t f = 0; f < found.size(); ++f)
        for (int k = 0; k < S; ++k) {
            const double wk = w[std::size_t(k)];
            if (wk == 0) continue;
            const double *row = tb[f].data() + std::size_t(k) * JI;
            double *acc = sums[f].data();
            for (std::size_t q = std::size_t(j_lo) * I; q < std::size_t(j_hi) * I; ++q) acc[q] += wk * row[q];
        }
    for (int j = j_lo; j < j_hi; ++j) {
        double total = 0;
        std::vector<int> where(found.size());
        for (std::size_t f = 0; f < found.size(); ++f) {
            double b = std::numeric_limits<double>::infinity();
            for (int i = 0; i < I; ++i) {
                const double t = sums[f][std::size_t(j) * I + std::size_t(i)];
                if (t < b) b = t, where[f] = i;
            }
            total += b;
        }
        if (total < best) {
            best = total, at = j;
            if (pos) *pos = where;
        }
    }
    if (sse) *sse = best;
    return at;
}

// Each edge at the fit: its place, the contrast, the counts of censored returns, and each
// return's share of the plate, (y - B) / (A - B), in the profile's bins of its offset in
// datasheet footprints.
void EdgeFit::describe_edges(const std::vector<int> &pos) {
    std::vector<double> share_sum(std::size_t(kProfileBins), 0.0), share_n(std::size_t(kProfileBins), 0.0);
    for (std::size_t f = 0; f < found.size(); ++f) {
        const Side &sd = sides[found[f].side];
        KnifeEdgeSide es;
        es.axis = sd.axis == 0 ? "u" : "v";
        es.side = sd.sign;
        es.position_m = sd.roi_end + sd.sign * (centre[f] - kFineHalf_m + pos[f] * kFine_m);
        es.explained = found[f].explained;
        es.steps = int(std::count(found[f].use.begin(), found[f].use.end(), 1));
        Placed p = place(g, sd);
        const double edge = centre[f] - kFineHalf_m + pos[f] * kFine_m;
        std::vector<Sums> s = step_sums(p, edge, out.divergence_mrad, S);
        std::vector<double> c, level_a(std::size_t(S), NAN), level_b(std::size_t(S), NAN);
        for (int k = 0; k < S; ++k) {
            if (!found[f].use[std::size_t(k)]) continue;
            const Sums &q = s[std::size_t(k)];
            es.returns += q.n;
            for (const Cens &cz : q.cens) es.lost += cz.how == kLost, es.clipped += cz.how == kClipped;
            double A, B;
            if (!q.levels(A, B)) continue;
            if (A + B > 0) c.push_back(2 * std::abs(A - B) / (A + B));
            level_a[std::size_t(k)] = A, level_b[std::size_t(k)] = B;
        }
        if (!c.empty()) es.contrast = median(c);
        for (std::size_t i = 0; i < p.x.size(); ++i) {
            const std::size_t k = std::size_t(p.k[i]);
            const double x = p.x[i] - edge, A = level_a[k], B = level_b[k];
            if (!found[f].use[k] || p.cens[i] != kRead || std::abs(x) > kWindow_m || !(std::abs(A - B) > 0.1 * std::abs(A + B))) continue;
            const double z = x / (p.s[i] * out.datasheet_mrad * 1e-3 / 4);
            const int b = int(std::floor((z + kProfileReach) / (2 * kProfileReach) * kProfileBins));
            if (b < 0 || b >= kProfileBins) continue;
            share_sum[std::size_t(b)] += (p.y[i] - B) / (A - B);
            share_n[std::size_t(b)] += 1;
        }
        out.returns += es.returns;
        out.edges.push_back(es);
    }
    for (int b = 0; b < kProfileBins; ++b)
        if (share_n[std::size_t(b)] >= 3) {
            out.profile_z.push_back(-kProfileReach + (b + 0.5) * 2 * kProfileReach / kProfileBins);
            out.profile_share.push_back(share_sum[std::size_t(b)] / share_n[std::size_t(b)]);
        }
}

// Interval: block bootstrap over steps. Where levels are tied, each resample refits the
// ratio too, over kTieShifts about its fit (the slope held): the ratio and the divergence
// trade along a valley, and a ratio held at the full data's fit narrows the interval to the
// grid's one point (test_knife_edge.cpp checks an interval with width).
void EdgeFit::interval() {
    std::mt19937_64 rng(0x6b6e6966ULL);   // fixed: the interval is the same on every run
    const int blocks = (S + kBlock - 1) / kBlock;
    std::uniform_int_distribution<int> pick(0, blocks - 1);
    // The resamples drawn in order, then solved in parallel.
    std::vector<std::vector<double>> weights(std::size_t(kBootstrap), std::vector<double>(std::size_t(S), 0.0));
    for (auto &w : weights)
        for (int q = 0; q < blocks; ++q) {
            const int at = pick(rng);
            for (int k = at * kBlock; k < std::min(S, (at + 1) * kBlock); ++k) w[std::size_t(k)] += 1;
        }
    std::vector<double> d(static_cast<std::size_t>(kBootstrap));
    #pragma omp parallel for schedule(dynamic)
    for (int b = 0; b < kBootstrap; ++b) {
        double best = std::numeric_limits<double>::infinity(), sse = 0;
        int at = 0;
        for (const Table &t : tables)
            if (const int j = solve(t, weights[std::size_t(b)], -1, nullptr, &sse); sse < best) best = sse, at = j;
        d[std::size_t(b)] = grid[std::size_t(at)];
    }
    std::sort(d.begin(), d.end());
    out.lo_mrad = d[std::size_t(0.025 * (kBootstrap - 1))];
    out.hi_mrad = d[std::size_t(0.975 * (kBootstrap - 1))];
}

// Held out: k-fold over steps, interleaved; the datasheet's beam against the fitted one.
void EdgeFit::held_out() {
    double sse_d = 0, sse_m = 0;
    long n = 0;
    for (int fold = 0; fold < o.folds; ++fold) {
        std::vector<double> train(static_cast<std::size_t>(S), 0.0), test(static_cast<std::size_t>(S), 0.0);
        for (int k = 0; k < S; ++k) (k % o.folds == fold ? test : train)[std::size_t(k)] = 1;
        std::vector<int> at_d, at_m;
        solve(table, train, j0, &at_d, nullptr);
        const int jm = solve(table, train, -1, &at_m, nullptr);
        for (std::size_t f = 0; f < found.size(); ++f)
            for (int k = 0; k < S; ++k) {
                if (!test[std::size_t(k)] || !found[f].use[std::size_t(k)]) continue;
                sse_d += table[f][(std::size_t(k) * J + j0) * I + at_d[f]];
                sse_m += table[f][(std::size_t(k) * J + jm) * I + at_m[f]];
            }
        for (int k = 0; k < S; ++k)
            if (test[std::size_t(k)]) n += n_step[std::size_t(k)];
    }
    if (n > 0) {
        out.heldout_rmse_datasheet = std::sqrt(sse_d / double(n));
        out.heldout_rmse_measured = std::sqrt(sse_m / double(n));
        out.gain = out.heldout_rmse_datasheet > 0 ? 1 - out.heldout_rmse_measured / out.heldout_rmse_datasheet : 0;
    }
}

} // namespace

KnifeEdge measure_knife_edge(const Experiment &e, const std::vector<StepPoints> &returns, const KnifeEdgeOptions &o) {
    return EdgeFit(e, returns, o).run();
}

} // namespace fitmat::diagnose
