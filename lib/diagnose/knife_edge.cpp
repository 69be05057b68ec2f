// The knife-edge measurement of the beam (knife_edge.h).
//
//   return     where its beam's central ray meets the surface plane under the model's pose
//              (the raster direction is exact, the range is noisy), x its signed distance
//              beyond the edge, and s the footprint's spread across the edge per radian of
//              beam angle: |d x / d alpha| over the beam's two transverse angles, at that
//              hit. A Gaussian beam of 1/e^2 full angle D has sigma = D / 4 in each angle
//              (as lib/engine/layout.cpp samples it), so to first order the share of its
//              power on the plate is F = Phi(-x / (s D / 4)).
//   window     a step's returns within kWindow_m of the edge: y = A F + B (1 - F), with A
//              and B (plate and beyond, each step its own: both change with the angle)
//              fitted by least squares, y the return's power over its step's median on
//              that side. Steps whose widest candidate footprint (kMaxDivergence) would not
//              fit in the window are left out, and so are steps without returns at least a
//              third of the window from the edge on each side, and steps whose brightest
//              reading is a plateau (a ceiling clips them).
//   edge       found along each of the ROI's four sides, in the reach the reader keeps
//              beyond it: the position whose step function explains the most of the
//              windows' variance; kept where it explains at least kMinExplained of it.
//   fit        the divergence on a log grid (an eighth of an octave) and the edge on a
//              grid of kFine_m, least squares over the steps; the turntable offset and
//              the holder's tilt, which move the edges across the sample with the angle,
//              are searched too (kPoseHalfDeg about the model's) and then held.
//   interval   95% percentile interval of the divergence over kBootstrap resamples of
//              blocks of kBlock consecutive steps (neighbouring steps see the same texture
//              at the edge), the edges refitted in each.
#include <fitmat/diagnose/knife_edge.h>
#include <fitmat/core/error.h>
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

nlohmann::json KnifeEdge::json() const {
    nlohmann::json j = {{"method", "knife edge: the returns across the plate's edges (ISO 11146-3's moving knife edge)"},
                        {"measured", measured},
                        {"datasheet_mrad", datasheet_mrad}};
    if (!measured) {
        j["reason"] = reason;
        return j;
    }
    nlohmann::json edges_j = nlohmann::json::array();
    for (const auto &e : edges)
        edges_j.push_back({{"axis", e.axis}, {"side", e.side}, {"position_m", e.position_m}, {"contrast", e.contrast}, {"steps", e.steps},
                           {"returns", e.returns}, {"explained", e.explained}});
    j.update({{"divergence_mrad", divergence_mrad},
              {"interval_mrad", {lo_mrad, hi_mrad}},
              {"interval", "95%, block bootstrap over steps"},
              {"wider_than_datasheet", wider()},
              {"rule", "wider when the interval's low end exceeds " + std::to_string(kWiderThanDatasheet).substr(0, 4) +
                           " times the datasheet's divergence and the measured beam predicts held-out steps' edge returns better"},
              {"heldout_rmse_datasheet", heldout_rmse_datasheet},
              {"heldout_rmse_measured", heldout_rmse_measured},
              {"gain", gain},
              {"rmse_units", "RMS of the edge windows' power over each step's median beside the edge, held-out steps (k-fold)"},
              {"offset_nuisance_deg", offset_deg},
              {"tilt_nuisance_deg", tilt_deg},
              {"returns", returns},
              {"edges", edges_j},
              {"profile",
               {{"offset_sigmas", profile_z},
                {"plate_share", profile_share},
                {"about", "mean share of the plate, (power - beyond) / (plate - beyond) at each step's fitted levels, of the "
                          "returns across the kept edges, by their offset beyond the edge in sigmas of the datasheet's "
                          "footprint there; a beam of divergence D crosses as Phi(-offset * datasheet / D)"}}}});
    return j;
}

