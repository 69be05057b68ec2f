#include <fitmat/diagnose/problem.h>
#include <fitmat/core/error.h>
#include <fitmat/core/stats.h>
#include <fitmat/engine/kernel.h>

#include <glm/gtc/matrix_inverse.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

namespace fitmat::diagnose {

namespace {

constexpr std::size_t kLayoutCache = 16;
// The albedo is a field sampled bilinearly between the cells' centres, as MDL samples a
// texture between texel centres (../shared/MDL.md), on material cells this many to a grid
// cell along each axis (1.25 mm at 16 x 16 over 80 mm, about the datasheet footprint). A
// per-cell constant was a staircase: a sample's texture varies within a cell, the beams'
// hits cross it as the holder turns, and a wider beam, smoothing the staircase's steps,
// then fits texture as if it were the beam.
constexpr int kAlbedoSubdivision = 4;
// Range terms: returns up to this nominal incidence, and a step with at least this many
// of them. Beyond 70 deg a footprint's depth, R tan(theta) times the divergence (2.7 mm a
// mrad at 1 m and 70 deg, 5.7 mm at 80 deg), is as large as the datasheet's range noise, and
// where a return's range sits in it depends on how the receiver weighs the footprint, which
// the model does not know.
constexpr double kRangeMaxIncidenceDeg = 70;
constexpr int kRangeMinReturns = 20;
// At most this many of a step's returns are read for range terms, evenly strided: ten times
// what the paper's raster puts in the ROI (about 400), so that a cloud near the caps (docs/limits.md,
// "Limits") adds tens of MB and not its own size again for each cached geometry.
constexpr std::size_t kRangeMaxPerStep = 4096;
// A return further than this many sigmas from its step's own plane is left out, and a
// residual counts at most 5 sigma: a return off the plate's plane (a mount in front of it,
// an edge's mixed return) must not outweigh the rest of its step. 3 sigma leaves out 0.27 %
// of normal noise, the same for every model.
constexpr double kRangeOutlier = 3;
// The mixed returns' plane (Problem::mixed_beams) is refitted until the points it keeps
// stop changing, at most this many times.
constexpr int kMixedPlanePasses = 8;
constexpr double kRangeMaxZ2 = 25;
// The median of chi^2 with one degree of freedom.
constexpr double kMedianChi2One = 0.45494;

bool used(const std::vector<char> &mask, int k) { return mask.empty() || mask[std::size_t(k)]; }

// A step's own plane n = a + b u + c v in the nominal sample frame, by least squares
// (normal equations), then again without the points beyond kRangeOutlier of its noise: a
// point that far off its step's own plane is not the plate's. A point's distance from the
// plane along its ray is its distance along n over cos(theta). `in` comes back with the
// points kept; `sigma` is 0 where fewer than kRangeMinReturns points fit it.
RangePlane fit_step_plane(const std::vector<glm::dvec3> &p, const std::vector<double> &cos_t, std::vector<char> &in) {
    in.assign(p.size(), 1);
    RangePlane pl;
    for (int pass = 0; pass < 2 && int(p.size()) >= kRangeMinReturns; ++pass) {
        cv::Mat A = cv::Mat::zeros(3, 3, CV_64F), b = cv::Mat::zeros(3, 1, CV_64F), x;
        for (std::size_t i = 0; i < p.size(); ++i) {
            if (!in[i]) continue;
            const double row[3] = {1, p[i].x, p[i].y};
            for (int r = 0; r < 3; ++r) {
                b.at<double>(r) += row[r] * p[i].z;
                for (int c = 0; c < 3; ++c) A.at<double>(r, c) += row[r] * row[c];
            }
        }
        if (!cv::solve(A, b, x, cv::DECOMP_CHOLESKY)) return {};
        pl.a = x.at<double>(0);
        pl.b = x.at<double>(1);
        pl.c = x.at<double>(2);
        std::vector<double> kept;
        for (std::size_t i = 0; i < p.size(); ++i)
            if (in[i]) kept.push_back(pl.along_ray(p[i], cos_t[i]));
        pl.sigma = kMadToSigma * median(kept);
        for (std::size_t i = 0; i < p.size(); ++i) in[i] = char(pl.along_ray(p[i], cos_t[i]) <= kRangeOutlier * pl.sigma);
    }
    if (int(std::count(in.begin(), in.end(), 1)) < kRangeMinReturns || !(pl.sigma > 0)) return {};
    return pl;
}

// Where a step's returns sit: each in the sample frame, with the cosine of its ray's
// incidence on the nominal plane and where that ray meets it.
struct PlaneReturn {
    glm::dvec3 x;
    double cos_t;
    glm::dvec2 uv;
};

// A return seen from the optical centre o; false for a ray that never meets the plane.
bool plane_return(const SamplePoint &q, const glm::dvec3 &o, PlaneReturn &out) {
    const glm::dvec3 x(q.u, q.v, q.n), d = glm::normalize(x - o);
    if (!(d.z < 0)) return false;
    const double t = -o.z / d.z;
    out = {x, -d.z, {o.x + t * d.x, o.y + t * d.y}};
    return true;
}

} // namespace

Problem::Problem(const Dataset &d, int grid, Engine &engine, SimOptions simulation)
    : experiment_(d.experiment), reading_sensor_(d.experiment.sensor), ref_(compute_grids(d, grid)), engine_(engine), simulation_(simulation), returns_(d.steps) {
    simulation_.material_subdivision = kAlbedoSubdivision;
    // The model works in the engine's digits (Sensor::engine_sensor): the readings
    // themselves for an exponential law.
    experiment_.sensor = reading_sensor_.engine_sensor();
    const int S = ref_.steps(), C = ref_.cells(), L = ref_.step_limit;
    if (L < 3) fail_input(d.folder, "fewer than 3 steps before the step limit: nothing to diagnose");
    // The mixed returns (mixed_beams, from the range terms' plate plane) are left out of
    // every term on both sides: of the reference grids' power here, of the model's grids
    // through its layouts, and of the missing fractions below. The missing fractions and
    // the step limit of the reader's grids stay as the reader counts them.
    range_terms();
    std::vector<std::vector<char>> &mixed = simulation_.left_out_beams;
    mixed.resize(std::size_t(S));
    for (int k = 0; k < S; ++k) mixed[std::size_t(k)] = mixed_beams(k);
    {
        GridSet kept = compute_grids(d, grid, mixed);
        ref_.power = std::move(kept.power);
        ref_.hits = std::move(kept.hits);
        ref_.power_se = std::move(kept.power_se);
        ref_.power_spread = std::move(kept.power_spread);
        ref_.effective_returns = std::move(kept.effective_returns);
    }
    // Within: the returns' relative spread, pooled, away from the brightest readings
    // (returns clipped at a ceiling do not spread; 20 digits is ten times the reading's
    // rounding and under two speckle sigmas).
    double brightest = 0;
    for (int k = 0; k < L; ++k)
        for (int c = 0; c < C; ++c)
            if (std::isfinite(ref_.power[ref_.at(k, c)])) brightest = std::max(brightest, ref_.power[ref_.at(k, c)]);
    const double plateau = brightest / experiment_.sensor.power(20) * experiment_.sensor.power(0);
    std::vector<double> spread;
    for (int k = 0; k < L; ++k)
        for (int c = 0; c < C; ++c)
            if (std::isfinite(ref_.power_spread[ref_.at(k, c)]) && ref_.power[ref_.at(k, c)] < plateau)
                spread.push_back(ref_.power_spread[ref_.at(k, c)]);
    noise_.return_spread = median(spread);
    if (!std::isfinite(noise_.return_spread) || noise_.return_spread <= 0) noise_.return_spread = 0.05;
    std::vector<double> var(std::size_t(S) * C, kNoValue);
    std::vector<char> clipped(var.size(), 0);
    for (int k = 0; k < L; ++k)
        for (int c = 0; c < C; ++c) {
            std::size_t at = ref_.at(k, c);
            double m = ref_.power[at];
            if (!(std::isfinite(m) && m > 0)) continue;
            if (m >= plateau) clipped[at] = 1;
            double neff = std::isfinite(ref_.effective_returns[at]) ? ref_.effective_returns[at] : std::max(1, ref_.hits[at]);
            var[at] = std::pow(noise_.return_spread * m, 2) / std::max(1.0, neff);
        }
    // Across: second differences over neighbouring steps.
    std::vector<double> ratio;
    for (int k = 1; k + 1 < L; ++k)
        for (int c = 0; c < C; ++c) {
            std::size_t a = ref_.at(k - 1, c), b = ref_.at(k, c), e = ref_.at(k + 1, c);
            if (!(std::isfinite(var[a]) && std::isfinite(var[b]) && std::isfinite(var[e]))) continue;
            if (clipped[a] || clipped[b] || clipped[e]) continue;
            double d2 = ref_.power[b] - 0.5 * (ref_.power[a] + ref_.power[e]);
            ratio.push_back(d2 * d2 / (var[b] + 0.25 * (var[a] + var[e])));
        }
    double s2 = median(ratio) / kMedianChi2One;
    noise_.step_scale = std::isfinite(s2) ? std::clamp(std::sqrt(s2), 0.25, 20.0) : 1.0;
    noise_.sigma.assign(var.size(), kNoValue);
    // Floor: a digit's rounding, ln(base) / sqrt(12) relative (eq. 1).
    const double quantum = std::log(experiment_.sensor.power_base) / std::sqrt(12.0);
    for (std::size_t i = 0; i < var.size(); ++i)
        if (std::isfinite(var[i]))
            noise_.sigma[i] = std::max(noise_.step_scale * std::sqrt(var[i]), quantum * ref_.power[i]);

    // The reader's window beams, per (step, cell), from the nominal poses, less the mixed
    // returns (mixed_beams), and the share of them that brought no return as the reader
    // counts it (FORMAT.md's missing fraction).
    nominal_begin_.assign(std::size_t(S) * C + 1, 0);
    missing_.assign(std::size_t(S) * C, kNoValue);
    {
        std::vector<std::vector<std::int32_t>> rows(std::size_t(S) * C);
        for (int k = 0; k < S; ++k) {
            const std::vector<char> &left_out = mixed[std::size_t(k)], returned = returned_beams(ref_.spec, experiment_.sensor, returns_[std::size_t(k)]);
            std::vector<int> lost(std::size_t(C), 0);
            for_each_window_beam(ref_.spec, experiment_, experiment_.steps[std::size_t(k)], [&](int beam, const int *w, int n) {
                if (left_out[std::size_t(beam)]) return;
                for (int q = 0; q < n; ++q) {
                    rows[std::size_t(k) * C + std::size_t(w[q])].push_back(beam);
                    lost[std::size_t(w[q])] += !returned[std::size_t(beam)];
                }
            });
            for (int c = 0; c < C; ++c)
                if (const std::size_t r = std::size_t(k) * C + std::size_t(c); !rows[r].empty()) missing_[r] = double(lost[std::size_t(c)]) / double(rows[r].size());
        }
        for (std::size_t r = 0; r < rows.size(); ++r) {
            nominal_beam_.insert(nominal_beam_.end(), rows[r].begin(), rows[r].end());
            nominal_begin_[r + 1] = std::uint32_t(nominal_beam_.size());
        }
    }
    evidence_.min_digits = 1e30;
    evidence_.max_digits = -1e30;
    for (int k = 0; k < L; ++k)
        for (int c = 0; c < C; ++c) {
            double p = ref_.power[ref_.at(k, c)];
            if (!(std::isfinite(p) && p > 0)) continue;
            double dg = experiment_.sensor.digits(p);
            evidence_.min_digits = std::min(evidence_.min_digits, dg);
            evidence_.max_digits = std::max(evidence_.max_digits, dg);
        }
    if (evidence_.max_digits < evidence_.min_digits) fail_input(d.folder, "no grid position has a return before the step limit");
    evidence_.max_return_digits = -1e30;
    for (int k = 0; k < L; ++k)
        for (const SamplePoint &q : returns_[std::size_t(k)].points)
            if (q.power > 0) evidence_.max_return_digits = std::max(evidence_.max_return_digits, experiment_.sensor.digits(q.power));
    // The returns on the top reading (within half a reading, in the readings' own digits).
    const double top = reading_sensor_.digits(experiment_.sensor.power(evidence_.max_return_digits));
    evidence_.half_reading = evidence_.max_return_digits - reading_sensor_.engine_digits(top - 0.5);
    // And those on the five readings just below it, in the sensor's own digits: a clipping
    // sensor's plateau stands out of them (effects/saturation.cpp).
    evidence_.max_return_count = 0;
    long below = 0;
    for (int k = 0; k < L; ++k)
        for (const SamplePoint &q : returns_[std::size_t(k)].points) {
            if (!(q.power > 0)) continue;
            evidence_.max_return_count += experiment_.sensor.digits(q.power) > evidence_.max_return_digits - evidence_.half_reading;
            const double r = reading_sensor_.digits(q.power);
            below += r > top - 5.5 && r <= top - 0.5;
        }
    evidence_.below_top_count = double(below) / 5.0;
    evidence_.datasheet_max_digits = experiment_.sensor.max_digits;
    evidence_.lowest_reading_digits = reading_sensor_.engine_digits(0.0);
    if (!std::isfinite(evidence_.lowest_reading_digits)) evidence_.lowest_reading_digits = reading_sensor_.engine_digits(0.5);
    evidence_.ln_base = std::log(experiment_.sensor.power_base);
    evidence_.datasheet_divergence_mrad = experiment_.sensor.beam_divergence_mrad;
    evidence_.cell_m = ref_.spec.spacing().x;
}

std::vector<char> Problem::mixed_beams(int k) const {
    const Sensor &s = experiment_.sensor;
    std::vector<char> mixed(std::size_t(s.azimuth.count()) * std::size_t(s.elevation.count()), 0);
    const StepPoints &sp = returns_[std::size_t(k)];
    for (std::int32_t b : sp.off_surface)
        if (b >= 0 && std::size_t(b) < mixed.size()) mixed[std::size_t(b)] = 1;
    // The step's returns whose rays meet the ROI, at every angle.
    const glm::dvec3 o(glm::affineInverse(experiment_.steps[std::size_t(k)].sample_to_sensor) * glm::dvec4(0, 0, 0, 1));
    std::vector<glm::dvec3> p;
    std::vector<double> cos_t;
    const std::size_t stride = std::max<std::size_t>(1, (sp.points.size() + kRangeMaxPerStep - 1) / kRangeMaxPerStep);
    for (std::size_t i = 0; i < sp.points.size(); i += stride) {
        PlaneReturn r;
        if (!plane_return(sp.points[i], o, r) || !ref_.spec.roi.contains(r.uv)) continue;
        p.push_back(r.x);
        cos_t.push_back(r.cos_t);
    }
    if (!(plate_plane_.sigma > 0)) return mixed;
    // The plate's plane with the step's own offset along n (a range bias moves a step's
    // returns along their rays): the mean of its returns' offsets within kRangeOutlier of
    // the plane, from the plate's, until the returns it keeps stop changing. Its slopes
    // stay the plate's: a grazing step whose returns lie in two columns of the raster, one
    // of them mixed, has a tilted plane through both.
    RangePlane plane = plate_plane_;
    std::vector<char> in(p.size(), 0);
    for (int pass = 0; pass < kMixedPlanePasses; ++pass) {
        double sum = 0;
        int n = 0;
        bool changed = false;
        for (std::size_t i = 0; i < p.size(); ++i) {
            const char keep = char(plane.along_ray(p[i], cos_t[i]) <= kRangeOutlier * plane.sigma);
            changed |= keep != in[i];
            in[i] = keep;
            if (keep) sum += p[i].z - plate_plane_.b * p[i].x - plate_plane_.c * p[i].y, ++n;
        }
        if (!changed || n == 0) break;
        plane.a = sum / n;
    }
    for (const SamplePoint &q : sp.points) {
        PlaneReturn r;
        if (q.beam >= 0 && std::size_t(q.beam) < mixed.size() && plane_return(q, o, r) &&
            plane.along_ray(r.x, r.cos_t) > kRangeOutlier * plane.sigma)
            mixed[std::size_t(q.beam)] = 1;
    }
    return mixed;
}

void Problem::range_terms() {
    // The range terms: every return inside the ROI up to kRangeMaxIncidenceDeg, where the
    // reader's nominal pose puts it. Each step's noise comes from its returns' scatter about
    // their own plane, fitted by least squares (normal equations of n = a + b u + c v):
    // a point's distance from the plane along its ray is the plane distance over cos(theta).
    const int S = steps();
    const double max_cos = std::cos(glm::radians(kRangeMaxIncidenceDeg));
    noise_.range_sigma.assign(std::size_t(S), kNoValue);
    range_begin_.assign(std::size_t(S) + 1, 0);
    std::vector<double> pooled;
    std::vector<RangePlane> slopes;
    for (int k = 0; k < S; ++k) {
        const glm::dmat4 &pose = experiment_.steps[std::size_t(k)].sample_to_sensor;
        const glm::dvec3 o(glm::affineInverse(pose) * glm::dvec4(0, 0, 0, 1));
        std::vector<glm::dvec3> p;
        std::vector<double> cos_t;
        std::vector<glm::vec2> uv;
        const std::vector<SamplePoint> &all = returns_[std::size_t(k)].points;
        const std::size_t stride = (all.size() + kRangeMaxPerStep - 1) / kRangeMaxPerStep;
        for (std::size_t i = 0; i < all.size(); i += std::max<std::size_t>(1, stride)) {
            // Chosen by where the ray meets the nominal plane, which the range noise does not
            // move: chosen by the point's own (u, v), which the noise moves along the ray
            // (by sin(theta) of it), a return pushed in across one edge and out across the
            // other correlates its range error with u, and the plane tilts by
            // 3 sigma_r^2 sin(theta) cos(theta) / L^2 radians (half-width L).
            PlaneReturn r;
            if (!plane_return(all[i], o, r) || !ref_.spec.roi.contains(r.uv) || r.cos_t < max_cos) continue;
            p.push_back(r.x);
            uv.emplace_back(r.uv);
            cos_t.push_back(r.cos_t);
        }
        // The returns off their step's own plane are left out (fit_step_plane). On a
        // sweep about the horizontal axis, the clamps on the plate's top and bottom edges,
        // 6 mm proud, stand in front of the ROI's edge from about 30 deg; their returns lie
        // within the reader's surface tolerance, and kept, they bias the range terms' fit of a
        // tilt.
        std::vector<char> in;
        const RangePlane plane = fit_step_plane(p, cos_t, in);
        const double sg = plane.sigma;
        if (int(std::count(in.begin(), in.end(), 1)) >= kRangeMinReturns && sg > 0) {
            noise_.range_sigma[std::size_t(k)] = sg;
            pooled.push_back(sg);
            slopes.push_back(plane);
            for (std::size_t i = 0; i < p.size(); ++i)
                if (in[i]) {
                    range_x_.push_back(glm::vec3(pose * glm::dvec4(p[i], 1)));
                    range_uv_.push_back(uv[i]);
                }
        }
        range_begin_[std::size_t(k) + 1] = std::uint32_t(range_x_.size());
    }
    noise_.range_sigma_median = median(pooled);
    // The pose's error is one rigid motion of the sample in its frame, so every step's
    // plane is the same one: its median over the steps.
    if (!slopes.empty()) {
        std::vector<double> a, b, c;
        for (const RangePlane &q : slopes) a.push_back(q.a), b.push_back(q.b), c.push_back(q.c);
        plate_plane_ = {median(a), median(b), median(c), noise_.range_sigma_median};
    }
}

std::shared_ptr<const Problem::Geometry> Problem::geometry(const Model &m) {
    const auto key = std::make_tuple(m.offset_deg, m.tilt_deg, m.divergence_mrad);
    {
        std::lock_guard lock(layouts_mutex_);
        if (auto it = layouts_.find(key); it != layouts_.end()) return it->second;
    }
    // Built outside the lock: two threads that need the same new geometry build it twice
    // (the same), and the first one stored is kept.
    auto built = std::make_shared<const Geometry>(build_geometry(m));
    std::lock_guard lock(layouts_mutex_);
    if (auto it = layouts_.find(key); it != layouts_.end()) return it->second;
    if (layouts_.size() >= kLayoutCache) {
        layouts_.erase(order_.front());
        order_.erase(order_.begin());
    }
    order_.push_back(key);
    return layouts_.emplace(key, std::move(built)).first->second;
}

Problem::Geometry Problem::build_geometry(const Model &m) const {
    Geometry g;
    g.layout = std::make_shared<Layout>(make_layout(experiment_, ref_.spec, m.simulation(simulation_)));
    const Layout &L = *g.layout;
    const GridSpec &spec = ref_.spec;
    const glm::dvec2 t = spec.spacing(), lo = spec.roi.lo() - t, hi = spec.roi.hi() + t;
    std::vector<int> hit_cell(nominal_beam_.size(), -1);
    const int C = cells();
    for (int k = 0; k < steps(); ++k) {
        glm::dmat4 to_sample(L.sensor_to_sample[std::size_t(k)]);
        glm::dvec3 o(to_sample * glm::dvec4(0, 0, 0, 1));
        for (std::uint32_t e = nominal_begin_[std::size_t(k) * C]; e < nominal_begin_[std::size_t(k + 1) * C]; ++e) {
            glm::dvec3 d = glm::dmat3(to_sample) * glm::dvec3(L.raster[std::size_t(nominal_beam_[e])]);
            if (d.z >= 0) continue;
            double r = -o.z / d.z;
            glm::dvec2 uv(o.x + r * d.x, o.y + r * d.y);
            if (r <= 0 || uv.x < lo.x || uv.y < lo.y || uv.x > hi.x || uv.y > hi.y) continue;
            int j = std::clamp(int(std::lround((uv.x - spec.roi.lo().x) / t.x - 0.5)), 0, spec.n - 1);
            int i = std::clamp(int(std::lround((uv.y - spec.roi.lo().y) / t.y - 0.5)), 0, spec.n - 1);
            hit_cell[e] = i * spec.n + j;
        }
    }
    const std::size_t windows = nominal_begin_.size() - 1;
    g.run_begin.assign(windows + 1, 0);
    for (std::size_t w = 0; w < windows; ++w) {
        for (std::uint32_t e = nominal_begin_[w]; e < nominal_begin_[w + 1]; ++e) {
            if (e > nominal_begin_[w] && g.hit_runs.back().cell == hit_cell[e]) ++g.hit_runs.back().beams;
            else g.hit_runs.push_back({hit_cell[e], 1});
        }
        g.run_begin[w + 1] = std::uint32_t(g.hit_runs.size());
    }
    // Range residuals: the measured range of each return against the range at which its
    // ray meets this geometry's plane, less the step's median (a range bias per step, which
    // no candidate describes), m; score() divides by the step's range noise.
    g.range_residual.assign(range_x_.size(), 0.0f);
    for (int k = 0; k < steps(); ++k) {
        const std::uint32_t a = range_begin_[std::size_t(k)], b = range_begin_[std::size_t(k) + 1];
        if (a == b) continue;
        const glm::dmat4 to_sample(L.sensor_to_sample[std::size_t(k)]);
        const glm::dvec3 o(to_sample * glm::dvec4(0, 0, 0, 1));
        std::vector<double> e(b - a);
        for (std::uint32_t i = a; i < b; ++i) {
            const glm::dvec3 x(range_x_[i]);
            const double r = glm::length(x);
            const glm::dvec3 d = glm::dmat3(to_sample) * (x / r);
            e[i - a] = d.z < 0 ? r + o.z / d.z : 1.0;   // 1 m: a ray that misses the plane (capped)
        }
        const double bias = median(e);
        for (std::uint32_t i = a; i < b; ++i) g.range_residual[i] = float(e[i - a] - bias);
    }
    g.range_z2.assign(range_x_.size(), 0.0f);
    g.range_chi2_step.assign(std::size_t(steps()), 0.0);
    for (int k = 0; k < steps(); ++k) {
        const double rs = noise_.range_sigma[std::size_t(k)];
        double sum = 0;
        for (std::uint32_t i = range_begin_[std::size_t(k)]; i < range_begin_[std::size_t(k) + 1]; ++i) {
            g.range_z2[i] = float(std::min(kRangeMaxZ2, std::pow(g.range_residual[i] / rs, 2)));
            sum += g.range_z2[i];
        }
        g.range_chi2_step[std::size_t(k)] = sum;
    }
    return g;
}

float albedo_field(const std::vector<float> &albedo, int n, int k, FactorTable &t) {
    double mean = 0;
    for (float a : albedo) mean += a;
    mean /= double(albedo.size());
    float value = float(std::clamp(mean, 1e-6, 1.0));
    const int m = n * k;
    t.cells = m * m;
    t.rows = 1;
    t.values.resize(std::size_t(t.cells));
    // Per material row (or column, the same): the two cells' centres it lies between and
    // the weight of the second.
    struct Tap { int a, b; double w; };
    std::vector<Tap> taps(static_cast<std::size_t>(m));
    for (int f = 0; f < m; ++f) {
        const double x = std::clamp((f + 0.5) / k - 0.5, 0.0, double(n - 1));
        const int a = std::min(int(x), n - 1);
        taps[std::size_t(f)] = {a, std::min(a + 1, n - 1), x - a};
    }
    auto at = [&](int i, int j) { return double(albedo[std::size_t(i * n + j)]); };
    for (int fi = 0; fi < m; ++fi) {
        const Tap &y = taps[std::size_t(fi)];
        for (int fj = 0; fj < m; ++fj) {
            const Tap &x = taps[std::size_t(fj)];
            const double v = (at(y.a, x.a) * (1 - x.w) + at(y.a, x.b) * x.w) * (1 - y.w) + (at(y.b, x.a) * (1 - x.w) + at(y.b, x.b) * x.w) * y.w;
            t.values[std::size_t(fi * m + fj)] = float(v / value);
        }
    }
    return value;
}

bool Problem::nonlinear(const Model &m) const {
    return m.has_threshold() || m.ceiling_digits < experiment_.sensor.max_digits;
}

SimGrids Problem::simulate(const Model &m, const std::vector<float> &albedo) {
    FactorTable t;
    ParamSet p = m.params(albedo_field(albedo, ref_.spec.n, kAlbedoSubdivision, t));
    ++simulations_;
    return engine_.simulate(*geometry(m)->layout, {&p, 1}, &t);
}

std::vector<Problem::RangeResidual> Problem::range_residuals(const Model &m) {
    const auto g = geometry(m);
    std::vector<RangeResidual> r(range_x_.size());
    for (std::size_t i = 0; i < r.size(); ++i) r[i] = {range_uv_[i].x, range_uv_[i].y, g->range_residual[i]};
    return r;
}

std::vector<double> Problem::profile(const SimGrids &g, int p, const Model &m, const std::vector<char> &fit) const {
    const int C = ref_.cells(), L = ref_.step_limit;
    // Only where the model's receiver is linear: the reading clear of its ceiling and every
    // return detected, so that scaling the albedo scales what the grids see.
    const double clip = experiment_.sensor.power(m.ceiling_digits - 3 * std::max(1.0, m.noise_digits));
    // A cell none of whose windows the model expects to return (nearly) every beam, the
    // dimmest beside a threshold, is profiled on the steps where it expects at least half of
    // them: approximately, since the threshold is not linear there, but the model is then
    // simulated again with that albedo and scored as it is. Otherwise the cell kept the
    // albedo it came in with, and a fit's chi^2 depended on the path to it: a candidate that
    // changes nothing could gain by refitting the threshold from another albedo.
    constexpr float kAllDetected = 0.02f, kMostDetected = 0.5f;
    std::vector<double> r(std::size_t(C), 1.0);
    #pragma omp parallel for schedule(static)
    for (int c = 0; c < C; ++c)
        for (float missing : {kAllDetected, kMostDetected}) {
            double a = 0, b = 0;
            for (int k = 0; k < L; ++k) {
                if (!used(fit, k)) continue;
                std::size_t at = ref_.at(k, c), gi = g.at(p, k, c);
                double sg = noise_.sigma[at], s = g.power[gi];
                if (!std::isfinite(sg) || !(std::isfinite(s) && s > 0) || s > clip || !(g.missing[gi] < missing)) continue;
                a += s * s / (sg * sg);
                b += ref_.power[at] * s / (sg * sg);
            }
            if (a > 0) {
                r[std::size_t(c)] = std::clamp(b / a, 0.02, 50.0);
                break;
            }
        }
    return r;
}

double Problem::neighbour_power(const SimGrids &g, int p, int k, int c, const std::vector<double> &r) const {
    // Where the beams lie further apart on the sample than a window is wide (at grazing
    // incidence), whether a return lands in a window is decided by the range noise: a cell
    // can hold a return that none of the model's range samples puts there. That return came
    // from a beam that hit beside the window, so the model's reading there is that of the
    // nearest cells it expects returns in (each with its own albedo), not zero. Zero only
    // where the model expects no return anywhere in the step.
    const int n = ref_.spec.n, i = c / n, j = c % n;
    for (int ring = 1; ring < n; ++ring) {
        double sum = 0;
        int count = 0;
        for (int a = std::max(0, i - ring); a <= std::min(n - 1, i + ring); ++a)
            for (int b = std::max(0, j - ring); b <= std::min(n - 1, j + ring); ++b) {
                if (std::max(std::abs(a - i), std::abs(b - j)) != ring) continue;
                const int q = a * n + b;
                const double s = g.power[g.at(p, k, q)];
                if (!(std::isfinite(s) && s > 0)) continue;
                sum += s * r[std::size_t(q)];
                ++count;
            }
        if (count > 0) return sum / count;
    }
    return 0.0;
}

void Problem::score(const SimGrids &g, int p, const Geometry &geo, const std::vector<double> &r, const std::vector<char> &use,
                    bool keep_terms, Score &out) const {
    const int S = ref_.steps(), C = ref_.cells(), L = ref_.step_limit;
    // First, in parallel over the steps, each window's model power and expected missing
    // share (the range terms are the geometry's); then the sums, in the one order of the
    // loops below, so that a score is the same whatever the threads.
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::vector<double> model(std::size_t(S) * std::size_t(C), nan), missing(model.size(), nan);
    #pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < S; ++k) {
        if (!used(use, k)) continue;
        for (int c = 0; c < C; ++c) {
            const std::size_t at = ref_.at(k, c), gi = g.at(p, k, c), kc = std::size_t(k) * std::size_t(C) + std::size_t(c);
            if (k < L && std::isfinite(noise_.sigma[at])) {
                const double sv = g.power[gi];
                model[kc] = std::isfinite(sv) && sv > 0 ? sv * r[std::size_t(c)] : neighbour_power(g, p, k, c, r);
            }
            // The missing fraction as the reader counts it: of the beams its nominal poses
            // put in this window, the share the model expects no return from (no hit near
            // the ROI under the model's geometry, or not detected where it lands). Every
            // window the data has beams for counts, so every model is scored on the same terms.
            const std::uint32_t e0 = nominal_begin_[kc], e1 = nominal_begin_[kc + 1];
            if (std::isfinite(missing_[at]) && e1 > e0) {
                double lost = 0;
                for (std::uint32_t q = geo.run_begin[kc]; q < geo.run_begin[kc + 1]; ++q) {
                    const Geometry::HitRun &run = geo.hit_runs[q];
                    const double miss = run.cell < 0 ? 1.0 : double(g.missing[g.at(p, k, run.cell)]);
                    lost += std::isfinite(miss) ? run.beams * miss : 0.0;
                }
                missing[kc] = lost / double(e1 - e0);
            }
        }
    }
    // The sums carried on from the Score's own in locals, in the same order: as its members,
    // each was reloaded after every store to its terms.
    double chi2_power = out.chi2_power, chi2_missing = out.chi2_missing, chi2_range = out.chi2_range, rel_sq = out.rel_sq;
    long n_power = out.n_power, n_missing = out.n_missing, n_range = out.n_range;
    std::vector<float> &terms = out.terms;
    for (int k = 0; k < S; ++k) {
        if (!used(use, k)) continue;
        for (int c = 0; c < C; ++c) {
            const std::size_t at = ref_.at(k, c), kc = std::size_t(k) * std::size_t(C) + std::size_t(c);
            if (k < L && std::isfinite(noise_.sigma[at])) {   // the first pass's power-term windows
                const double sv = model[kc], m = ref_.power[at], z = (m - sv) / noise_.sigma[at];
                chi2_power += z * z;
                if (keep_terms) terms.push_back(float(z * z));
                rel_sq += (m - sv) * (m - sv) / (m * m);
                ++n_power;
            }
            if (!std::isnan(missing[kc])) {
                const double mo = missing_[at], ms = missing[kc];
                const int n = int(nominal_begin_[kc + 1] - nominal_begin_[kc]);
                const double mbar = 0.5 * (mo + ms);
                const double v = std::max(mbar * (1 - mbar), 1.0 / n) / n;   // binomial, floored at one beam
                chi2_missing += (mo - ms) * (mo - ms) / v;
                if (keep_terms) terms.push_back(float((mo - ms) * (mo - ms) / v));
                ++n_missing;
            }
        }
        const std::uint32_t r0 = range_begin_[std::size_t(k)], r1 = range_begin_[std::size_t(k) + 1];
        chi2_range += geo.range_chi2_step[std::size_t(k)];
        n_range += long(r1 - r0);
        if (keep_terms)
            for (std::uint32_t i = r0; i < r1; ++i) terms.insert(terms.end(), std::size_t(kTermsPerIndependentValue), geo.range_z2[i]);
    }
    out.chi2_power = chi2_power, out.chi2_missing = chi2_missing, out.chi2_range = chi2_range, out.rel_sq = rel_sq;
    out.n_power = n_power, out.n_missing = n_missing, out.n_range = n_range;
}

