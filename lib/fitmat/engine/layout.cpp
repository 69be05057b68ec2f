#include <fitmat/engine/layout.h>
#include <fitmat/engine/ray_hits.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>

#include <glm/gtc/matrix_inverse.hpp>
#include <glm/gtc/matrix_transform.hpp>
#include <glm/trigonometric.hpp>

#include <atomic>
#include <cmath>
#include <numbers>
#include <random>
#include <span>

namespace fitmat {

void Mesh::add_quad(glm::dvec3 p0, glm::dvec3 du, glm::dvec3 dv, glm::dvec2 uv0, glm::dvec2 tu, glm::dvec2 tv, int surface) {
    auto tri = [&](glm::dvec3 a, glm::dvec3 e1, glm::dvec3 e2, glm::dvec2 ta, glm::dvec2 t1, glm::dvec2 t2) {
        kernel::Triangle t;
        t.p0_u0 = glm::vec4(glm::vec3(a), float(ta.x));
        t.e1_du = glm::vec4(glm::vec3(e1), float(t1.x));
        t.e2_du = glm::vec4(glm::vec3(e2), float(t2.x));
        t.v_terms = glm::vec4(float(ta.y), float(t1.y), float(t2.y), float(surface));
        triangles.push_back(t);
    };
    // Winding so that e1 x e2 points along du x dv (the front normal).
    tri(p0, du, du + dv, uv0, tu, tu + tv);
    tri(p0, du + dv, dv, uv0, tu + tv, tv);
}

Mesh Mesh::plate(const Roi &roi, double margin) {
    Mesh m;
    glm::dvec2 lo = roi.lo() - margin, size = roi.size + 2 * margin;
    // Texture coordinate (x - roi.lo) / roi.size: the ROI is [0, 1]^2.
    glm::dvec2 uv0 = (lo - roi.lo()) / roi.size;
    m.add_quad({lo.x, lo.y, 0}, {size.x, 0, 0}, {0, size.y, 0}, uv0, {size.x / roi.size.x, 0}, {0, size.y / roi.size.y});
    return m;
}

int Layout::step_of(int beam) const {
    auto it = std::upper_bound(step_begin.begin(), step_begin.end(), static_cast<std::uint32_t>(beam));
    return static_cast<int>(it - step_begin.begin()) - 1;
}

glm::dvec3 turntable_axis(const Experiment &e) {
    // Axis: from relative rotations R_k R_0^T of the steps, weighted by their angle.
    glm::dmat3 r0(e.steps[0].sample_to_sensor);
    glm::dvec3 axis(0);
    for (size_t k = 1; k < e.steps.size(); ++k) {
        glm::dmat3 rel = glm::dmat3(e.steps[k].sample_to_sensor) * glm::transpose(r0);
        glm::dvec3 a(rel[1][2] - rel[2][1], rel[2][0] - rel[0][2], rel[0][1] - rel[1][0]); // 2 sin(angle) axis
        double sign = (e.steps[k].angle_deg - e.steps[0].angle_deg) >= 0 ? 1 : -1;
        axis += sign * a;
    }
    // A single step, or no rotation: the sample's +v axis in S (FORMAT.md's turntable).
    if (glm::length(axis) < 1e-12) axis = glm::dvec3(e.steps[0].sample_to_sensor[1]);
    return glm::normalize(axis);
}

glm::dmat4 turned_pose(const Experiment &e, int step, double extra_deg) {
    const glm::dmat4 &pose = e.steps[step].sample_to_sensor;
    if (extra_deg == 0) return pose;
    const glm::dvec3 axis = turntable_axis(e);
    glm::dvec3 centre(pose[3]);
    glm::dmat4 turn = glm::translate(glm::dmat4(1), centre) * glm::rotate(glm::dmat4(1), glm::radians(extra_deg), axis) *
                      glm::translate(glm::dmat4(1), -centre);
    return turn * pose;
}

BeamAxes beam_axes(const glm::dvec3 &dir) {
    const glm::dvec3 a = glm::normalize(glm::cross(dir, std::abs(dir.z) < 0.9 ? glm::dvec3(0, 0, 1) : glm::dvec3(1, 0, 0)));
    return {a, glm::cross(dir, a)};
}

std::vector<glm::dvec2> beam_footprint(int n, double divergence_mrad, std::uint64_t seed) {
    // A raw draw of n Gaussian rays has the beam's moments only on average: one axis's
    // spread is within 1 / sqrt(2 n) of sigma (25% at 8 rays; the engine's default draw had
    // 0.60 sigma along one axis and 1.04 along the other, synth's 16 rays 0.47-1.34 over nine
    // seeds), and a beam measured on the plate's edges (diagnose/knife_edge.h) must be
    // simulated as that beam. The spiral spreads the rays evenly over the beam's profile, so
    // that a straight edge crossing it sees a smooth Gaussian's share, not a draw's clusters.
    std::vector<glm::dvec2> d(static_cast<std::size_t>(std::max(n, 0)), glm::dvec2(0));
    if (n <= 1) return d;
    const double sigma = divergence_mrad * 1e-3 / 4;
    std::mt19937_64 rng(seed);
    const double turn = std::uniform_real_distribution<double>(0, 2 * std::numbers::pi)(rng);
    const double golden = std::numbers::pi * (3 - std::sqrt(5.0));
    for (int i = 0; i < n; ++i) {
        // Rayleigh law of the radius: P(r < R) = 1 - exp(-R^2 / 2) in units of sigma.
        const double r = std::sqrt(-2 * std::log(1 - (i + 0.5) / n));
        d[std::size_t(i)] = r * glm::dvec2(std::cos(turn + i * golden), std::sin(turn + i * golden));
    }
    glm::dvec2 mean(0);
    for (const auto &q : d) mean += q / double(n);
    for (auto &q : d) q -= mean;
    // Gram-Schmidt on the two coordinate columns, then each scaled to unit RMS; a column
    // left with no spread (two rays lie on one line) stays as it is.
    double xx = 0, xy = 0;
    for (const auto &q : d) xx += q.x * q.x, xy += q.x * q.y;
    const bool spread_x = xx > 1e-12 * n;
    for (auto &q : d)
        if (spread_x) q.y -= xy / xx * q.x;
    double yy = 0;
    for (const auto &q : d) yy += q.y * q.y;
    const bool spread_y = yy > 1e-12 * n;
    if (!spread_y)
        for (auto &q : d) q.y = 0;
    const double sx = spread_x ? std::sqrt(double(n) / xx) : 1, sy = spread_y ? std::sqrt(double(n) / yy) : 1;
    for (auto &q : d) q = sigma * glm::dvec2(sx * q.x, sy * q.y);
    return d;
}

namespace {

std::atomic<std::uint64_t> next_layout_id{1};

// Range offsets in units of sigma: the midpoint quantiles of K equal-probability bins of a
// standard normal (K = 1: none).
std::vector<double> range_offsets(int K) {
    std::vector<double> offsets;
    for (int k = 0; k < K; ++k) {
        double q = (k + 0.5) / K;
        // Acklam-free inverse via erf bisection: K is small, this runs once per layout.
        double lo = -8, hi = 8;
        for (int it = 0; it < 60; ++it) {
            double mid = 0.5 * (lo + hi);
            (0.5 * std::erfc(-mid / std::sqrt(2.0)) < q ? lo : hi) = mid;
        }
        offsets.push_back(K == 1 ? 0.0 : 0.5 * (lo + hi));
    }
    return offsets;
}

// Per grid cell, the beams of step k (and where each range sample lands) whose windows hold
// it, in the order they were found: CSR over the cells (entries of cell c in
// [begin[c], begin[c + 1])).
struct CellRows {
    struct Entry {
        std::uint32_t beam;
        glm::dvec2 at;
    };
    std::vector<std::uint32_t> begin;
    std::vector<Entry> entries;
    std::span<const Entry> row(int c) const { return {entries.data() + begin[std::size_t(c)], entries.data() + begin[std::size_t(c) + 1]}; }
};

// One step's part of a layout, its beams numbered from 0 (make_layout appends the steps'
// parts in order, numbering their beams on).
struct StepPart {
    glm::mat4 sensor_to_sample{1};
    std::vector<std::uint32_t> beam_raster;
    std::vector<glm::vec2> beam_hit_uv;
    std::vector<std::uint32_t> row_size, row_beam;
    std::vector<float> row_weight, row_samples, row_entries;
};

// Step k's beams that meet the plate and reach the ROI (one of their range samples within it),
// into the step's beams, and each range sample into the rows of the cells whose eq. 3
// windows hold it.
CellRows step_rows(const Layout &L, StepPart &part, const Experiment &e, const GridSpec &spec, const SimOptions &o, int k,
                   const std::vector<double> &offsets) {
    const double sigma_r = e.sensor.range_noise_m;
    const glm::dvec2 lo = spec.roi.lo(), t = spec.spacing();
    glm::dmat4 pose = turned_pose(e, k, o.angle_offset_deg) * o.sample_correction;
    glm::dmat4 to_sample = glm::affineInverse(pose);
    part.sensor_to_sample = glm::mat4(to_sample);
    glm::dvec3 origin(to_sample * glm::dvec4(0, 0, 0, 1));
    glm::dmat3 rot(to_sample);
    // Found as (cell, entry) pairs, then laid out by cell, each cell's in the order found.
    std::vector<std::pair<int, CellRows::Entry>> found;
    const std::vector<char> *left_out = std::size_t(k) < o.left_out_beams.size() ? &o.left_out_beams[std::size_t(k)] : nullptr;
    // The raster's beams against the mesh, all at once (ray_hits.h).
    std::vector<std::uint32_t> tested;
    std::vector<glm::dvec3> dirs;
    for (size_t r = 0; r < L.raster.size(); ++r) {
        if (left_out && r < left_out->size() && (*left_out)[r]) continue;
        tested.push_back(static_cast<std::uint32_t>(r));
        dirs.push_back(rot * glm::dvec3(L.raster[r]));
    }
    RayHits hits;
    hits.resize(int(tested.size()));
    for (std::size_t q = 0; q < tested.size(); ++q) {
        const glm::vec3 d(dirs[q]);
        hits.dx[q] = d.x, hits.dy[q] = d.y, hits.dz[q] = d.z;
    }
    hit_mesh(L.mesh.triangles, glm::vec3(origin), int(tested.size()), hits);
    for (std::size_t i = 0; i < tested.size(); ++i) {
        const std::size_t r = tested[i];
        const glm::dvec3 &d = dirs[i];
        const float ht = hits.t[i];
        if (ht < 0 || hits.surface[i] != 0) continue;
        glm::dvec3 p = origin + double(ht) * d;
        glm::dvec2 uv(p.x, p.y);
        bool reaches = false;
        for (double z : offsets) {
            glm::dvec3 q = origin + (double(ht) + z * sigma_r) * d;
            reaches |= spec.roi.contains({q.x, q.y});
        }
        if (!reaches && !o.all_beams) continue;
        auto beam = static_cast<std::uint32_t>(part.beam_raster.size());
        part.beam_raster.push_back(static_cast<std::uint32_t>(r));
        part.beam_hit_uv.push_back(glm::vec2(uv));
        for (double z : offsets) {
            glm::dvec3 q = origin + (double(ht) + z * sigma_r) * d;
            glm::dvec2 at(q.x, q.y);
            if (!spec.roi.contains(at)) continue;
            int ju[2], iv[2];
            int nu = GridSpec::window_indices(at.x, lo.x, t.x, spec.n, ju);
            int nv = GridSpec::window_indices(at.y, lo.y, t.y, spec.n, iv);
            for (int a = 0; a < nv; ++a)
                for (int b = 0; b < nu; ++b) found.push_back({iv[a] * spec.n + ju[b], {beam, at}});
        }
    }
    CellRows rows;
    rows.begin.assign(std::size_t(spec.cells()) + 1, 0);
    for (const auto &f : found) ++rows.begin[std::size_t(f.first) + 1];
    for (std::size_t c = 0; c < std::size_t(spec.cells()); ++c) rows.begin[c + 1] += rows.begin[c];
    rows.entries.resize(found.size());
    std::vector<std::uint32_t> next(rows.begin.begin(), rows.begin.end() - 1);
    for (const auto &f : found) rows.entries[next[std::size_t(f.first)]++] = f.second;
    return rows;
}

// Each cell's row of (beam, eq. 3 weight) entries, a beam's range samples summed into one.
void weigh_rows(StepPart &part, const GridSpec &spec, const CellRows &rows) {
    const glm::dvec2 t = spec.spacing();
    const double t4 = std::pow(t.x * t.y, 2);
    for (int c = 0; c < spec.cells(); ++c) {
        glm::dvec2 centre = spec.position(c / spec.n, c % spec.n);
        const auto row = rows.row(c);
        bool coincident = false;
        for (auto &[b, uv] : row) coincident |= glm::length(uv - centre) < kCoincidentDistance;
        double sum = 0;  // the last entry's weight, summed over its samples in double
        float entries = 0;
        const std::size_t first = part.row_beam.size();
        for (auto &[b, uv] : row) {
            double d2 = glm::dot(uv - centre, uv - centre);
            bool here = d2 < kCoincidentDistance * kCoincidentDistance;
            if (coincident && !here) continue;
            // eq. 3, scaled by t^4 so that weights stay within float range.
            double w = coincident ? 1.0 : t4 / (d2 * d2);
            // A beam's range samples are adjacent in the row: one entry for all of them.
            if (part.row_beam.size() > first && part.row_beam.back() == b) {
                sum += w;
                part.row_samples.back() += 1;
            } else {
                sum = w;
                part.row_beam.push_back(b);
                part.row_weight.push_back(0);
                part.row_samples.push_back(1);
            }
            part.row_weight.back() = float(sum);
            entries += 1;
        }
        part.row_entries.push_back(entries);
        part.row_size.push_back(static_cast<std::uint32_t>(part.row_beam.size() - first));
    }
}

} // namespace

Layout make_layout(const Experiment &e, const GridSpec &spec, const SimOptions &o) {
    if (o.subrays < 1 || o.subrays > 1024) throw Error(ErrorKind::bad_input, "sub-rays per beam must be 1..1024");
    if (o.range_samples < 1 || o.range_samples > 16) throw Error(ErrorKind::bad_input, "range samples per beam must be 1..16");
    if (o.material_subdivision < 1 || o.material_subdivision > 16)
        throw Error(ErrorKind::bad_input, "material cells per grid cell must be 1..16 along each axis");
    Layout L;
    L.id = next_layout_id++;
    L.spec = spec;
    L.steps = static_cast<int>(e.steps.size());
    L.subrays = o.subrays;
    L.range_samples = o.range_samples;
    L.material_n = spec.n * o.material_subdivision;
    // The receiver's digits are the engine's (Sensor::engine_log_scale): the readings
    // themselves for an exponential law.
    L.law = {float(e.sensor.engine_log_scale()), float(e.sensor.engine_log_base()), float(e.sensor.radiometric_constant), 0};
    L.mesh = Mesh::plate(e.roi, o.plate_margin_m);
    double div = o.divergence_mrad >= 0 ? o.divergence_mrad : e.sensor.beam_divergence_mrad;
    for (const glm::dvec2 &q : beam_footprint(o.subrays, div, o.seed)) L.pattern.push_back(glm::vec4(float(q.x), float(q.y), 0, 0));
    const Sensor &s = e.sensor;
    for (int ie = 0; ie < s.elevation.count(); ++ie)
        for (int ia = 0; ia < s.azimuth.count(); ++ia)
            L.raster.push_back(glm::vec4(glm::vec3(s.beam_direction(s.azimuth.value(ia), s.elevation.value(ie))), 0));
    const std::vector<double> offsets = range_offsets(o.range_samples);
    // The steps in parallel, each into its own part; then the parts in order.
    std::vector<StepPart> parts(static_cast<std::size_t>(L.steps));
    #pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < L.steps; ++k) weigh_rows(parts[std::size_t(k)], spec, step_rows(L, parts[std::size_t(k)], e, spec, o, k, offsets));
    L.row_begin.assign(1, 0);
    L.step_begin.assign(1, 0);
    for (const StepPart &part : parts) {
        const auto base = static_cast<std::uint32_t>(L.beam_raster.size());
        L.sensor_to_sample.push_back(part.sensor_to_sample);
        L.beam_raster.insert(L.beam_raster.end(), part.beam_raster.begin(), part.beam_raster.end());
        L.beam_hit_uv.insert(L.beam_hit_uv.end(), part.beam_hit_uv.begin(), part.beam_hit_uv.end());
        L.step_begin.push_back(static_cast<std::uint32_t>(L.beam_raster.size()));
        for (std::uint32_t b : part.row_beam) L.row_beam.push_back(base + b);
        L.row_weight.insert(L.row_weight.end(), part.row_weight.begin(), part.row_weight.end());
        L.row_samples.insert(L.row_samples.end(), part.row_samples.begin(), part.row_samples.end());
        L.row_entries.insert(L.row_entries.end(), part.row_entries.begin(), part.row_entries.end());
        for (std::uint32_t n : part.row_size) L.row_begin.push_back(L.row_begin.back() + n);
    }
    return L;
}

} // namespace fitmat