namespace {

constexpr double kWindow_m = 0.015;
constexpr double kMaxDivergence = 16;       // mrad, beam_divergence's range
constexpr int kPerOctave = 8;
constexpr double kBelowDatasheet = 4;        // the grid starts at the datasheet / 4
constexpr double kCoarse_m = 5e-4, kFine_m = 1e-4, kFineHalf_m = 3e-3;
constexpr double kPoseHalfDeg = 3, kPoseStepDeg = 0.1;
constexpr double kMinExplained = 0.8;
constexpr int kMinSteps = 8;
// A step's side is clipped when this share of its returns (and 3 at least) read its one
// brightest value: unclipped readings, with speckle, rarely repeat a digit that often.
constexpr double kPlateau = 0.05;
constexpr int kBootstrap = 400, kBlock = 5;
constexpr double kAngleProbe = 1e-4;         // rad, for the footprint's spread
constexpr double kProfileReach = 24;         // the profile's bins: +-24 datasheet sigmas
constexpr int kProfileBins = 96;

struct Return {
    int k;
    float y;
    glm::vec3 dir;    // unit beam direction in S
};

struct Side {
    int axis, sign;   // edge of coordinate `axis` at the ROI's low (-1) or high (+1) end
    double roi_end;
    std::vector<Return> r;
    std::vector<char> clipped;   // per step: its brightest reading a plateau (kPlateau)
};

struct Hit {
    double x, s;      // beyond the edge coordinate's value (not yet less the edge), spread m/rad
    bool along;       // within the ROI's span along the edge
};

class Geometry {
public:
    explicit Geometry(const Experiment &e) : e_(e) {}