std::vector<Score> Problem::evaluate(std::span<const Model> models, const std::vector<float> &albedo, const std::vector<char> &fit,
                                     const std::vector<char> &use, bool keep_terms) {
    if (int(albedo.size()) != cells()) throw Error(ErrorKind::internal, "diagnosis: albedo has the wrong size");
    std::vector<Score> out(models.size());
    FactorTable t;
    float value = albedo_field(albedo, ref_.spec.n, kAlbedoSubdivision, t);
    std::vector<char> done(models.size(), 0);
    for (std::size_t i = 0; i < models.size(); ++i) {
        if (done[i]) continue;
        std::vector<std::size_t> group;
        std::vector<ParamSet> params;
        for (std::size_t j = i; j < models.size(); ++j)
            if (!done[j] && models[j].same_geometry(models[i])) {
                group.push_back(j);
                params.push_back(models[j].params(value));
                done[j] = 1;
            }
        const auto held = geometry(models[i]);
        const Geometry &geo = *held;
        simulations_ += long(params.size());
        SimGrids g = engine_.simulate(*geo.layout, params, &t);
        std::vector<std::vector<double>> r(group.size());
        #pragma omp parallel for schedule(dynamic)
        for (int q = 0; q < int(group.size()); ++q) r[std::size_t(q)] = profile(g, q, models[group[std::size_t(q)]], fit);
        // A linear receiver: each window is scored at its own cell's least-squares scale of
        // the field it was simulated with, whatever albedo the model came in with (a lobe's
        // trial from a diffuse baseline's albedo, scored on a field simulated again from one
        // profile step, can stall on the wrong base). A threshold or a
        // ceiling inside the data's range: the model is simulated again with its profiled
        // albedo and scored as it is.
        std::vector<SimGrids> again(group.size());
        for (std::size_t q = 0; q < group.size(); ++q) {
            const Model &m = models[group[q]];
            std::vector<float> a = albedo;
            for (int c = 0; c < cells(); ++c) a[std::size_t(c)] *= float(r[q][std::size_t(c)]);
            out[group[q]].albedo = a;
            if (!nonlinear(m)) continue;
            FactorTable tq;
            ParamSet pq = m.params(albedo_field(a, ref_.spec.n, kAlbedoSubdivision, tq));
            ++simulations_;
            again[q] = engine_.simulate(*geo.layout, {&pq, 1}, &tq);
            std::fill(r[q].begin(), r[q].end(), 1.0);
        }
        #pragma omp parallel for schedule(dynamic)
        for (int q = 0; q < int(group.size()); ++q) {
            const bool redo = !again[std::size_t(q)].power.empty();
            score(redo ? again[std::size_t(q)] : g, redo ? 0 : q, geo, r[std::size_t(q)], use, keep_terms, out[group[std::size_t(q)]]);
        }
    }
    return out;
}

