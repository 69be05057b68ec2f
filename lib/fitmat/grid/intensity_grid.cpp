#include <fitmat/grid/intensity_grid.h>

#include <glm/geometric.hpp>
#include <glm/trigonometric.hpp>
#include <glm/matrix.hpp>

#include <algorithm>
#include <glm/gtc/matrix_inverse.hpp>

namespace fitmat {

int step_limit(const std::vector<double> &roi_missing) {
    for (size_t s = 0; s < roi_missing.size(); ++s)
        if (!(roi_missing[s] <= kStepLimitMissingFraction)) return static_cast<int>(s); // NaN counts as missing
    return static_cast<int>(roi_missing.size());
}

glm::dvec3 optical_centre_in_sample(const Step &step) {
    return glm::dvec3(glm::affineInverse(step.sample_to_sensor) * glm::dvec4(0, 0, 0, 1));
}

double incidence_angle_deg(glm::dvec3 o, glm::dvec2 uv) {
    glm::dvec3 to = o - glm::dvec3(uv, 0.0);
    double c = to.z / glm::length(to);
    return glm::degrees(std::acos(std::clamp(c, -1.0, 1.0)));
}

void for_each_window_beam(const GridSpec &g, const Experiment &e, const Step &step,
                          const std::function<void(int, const int *, int)> &visit) {
    const Sensor &s = e.sensor;
    int na = s.azimuth.count(), ne = s.elevation.count();
    glm::dvec2 t = g.spacing(), lo = g.roi.lo();
    glm::dmat3 to_sample = glm::transpose(glm::dmat3(step.sample_to_sensor));
    glm::dvec3 o = optical_centre_in_sample(step);
    for (int ie = 0; ie < ne; ++ie)
        for (int ia = 0; ia < na; ++ia) {
            glm::dvec3 d = to_sample * s.beam_direction(s.azimuth.value(ia), s.elevation.value(ie));
            if (d.z >= 0) continue;               // travels away from the front face
            double r = -o.z / d.z;
            if (r <= 0) continue;
            glm::dvec2 hit(o.x + r * d.x, o.y + r * d.y);
            if (!g.roi.contains(hit)) continue;
            int ju[2], iv[2], windows[4], n = 0;
            int nu = GridSpec::window_indices(hit.x, lo.x, t.x, g.n, ju);
            int nv = GridSpec::window_indices(hit.y, lo.y, t.y, g.n, iv);
            for (int a = 0; a < nv; ++a)
                for (int b = 0; b < nu; ++b) windows[n++] = iv[a] * g.n + ju[b];
            visit(ie * na + ia, windows, n);
        }
}

std::vector<char> returned_beams(const GridSpec &g, const Sensor &s, const StepPoints &sp) {
    std::vector<char> returned(static_cast<size_t>(s.azimuth.count()) * s.elevation.count(), 0);
    glm::dvec2 t = g.spacing(), lo = g.roi.lo();
    for (const auto &p : sp.points)
        if (p.beam >= 0 && p.u >= lo.x - t.x && p.u <= g.roi.hi().x + t.x && p.v >= lo.y - t.y && p.v <= g.roi.hi().y + t.y)
            returned[std::size_t(p.beam)] = 1;
    return returned;
}

namespace {

// Eq. 2-3 accumulators of one grid cell.
struct CellSum {
    double w = 0, wp = 0;               // sum of weights, weighted power
    double w2 = 0, w2p = 0, w2p2 = 0;   // squared weights: the mean's standard error
    double ws = 0, wsp = 0, wsp2 = 0;   // unit weights: the returns' spread
    double exact_p = 0;                 // power of coincident points
    std::int32_t exact = 0, hits = 0;
    std::int32_t expected = 0, missing = 0;
};

void accumulate_points(const GridSpec &g, const StepPoints &sp, const std::vector<char> &left_out, std::vector<CellSum> &cells) {
    glm::dvec2 lo = g.roi.lo(), t = g.spacing();
    for (const auto &p : sp.points) {
        if (!g.roi.contains({p.u, p.v})) continue;
        if (p.beam >= 0 && std::size_t(p.beam) < left_out.size() && left_out[std::size_t(p.beam)]) continue;
        int ju[2], iv[2];
        int nu = GridSpec::window_indices(p.u, lo.x, t.x, g.n, ju);
        int nv = GridSpec::window_indices(p.v, lo.y, t.y, g.n, iv);
        for (int a = 0; a < nv; ++a)
            for (int b = 0; b < nu; ++b) {
                glm::dvec2 c = g.position(iv[a], ju[b]);
                double du = p.u - c.x, dv = p.v - c.y;
                double d2 = du * du + dv * dv;
                CellSum &cs = cells[iv[a] * g.n + ju[b]];
                ++cs.hits;
                cs.ws += 1;
                cs.wsp += p.power;
                cs.wsp2 += p.power * p.power;
                if (d2 < kCoincidentDistance * kCoincidentDistance) {
                    ++cs.exact;
                    cs.exact_p += p.power;
                } else {
                    double w = 1.0 / (d2 * d2);   // eq. 3: 1 / |p_i - p_grid|^4
                    cs.w += w;
                    cs.wp += w * p.power;
                    cs.w2 += w * w;
                    cs.w2p += w * w * p.power;
                    cs.w2p2 += w * w * p.power * p.power;
                }
            }
    }
}

// Counts, per cell and over the ROI, the beams whose central ray hits the window and
// how many of them brought no return. Returns {expected, missing} over the ROI.
std::pair<int, int> count_missing(const GridSpec &g, const Experiment &e, const Step &step, const StepPoints &sp,
                                  std::vector<CellSum> &cells) {
    const std::vector<char> returned = returned_beams(g, e.sensor, sp);
    int roi_expected = 0, roi_missing = 0;
    for_each_window_beam(g, e, step, [&](int beam, const int *windows, int count) {
        bool miss = !returned[beam];
        ++roi_expected;
        roi_missing += miss;
        for (int w = 0; w < count; ++w) {
            CellSum &cs = cells[windows[w]];
            ++cs.expected;
            cs.missing += miss;
        }
    });
    return {roi_expected, roi_missing};
}

} // namespace

GridSet compute_grids(const Dataset &d, int n, const std::vector<std::vector<char>> &left_out) {
    GridSet gs;
    gs.spec = make_grid_spec(d.experiment.roi, n);
    const int S = static_cast<int>(d.steps.size()), C = gs.cells();
    gs.power.assign(size_t(S) * C, kNoValue);
    gs.theta_deg.assign(size_t(S) * C, kNoValue);
    gs.hits.assign(size_t(S) * C, 0);
    gs.missing_fraction.assign(size_t(S) * C, kNoValue);
    gs.power_se.assign(size_t(S) * C, kNoValue);
    gs.power_spread.assign(size_t(S) * C, kNoValue);
    gs.effective_returns.assign(size_t(S) * C, kNoValue);
    gs.window_beams.assign(size_t(S) * C, 0);
    gs.roi_missing_fraction.assign(S, kNoValue);
    for (int s = 0; s < S; ++s) {
        const Step &step = d.experiment.steps[s];
        gs.angle_deg.push_back(step.angle_deg);
        gs.time_s.push_back(step.time_s);
        std::vector<CellSum> cells(C);
        static const std::vector<char> none;
        accumulate_points(gs.spec, d.steps[s], std::size_t(s) < left_out.size() ? left_out[std::size_t(s)] : none, cells);
        auto [expected, missing] = count_missing(gs.spec, d.experiment, step, d.steps[s], cells);
        gs.roi_missing_fraction[s] = expected > 0 ? double(missing) / expected : 1.0;
        glm::dvec3 o = optical_centre_in_sample(step);
        for (int i = 0; i < n; ++i)
            for (int j = 0; j < n; ++j) {
                int k = i * n + j;
                const CellSum &c = cells[k];
                size_t at = gs.at(s, k);
                if (c.exact > 0) gs.power[at] = c.exact_p / c.exact;
                else if (c.w > 0) {
                    // Standard error of the weighted mean of eq. 2 from the returns' own
                    // scatter about it: sqrt(sum w^2 (p - mean)^2) / sum w.
                    double m = c.wp / c.w;
                    gs.power[at] = m;
                    gs.effective_returns[at] = c.w * c.w / c.w2;
                    if (c.hits > 1)
                        gs.power_se[at] = std::sqrt(std::max(0.0, c.w2p2 - 2 * m * c.w2p + m * m * c.w2)) / c.w;
                }
                if (c.hits > 1) {
                    double mean = c.wsp / c.ws;
                    gs.power_spread[at] = std::sqrt(std::max(0.0, c.wsp2 / c.ws - mean * mean) * c.ws / (c.ws - 1)) / mean;
                }
                gs.window_beams[at] = c.expected;
                gs.hits[at] = c.hits;
                gs.theta_deg[at] = incidence_angle_deg(o, gs.spec.position(i, j));
                if (c.expected > 0) gs.missing_fraction[at] = double(c.missing) / c.expected;
            }
    }
    gs.step_limit = step_limit(gs.roi_missing_fraction);
    return gs;
}

} // namespace fitmat