    // The poses turned by a turntable offset, the sample tilted about its own +u axis first
    // (as fit/corrections.cpp applies a holder tilt), deg.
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
        const glm::dvec3 a = glm::normalize(glm::cross(dir, std::abs(dir.z) < 0.9 ? glm::dvec3(0, 0, 1) : glm::dvec3(1, 0, 0)));
        const glm::dvec3 b = glm::cross(dir, a);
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
};

Placed place(const Geometry &g, const Side &side) {
    Placed p;
    for (const Return &q : side.r) {
        Hit h = g.hit(q.k, glm::dvec3(q.dir), side);
        if (!h.along) continue;
        p.x.push_back(h.x - side.sign * side.roi_end);
        p.s.push_back(h.s);
        p.k.push_back(q.k);
        p.y.push_back(q.y);
    }
    return p;
}

// Per-step least squares of y = A F + B (1 - F): sums for the 2 x 2 normal equations.
struct Sums {
    double ff = 0, fg = 0, gg = 0, yf = 0, yg = 0, yy = 0, y = 0;
    long n = 0, plate = 0, beyond = 0;
    void add(double F, double y_, double x) {
        const double G = 1 - F;
        ff += F * F, fg += F * G, gg += G * G, yf += y_ * F, yg += y_ * G, yy += y_ * y_, y += y_;
        ++n;
        if (x < -kWindow_m / 3) ++plate;
        if (x > kWindow_m / 3) ++beyond;
    }
    // The least-squares plate and beyond levels (A, B); false where the two are not told
    // apart (every return on one side).
    bool levels(double &A, double &B) const {
        const double det = ff * gg - fg * fg;
        if (!(det > 1e-12 * (ff * gg + 1e-300))) return false;
        A = (yf * gg - yg * fg) / det, B = (yg * ff - yf * fg) / det;
        return true;
    }
    double sse() const {
        double A, B;
        return levels(A, B) ? std::max(0.0, yy - A * yf - B * yg) : const_sse();
    }
    double const_sse() const { return n ? std::max(0.0, yy - y * y / double(n)) : 0.0; }
};

double plate_share(double x, double s, double divergence_mrad) {
    const double z = x / (s * divergence_mrad * 1e-3 / 4);
    if (std::abs(z) > 8) return z > 0 ? 0.0 : 1.0;   // erfc(8 / sqrt 2) / 2 = 6e-16
    return 0.5 * std::erfc(z / std::sqrt(2.0));
}

// Each step's sums for an edge at `edge` (beyond the ROI's end) and one divergence.
std::vector<Sums> step_sums(const Placed &p, double edge, double divergence, int steps) {
    std::vector<Sums> s(static_cast<std::size_t>(steps));
    for (std::size_t i = 0; i < p.x.size(); ++i) {
        const double x = p.x[i] - edge;
        if (std::abs(x) > kWindow_m) continue;
        s[std::size_t(p.k[i])].add(plate_share(x, p.s[i], divergence), p.y[i], x);
    }
    return s;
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
        use[std::size_t(k)] = s[std::size_t(k)].plate >= 2 && s[std::size_t(k)].beyond >= 2 && widest[std::size_t(k)] <= kWindow_m;
    return use;
}

struct EdgeScore { double sse = 0, const_sse = 0; long n = 0; int steps = 0; };

EdgeScore score(const Placed &p, double edge, double divergence, const std::vector<char> &use) {
    EdgeScore e;
    std::vector<Sums> s = step_sums(p, edge, divergence, int(use.size()));
    for (std::size_t k = 0; k < use.size(); ++k)
        if (use[k]) e.sse += s[k].sse(), e.const_sse += s[k].const_sse(), e.n += s[k].n, ++e.steps;
    return e;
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

} // namespace

KnifeEdge measure_knife_edge(const Experiment &e, const std::vector<StepPoints> &returns, const KnifeEdgeOptions &o) {
    KnifeEdge out;
    out.datasheet_mrad = e.sensor.beam_divergence_mrad;
    out.offset_deg = o.angle_offset_deg;
    const int S = int(e.steps.size());
    const Sensor &sensor = e.sensor;
    if (returns.size() != e.steps.size()) throw Error(ErrorKind::internal, "knife edge: returns for a different number of steps");
    if (!(out.datasheet_mrad > 0) || out.datasheet_mrad > kMaxDivergence) {
        out.reason = "the datasheet gives no usable beam divergence";
        return out;
    }
    const std::vector<double> grid = divergence_grid(out.datasheet_mrad);
    const int J = int(grid.size()), j0 = int(std::lround(std::log2(kBelowDatasheet) * kPerOctave));   // the datasheet's

    // The returns beyond each of the ROI's four sides, within the reach the reader keeps.
    Geometry g(e);
    g.set_pose(o.angle_offset_deg, o.tilt_deg);
    std::vector<Side> sides;
    for (int axis : {0, 1})
        for (int sign : {-1, 1}) sides.push_back({axis, sign, sign > 0 ? e.roi.hi()[axis] : e.roi.lo()[axis], {}});
    for (int k = 0; k < S; ++k) {
        std::array<std::vector<std::pair<float, glm::vec3>>, 4> got;
        for (const SamplePoint &q : returns[std::size_t(k)].points) {
            if (q.beam < 0 || !(q.power > 0)) continue;
            const int ia = q.beam % sensor.azimuth.count(), ie = q.beam / sensor.azimuth.count();
            const glm::dvec3 dir = sensor.beam_direction(sensor.azimuth.value(ia), sensor.elevation.value(ie));
            for (std::size_t i = 0; i < sides.size(); ++i) {
                Hit h = g.hit(k, dir, sides[i]);
                const double beyond = h.x - sides[i].sign * sides[i].roi_end;
                if (h.along && beyond > -kWindow_m && beyond < e.roi.size[sides[i].axis]) got[i].push_back({q.power, glm::vec3(dir)});
            }
        }
        for (std::size_t i = 0; i < sides.size(); ++i) {
            sides[i].clipped.push_back(0);
            if (got[i].empty()) continue;
            std::vector<float> p;
            for (auto &[w, d] : got[i]) p.push_back(w);
            // A clipped side reads its ceiling on every return it clips, one whole digit
            // (eq. 1: the same power): such a step's crossing is flattened where the plate
            // is brightest, and sharpened, so it is left out.
            const float top = *std::max_element(p.begin(), p.end());
            const auto at_top = std::count(p.begin(), p.end(), top);
            sides[i].clipped.back() = char(at_top >= 3 && double(at_top) >= kPlateau * double(p.size()));
            std::nth_element(p.begin(), p.begin() + std::ptrdiff_t(p.size() / 2), p.end());
            const float med = p[p.size() / 2];
            for (auto &[w, d] : got[i]) sides[i].r.push_back({k, w / med, d});
        }
    }

    // Each side's edge: the coarse position that explains the most, at twice the datasheet.
    struct Found { std::size_t side; double edge; std::vector<char> use; double explained; };
    std::vector<Found> found;
    for (std::size_t i = 0; i < sides.size(); ++i) {
        Placed p = place(g, sides[i]);
        const double reach = e.roi.size[sides[i].axis];
        Found best{i, 0, {}, -1};
        for (double edge = kWindow_m / 3; edge < reach - kWindow_m; edge += kCoarse_m) {
            std::vector<char> use = usable_steps(p, edge, S);
            for (int k = 0; k < S; ++k)
                if (sides[i].clipped[std::size_t(k)]) use[std::size_t(k)] = 0;
            EdgeScore sc = score(p, edge, 2 * out.datasheet_mrad, use);
            if (sc.steps < kMinSteps || !(sc.const_sse > 0)) continue;
            const double ex = 1 - sc.sse / sc.const_sse;
            if (ex > best.explained) best = {i, edge, use, ex};
        }
        if (best.explained >= kMinExplained) found.push_back(best);
    }
    if (found.empty()) {
        out.reason = "no edge of the plate within reach of the ROI explains " + std::to_string(int(100 * kMinExplained)) +
                     "% of the returns' variance across it at " + std::to_string(kMinSteps) + " steps or more";
        long clipped = 0, seen = 0;
        for (const Side &sd : sides)
            for (int k = 0; k < S; ++k) {
                clipped += sd.clipped[std::size_t(k)];
                seen += std::any_of(sd.r.begin(), sd.r.end(), [k](const Return &q) { return q.k == k; });
            }
        if (clipped > 0)
            out.reason += " (the readings beside the edges are clipped, a plateau at their brightest value, at " + std::to_string(clipped) +
                          " of " + std::to_string(seen) + " steps' sides)";
        return out;
    }

    // Every edge refined at one divergence under one geometry: the total sse, and where.
    auto refine = [&](const Geometry &geo, double divergence, std::vector<double> *where) {
        double total = 0;
        for (std::size_t f = 0; f < found.size(); ++f) {
            Placed p = place(geo, sides[found[f].side]);
            double best = std::numeric_limits<double>::infinity(), at = found[f].edge;
            for (double x = found[f].edge - kFineHalf_m; x <= found[f].edge + kFineHalf_m + 1e-12; x += kFine_m) {
                const double sse = score(p, x, divergence, found[f].use).sse;
                if (sse < best) best = sse, at = x;
            }
            if (where) (*where)[f] = at;
            total += best;
        }
        return total;
    };
    // The best of `values` by `sse`, in parallel.
    auto argmin = [](const std::vector<double> &values, const auto &sse) {
        std::vector<double> r(values.size());
        #pragma omp parallel for schedule(dynamic)
        for (int i = 0; i < int(values.size()); ++i) r[std::size_t(i)] = sse(values[std::size_t(i)]);
        return values[std::size_t(std::min_element(r.begin(), r.end()) - r.begin())];
    };
    double divergence = 2 * out.datasheet_mrad;
    // The offset, then the tilt, each with the rest held, then the divergence; twice. The
    // offset moves the edges across u by u tan(theta) per radian; the tilt puts the plate's
    // rows at depths v sin(tilt), which move their hits across u by that times tan(theta), and
    // either smears a straight edge into a wide one. Within kPoseHalfDeg of the model's: a
    // sweep that moves no edge across the beams leaves them free, and they must not wander.
    out.offset_deg = o.angle_offset_deg;
    out.tilt_deg = o.tilt_deg;
    auto around = [](double centre) {
        std::vector<double> v;
        for (double d = -kPoseHalfDeg; d <= kPoseHalfDeg + 1e-9; d += kPoseStepDeg) v.push_back(centre + d);
        return v;
    };
    const std::vector<double> offsets = around(o.angle_offset_deg), tilts = around(o.tilt_deg);
    for (int round = 0; round < (o.fit_pose ? 2 : 0); ++round) {
        out.offset_deg = argmin(offsets, [&](double d) {
            Geometry geo(e);
            geo.set_pose(d, out.tilt_deg);
            return refine(geo, divergence, nullptr);
        });
        out.tilt_deg = argmin(tilts, [&](double t) {
            Geometry geo(e);
            geo.set_pose(out.offset_deg, t);
            return refine(geo, divergence, nullptr);
        });
        g.set_pose(out.offset_deg, out.tilt_deg);
        divergence = argmin(grid, [&](double d) { return refine(g, d, nullptr); });
    }

    // The table: per used edge, step, divergence and fine position, the step's sse.
    const int I = int(std::lround(2 * kFineHalf_m / kFine_m)) + 1;
    std::vector<double> centre(found.size());
    refine(g, divergence, &centre);
    std::vector<std::vector<double>> table(found.size(), std::vector<double>(std::size_t(S) * J * I, 0.0));
    std::vector<long> n_step(std::size_t(S), 0);
    for (std::size_t f = 0; f < found.size(); ++f) {
        Placed p = place(g, sides[found[f].side]);
        #pragma omp parallel for schedule(dynamic)
        for (int j = 0; j < J; ++j)
            for (int i = 0; i < I; ++i) {
                std::vector<Sums> s = step_sums(p, centre[f] - kFineHalf_m + i * kFine_m, grid[std::size_t(j)], S);
                for (int k = 0; k < S; ++k)
                    if (found[f].use[std::size_t(k)]) table[f][(std::size_t(k) * J + j) * I + i] = s[std::size_t(k)].sse();
            }
        std::vector<Sums> s = step_sums(p, centre[f], grid[std::size_t(j0)], S);
        for (int k = 0; k < S; ++k)
            if (found[f].use[std::size_t(k)]) n_step[std::size_t(k)] += s[std::size_t(k)].n;
    }
    // The divergence (index) and each edge's position index that minimise the weighted sse.
    auto solve = [&](const std::vector<double> &w, int only_j, std::vector<int> *pos, double *sse) {
        double best = std::numeric_limits<double>::infinity();
        int at = only_j;
        for (int j = (only_j >= 0 ? only_j : 0); j < (only_j >= 0 ? only_j + 1 : J); ++j) {
            double total = 0;
            std::vector<int> where(found.size());
            for (std::size_t f = 0; f < found.size(); ++f) {
                double b = std::numeric_limits<double>::infinity();
                for (int i = 0; i < I; ++i) {
                    double t = 0;
                    for (int k = 0; k < S; ++k)
                        if (w[std::size_t(k)] != 0) t += w[std::size_t(k)] * table[f][(std::size_t(k) * J + j) * I + i];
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
    };
    std::vector<double> all(std::size_t(S), 1.0), share_sum(std::size_t(kProfileBins), 0.0), share_n(std::size_t(kProfileBins), 0.0);
    std::vector<int> pos;
    const int jhat = solve(all, -1, &pos, nullptr);
    out.divergence_mrad = grid[std::size_t(jhat)];
    for (std::size_t f = 0; f < found.size(); ++f) {
        const Side &sd = sides[found[f].side];
        KnifeEdgeSide es;
        es.axis = sd.axis == 0 ? "u" : "v";
        es.side = sd.sign;
        es.position_m = sd.roi_end + sd.sign * (centre[f] - kFineHalf_m + pos[f] * kFine_m);
        es.explained = found[f].explained;
        es.steps = int(std::count(found[f].use.begin(), found[f].use.end(), 1));
        // The contrast at the fit, and each return's share of the plate, (y - B) / (A - B),
        // in the profile's bins of its offset in datasheet footprints.
        Placed p = place(g, sd);
        const double edge = centre[f] - kFineHalf_m + pos[f] * kFine_m;
        std::vector<Sums> s = step_sums(p, edge, out.divergence_mrad, S);
        std::vector<double> c, level_a(std::size_t(S), NAN), level_b(std::size_t(S), NAN);
        for (int k = 0; k < S; ++k) {
            if (!found[f].use[std::size_t(k)]) continue;
            const Sums &q = s[std::size_t(k)];
            es.returns += q.n;
            double A, B;
            if (!q.levels(A, B)) continue;
            if (A + B > 0) c.push_back(2 * std::abs(A - B) / (A + B));
            level_a[std::size_t(k)] = A, level_b[std::size_t(k)] = B;
        }
        if (!c.empty()) {
            std::nth_element(c.begin(), c.begin() + std::ptrdiff_t(c.size() / 2), c.end());
            es.contrast = c[c.size() / 2];
        }
        for (std::size_t i = 0; i < p.x.size(); ++i) {
            const std::size_t k = std::size_t(p.k[i]);
            const double x = p.x[i] - edge, A = level_a[k], B = level_b[k];
            if (!found[f].use[k] || std::abs(x) > kWindow_m || !(std::abs(A - B) > 0.1 * std::abs(A + B))) continue;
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

    // Interval: block bootstrap over steps.
    {
        std::mt19937_64 rng(0x6b6e6966ULL);   // fixed: the interval is the same on every run
        const int blocks = (S + kBlock - 1) / kBlock;
        std::uniform_int_distribution<int> pick(0, blocks - 1);
        std::vector<double> d;
        for (int b = 0; b < kBootstrap; ++b) {
            std::vector<double> w(std::size_t(S), 0.0);
            for (int q = 0; q < blocks; ++q) {
                const int at = pick(rng);
                for (int k = at * kBlock; k < std::min(S, (at + 1) * kBlock); ++k) w[std::size_t(k)] += 1;
            }
            d.push_back(grid[std::size_t(solve(w, -1, nullptr, nullptr))]);
        }
        std::sort(d.begin(), d.end());
        out.lo_mrad = d[std::size_t(0.025 * (kBootstrap - 1))];
        out.hi_mrad = d[std::size_t(0.975 * (kBootstrap - 1))];
    }

    // Held out: k-fold over steps, interleaved.
    {
        double sse_d = 0, sse_m = 0;
        long n = 0;
        for (int fold = 0; fold < o.folds; ++fold) {
            std::vector<double> train(static_cast<std::size_t>(S), 0.0), test(static_cast<std::size_t>(S), 0.0);
            for (int k = 0; k < S; ++k) (k % o.folds == fold ? test : train)[std::size_t(k)] = 1;
            std::vector<int> at_d, at_m;
            solve(train, j0, &at_d, nullptr);
            const int jm = solve(train, -1, &at_m, nullptr);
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
    out.measured = true;
    return out;
}

} // namespace fitmat::diagnose