namespace {
// The free shape's rows: four per degree, as a measured_factor of 360 rows reads them
// (texel centres at (j + 0.5) / 4 deg, bilinear between them, held beyond the outer ones).
constexpr int kShapeRows = 360;
// Rounds of the free shape's fit: each simulates the model, profiles each cell's albedo,
// and moves every row of s by its least-squares scale. The update of row j from the
// windows whose mean incidence lies near it is exact at its fixed point (data = model), and
// on the null scans of the measured shapes (grid 8) the held-out chi^2 changed by under
// 0.1 % from the fourth round to the sixth.
constexpr int kShapeRounds = 4;
// Rounds of a linear receiver's free shape before those beside a threshold (free_shape_fold).
constexpr int kShapeWarmRounds = 3;
// A window enters s's update while the model expects to lose less than this share of its
// beams. Beside a threshold the survivors' mean is not linear in s, but the multiplicative
// update's fixed point is still model = data; leaving out every window short of all its beams
// (the profile's rule) left the rows at the vanishing angle unfitted, and the free shape
// there too poor to judge a threshold or what a threshold hides.
constexpr float kShapeMostLost = 0.9f;

// Fold f of `folds` over the steps, interleaved (step k in fold k mod folds): the steps it is
// fitted on, and its own.
std::pair<std::vector<char>, std::vector<char>> fold_masks(int steps, int folds, int f) {
    const std::size_t n = static_cast<std::size_t>(steps);
    std::vector<char> train(n), test(n);
    for (int k = 0; k < steps; ++k) {
        test[std::size_t(k)] = char(k % folds == f);
        train[std::size_t(k)] = char(!test[std::size_t(k)]);
    }
    return {std::move(train), std::move(test)};
}

// A linear receiver (no threshold, no ceiling) and a Lambertian base of unit tint:
// what the factor table alone makes of the rays.
ParamSet shape_params(const Model &m) {
    Model lin = m;
    lin.family = kernel::FM_DIFFUSE_FUJII;
    lin.roughness = 0;
    lin.lobe_family = kernel::FM_NO_LOBE;
    lin.lobe_weight = 0;
    ParamSet p = lin.params(1.0f);
    return p;
}
} // namespace

std::vector<float> Problem::mean_incidence(const Model &m) {
    // The grids are linear in the factor table: with a table that reads theta (deg) at
    // every texel centre, over one that reads 1, each window's ratio is the power-weighted
    // mean of theta over its rays (bilinear lookups are exact on a linear function).
    ParamSet p = shape_params(m);
    p.threshold_digits = -1e30f;
    p.threshold_sigma_digits = 0;
    p.speckle_shift_digits = 0;
    p.ceiling_digits = 1e30f;
    const auto held = geometry(m);
    const Geometry &geo = *held;
    const int cells = geo.layout->material_cells();
    FactorTable ones, theta;
    ones.cells = theta.cells = cells;
    ones.rows = theta.rows = kShapeRows;
    ones.cell_scale.assign(std::size_t(cells), 1.0);
    theta.cell_scale = ones.cell_scale;
    ones.row_scale.assign(kShapeRows, 1.0);
    for (int j = 0; j < kShapeRows; ++j) theta.row_scale.push_back((j + 0.5) * 90.0 / kShapeRows);
    simulations_ += 2;
    const SimGrids a = engine_.simulate(*geo.layout, {&p, 1}, &ones);
    const SimGrids b = engine_.simulate(*geo.layout, {&p, 1}, &theta);
    std::vector<float> out(a.power.size(), std::numeric_limits<float>::quiet_NaN());
    for (std::size_t i = 0; i < out.size(); ++i)
        if (std::isfinite(a.power[i]) && a.power[i] > 0) out[i] = b.power[i] / a.power[i];
    return out;
}

namespace {
// The free shape's factor table: the albedo field times s, separable (each texel
// float(field x value x s_j)).
FactorTable shape_table(const std::vector<float> &albedo, int n, const std::vector<double> &s) {
    FactorTable field, t;
    const float value = albedo_field(albedo, n, kAlbedoSubdivision, field);
    t.cells = field.cells;
    t.rows = kShapeRows;
    t.cell_scale.resize(std::size_t(t.cells));
    for (int c = 0; c < t.cells; ++c) t.cell_scale[std::size_t(c)] = double(field.values[std::size_t(c)]) * value;
    t.row_scale = s;
    return t;
}
} // namespace

SimGrids Problem::free_shape_start(const Model &m, const std::vector<float> &albedo) {
    if (m.has_threshold()) return {};   // each fold starts from a linear receiver's rounds (free_shape_fold)
    const ParamSet p = shape_params(m);
    const FactorTable t = shape_table(albedo, ref_.spec.n, std::vector<double>(kShapeRows, 1.0));
    ++simulations_;
    return engine_.simulate(*geometry(m)->layout, {&p, 1}, &t);
}

void Problem::free_shape_fold(const Model &m, const std::vector<float> &theta, const std::vector<float> &albedo, const SimGrids &first,
                              const std::vector<char> &fit, const std::vector<char> &use, Score &out, Score *train) {
    const auto held = geometry(m);
    const Geometry &geo = *held;
    const int C = ref_.cells(), L = ref_.step_limit, n = ref_.spec.n;
    const ParamSet p = shape_params(m);
    const double clip = experiment_.sensor.power(m.ceiling_digits - 3 * std::max(1.0, m.noise_digits));
    std::vector<double> s(kShapeRows, 1.0);
    std::vector<float> a = albedo;
    // One round's update from the grids g of the current s and albedo, r the albedo's profile.
    auto update = [&](const SimGrids &g, const std::vector<double> &r) {
        for (int c = 0; c < C; ++c) a[std::size_t(c)] *= float(r[std::size_t(c)]);
        // Row j's least-squares scale q_j = sum w M S / sum w S^2 over the fitted steps'
        // linear windows, each split between the two rows its mean incidence lies between.
        std::vector<double> num(kShapeRows, 0.0), den(kShapeRows, 0.0);
        for (int k = 0; k < L; ++k) {
            if (!used(fit, k)) continue;
            for (int c = 0; c < C; ++c) {
                const std::size_t at = ref_.at(k, c), gi = g.at(0, k, c);
                const double sg = noise_.sigma[at], sim = double(g.power[gi]) * r[std::size_t(c)], th = theta[gi];
                // Windows the model expects to lose most beams of carry too little of s to move
                // it; those it clips carry none.
                if (!std::isfinite(sg) || !(std::isfinite(sim) && sim > 0) || !std::isfinite(th) || sim > clip ||
                    !(g.missing[gi] < kShapeMostLost))
                    continue;
                const kernel::TexelPair tp = kernel::texel_pair(float(th), kernel::uint(kShapeRows));
                const double w = sim * sim / (sg * sg), ratio = ref_.power[at] / sim;
                num[tp.j0] += (1 - tp.t) * w * ratio;
                den[tp.j0] += (1 - tp.t) * w;
                num[tp.j1] += tp.t * w * ratio;
                den[tp.j1] += tp.t * w;
            }
        }
        // Rows no window informs take the log-linear interpolation of their neighbours
        // (held beyond the outer ones); then s is scaled to a geometric mean of 1 over the
        // informed rows, the albedo taking the rest.
        std::vector<int> known;
        for (int j = 0; j < kShapeRows; ++j)
            if (den[std::size_t(j)] > 0 && num[std::size_t(j)] > 0) {
                s[std::size_t(j)] *= std::clamp(num[std::size_t(j)] / den[std::size_t(j)], 1e-3, 1e3);
                known.push_back(j);
            }
        if (known.empty()) return;
        for (int j = 0; j < kShapeRows; ++j) {
            if (den[std::size_t(j)] > 0 && num[std::size_t(j)] > 0) continue;
            auto hi = std::lower_bound(known.begin(), known.end(), j);
            if (hi == known.begin()) s[std::size_t(j)] = s[std::size_t(*hi)];
            else if (hi == known.end()) s[std::size_t(j)] = s[std::size_t(known.back())];
            else {
                const int j1 = *hi, j0 = *(hi - 1);
                const double w = double(j - j0) / double(j1 - j0);
                s[std::size_t(j)] = std::exp((1 - w) * std::log(s[std::size_t(j0)]) + w * std::log(s[std::size_t(j1)]));
            }
        }
        double lm = 0;
        for (int j : known) lm += std::log(s[std::size_t(j)]);
        const double norm = std::exp(lm / double(known.size()));
        for (double &x : s) x /= norm;
        for (float &x : a) x = float(double(x) * norm);
    };
    // Beside a threshold (the threshold's own search, a ceiling's test beside one; a pose is
    // searched without it, Selection::try_searched) the first rounds fit a linear receiver's
    // free shape: from the flat start, where a glossy sample's returns lie far below the
    // Lambertian's unit curve, the model loses most beams and the rows at the vanishing angle
    // hardly move the survivors' mean, so that rounds with the threshold alone drifted there
    // and a model's score moved with where the drift had got to.
    const bool warm = m.has_threshold();
    if (warm) {
        Model lin = m.without_threshold();
        lin.noise_digits = 0;
        const ParamSet pl = shape_params(lin);
        for (int round = 0; round < kShapeWarmRounds; ++round) {
            const FactorTable t = shape_table(a, n, s);
            ++simulations_;
            const SimGrids g = engine_.simulate(*geo.layout, {&pl, 1}, &t);
            update(g, profile(g, 0, lin, fit));
        }
    }
    for (int round = 0; round <= kShapeRounds; ++round) {
        SimGrids later;
        if (round > 0 || warm) {
            const FactorTable t = shape_table(a, n, s);
            ++simulations_;
            later = engine_.simulate(*geo.layout, {&p, 1}, &t);
        }
        const SimGrids &g = round > 0 || warm ? later : first;
        const std::vector<double> r = profile(g, 0, m, fit);
        if (round == kShapeRounds) {
            if (!nonlinear(m)) {
                score(g, 0, geo, r, use, true, out);
                if (train) score(g, 0, geo, r, fit, false, *train);
                return;
            }
            for (int c = 0; c < C; ++c) a[std::size_t(c)] *= float(r[std::size_t(c)]);
            const FactorTable t2 = shape_table(a, n, s);
            ++simulations_;
            const SimGrids g2 = engine_.simulate(*geo.layout, {&p, 1}, &t2);
            const std::vector<double> ones(std::size_t(C), 1.0);
            score(g2, 0, geo, ones, use, true, out);
            if (train) score(g2, 0, geo, ones, fit, false, *train);
            return;
        }
        update(g, r);
    }
}

Score Problem::free_shape_heldout(std::span<const Model> fold_models, const std::vector<float> &albedo, int folds) {
    if (int(albedo.size()) != cells()) throw Error(ErrorKind::internal, "diagnosis: albedo has the wrong size");
    if (fold_models.empty() || (fold_models.size() != 1 && int(fold_models.size()) != folds))
        throw Error(ErrorKind::internal, "diagnosis: the free shape needs one model, or one per fold");
    Score out;
    std::vector<std::vector<float>> theta(fold_models.size());
    for (std::size_t i = 0; i < fold_models.size(); ++i) {
        std::size_t same = i;
        for (std::size_t j = 0; j < i; ++j)
            if (fold_models[j].same_geometry(fold_models[i])) same = j;
        theta[i] = same == i ? mean_incidence(fold_models[i]) : theta[same];
    }
    std::vector<SimGrids> first(fold_models.size());
    for (int f = 0; f < folds; ++f) {
        const auto [train, test] = fold_masks(steps(), folds, f);
        const std::size_t i = fold_models.size() == 1 ? 0 : std::size_t(f);
        if (first[i].power.empty()) first[i] = free_shape_start(fold_models[i], albedo);
        free_shape_fold(fold_models[i], theta[i], albedo, first[i], train, test, out);
    }
    return out;
}

std::vector<Problem::ShapeFold> Problem::free_shape_folds(const Model &m, const std::vector<float> &albedo, int folds) {
    if (int(albedo.size()) != cells()) throw Error(ErrorKind::internal, "diagnosis: albedo has the wrong size");
    const std::vector<float> theta = mean_incidence(m);
    const SimGrids first = free_shape_start(m, albedo);
    std::vector<ShapeFold> out(static_cast<std::size_t>(folds));
    for (int f = 0; f < folds; ++f) {
        const auto [train, test] = fold_masks(steps(), folds, f);
        free_shape_fold(m, theta, albedo, first, train, test, out[std::size_t(f)].test, &out[std::size_t(f)].train);
    }
    return out;
}

} // namespace fitmat::diagnose
