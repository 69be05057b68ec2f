#include "helpers.h"

#include <fitmat/grid/intensity_grid.h>

#include <catch2/catch.hpp>

#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>
#include <functional>
#include <fstream>
#include <nlohmann/json.hpp>

using namespace fitmat;
using namespace fitmat::test;

namespace {
GridSet grids_of(const std::vector<std::pair<glm::dvec2, double>> &points, int n, Experiment e = small_experiment()) {
    std::vector<PlyVertex> cloud;
    for (auto [uv, d] : points) cloud.push_back(on_sample(e.steps[0], uv.x, uv.y, d));
    return compute_grids(make_dataset(e, {cloud}), n);
}
double power_of(const Experiment &e, double d) { return e.sensor.power(d); }
// One return per beam of step 0's raster on the plate (the plane x = 1 m in S), with
// digits(ia, ie); a negative value drops the beam.
std::vector<PlyVertex> raster_cloud(const Experiment &e, const std::function<double(int, int)> &digits) {
    const Sensor &s = e.sensor;
    glm::dmat4 to_sample = glm::affineInverse(e.steps[0].sample_to_sensor);
    std::vector<PlyVertex> cloud;
    for (int ie = 0; ie < s.elevation.count(); ++ie)
        for (int ia = 0; ia < s.azimuth.count(); ++ia) {
            const double dg = digits(ia, ie);
            if (dg < 0) continue;
            glm::dvec3 d = s.beam_direction(s.azimuth.value(ia), s.elevation.value(ie));
            double r = 1.0 / d.x;
            REQUIRE(std::abs((to_sample * glm::dvec4(r * d, 1)).z) < 1e-9);
            cloud.push_back({r * d.x, r * d.y, r * d.z, float(dg)});
        }
    return cloud;
}
} // namespace

TEST_CASE("a single point gives its power to every position whose window holds it") {
    Experiment e = small_experiment();
    // N = 2: positions at +-0.02 m, spacing t = 0.04 m; the point is within t of all four.
    GridSet g = grids_of({{{0.01, 0.015}, 1000}}, 2, e);
    for (int k = 0; k < 4; ++k) {
        CHECK(g.power[k] == Approx(power_of(e, 1000)).epsilon(1e-6));
        CHECK(g.hits[k] == 1);
    }
}

TEST_CASE("two points are averaged with weights 1/d^4 of their (u, v) distance") {
    Experiment e = small_experiment();
    // N = 4: t = 0.02 m, cell (i = 2, j = 2) at (0.01, 0.01).
    double d1 = 0.004, d2 = 0.008;
    GridSet g = grids_of({{{0.01 + d1, 0.01}, 1000}, {{0.01, 0.01 - d2}, 1100}}, 4, e);
    double w1 = 1 / std::pow(d1, 4), w2 = 1 / std::pow(d2, 4);
    double expected = (w1 * power_of(e, 1000) + w2 * power_of(e, 1100)) / (w1 + w2);
    // Points pass through float storage (about 1e-7 relative of 1 m): tolerance 1e-5.
    CHECK(g.power[2 * 4 + 2] == Approx(expected).epsilon(1e-5));
    CHECK(g.hits[2 * 4 + 2] == 2);
}

TEST_CASE("points at or beyond the window half-width, or outside the ROI, do not count") {
    Experiment e = small_experiment();
    // Cell (2, 2) at (0.01, 0.01), t = 0.02. u = 0.0305 is beyond the window of cell 2
    // along u (|du| = 0.0205 > t) and lies in the ROI; u = 0.045 is outside the ROI.
    GridSet g = grids_of({{{0.0305, 0.01}, 1000}, {{0.045, 0.01}, 2000}}, 4, e);
    CHECK(std::isnan(g.power[2 * 4 + 1]));   // cell (2, 1) at u = -0.01: both far
    CHECK(g.hits[2 * 4 + 2] == 0);
    CHECK(std::isnan(g.power[2 * 4 + 2]));
    CHECK(g.hits[2 * 4 + 3] == 1);           // cell (2, 3) at u = 0.03 holds the ROI point only
    CHECK(g.power[2 * 4 + 3] == Approx(power_of(e, 1000)).epsilon(1e-6));
}

TEST_CASE("a point exactly on a grid position stands for that position alone") {
    Experiment e = small_experiment();
    GridSet g = grids_of({{{0.01, 0.01}, 1500}, {{0.012, 0.011}, 900}}, 4, e);
    CHECK(g.power[2 * 4 + 2] == Approx(power_of(e, 1500)).epsilon(1e-6));
    CHECK(g.hits[2 * 4 + 2] == 2);
}

TEST_CASE("a position with no return within reach has no value, not zero") {
    GridSet g = grids_of({{{-0.035, -0.035}, 1000}}, 8);
    CHECK(!std::isnan(g.power[0]));
    CHECK(std::isnan(g.power[63]));
    CHECK(g.hits[63] == 0);
}

TEST_CASE("incidence angles follow the geometry of the step's pose") {
    Experiment e = small_experiment(31);
    std::vector<std::vector<PlyVertex>> clouds;
    for (const auto &s : e.steps) clouds.push_back({on_sample(s, 0, 0, 1000)});
    GridSet g = compute_grids(make_dataset(e, clouds), 4);
    for (int k : {0, 10, 30}) {
        const Step &s = e.steps[k];
        for (int cell : {0, 5, 15}) {
            glm::dvec2 p = g.spec.position(cell / 4, cell % 4);
            // Independently in S: the position and the normal mapped by the pose, the
            // line from the position to the optical centre at the origin.
            glm::dvec3 ps(s.sample_to_sensor * glm::dvec4(p, 0, 1));
            glm::dvec3 ns(s.sample_to_sensor * glm::dvec4(0, 0, 1, 0));
            double expected = glm::degrees(std::acos(glm::dot(ns, -ps) / glm::length(ps)));
            CHECK(g.theta_deg[g.at(k, cell)] == Approx(expected).margin(1e-9));
        }
    }
    // At the centre, the incidence angle is the holder angle.
    GridSet g1 = compute_grids(make_dataset(e, clouds), 1);
    CHECK(g1.theta_deg[g1.at(30, 0)] == Approx(30.0).margin(1e-9));
}

TEST_CASE("the missing fraction counts raster beams that hit the window but brought no return") {
    Experiment e = small_experiment();
    // 5 x 5 beams, 0.5 deg apart, hit the ROI at u, v in {0, +-8.7 mm, +-17.5 mm}.
    // Drop beams (ia, ie) = (3, 3), (1, 1) and (4, 4): (u, v) ~ (-8.7, +8.7) mm,
    // (+8.7, -8.7) mm and (-17.5, +17.5) mm (u = -y in S).
    std::vector<PlyVertex> cloud = raster_cloud(e, [](int ia, int ie) {
        return (ia == 3 && ie == 3) || (ia == 1 && ie == 1) || (ia == 4 && ie == 4) ? -1.0 : 1000.0;
    });
    GridSet g = compute_grids(make_dataset(e, {cloud}), 4);
    CHECK(g.roi_missing_fraction[0] == Approx(3.0 / 25));
    // Cell (2, 2) at (10, 10) mm: window u, v in (-10, 30) mm holds 4 x 4 beams and the
    // first two holes.
    CHECK(g.missing_fraction[2 * 4 + 2] == Approx(2.0 / 16));
    // Cell (2, 1) at (-10, 10) mm: window u in (-30, 10), v in (-10, 30): all three holes.
    CHECK(g.missing_fraction[2 * 4 + 1] == Approx(3.0 / 16));
    // Cell (3, 0) at (-30, 30) mm: one beam, the third hole.
    CHECK(g.missing_fraction[3 * 4 + 0] == Approx(1.0));
    // Cell (3, 3) at (30, 30) mm: one beam, which returned.
    CHECK(g.missing_fraction[3 * 4 + 3] == Approx(0.0));
    CHECK(g.step_limit == 1);
}

TEST_CASE("the step limit drops the first step missing more than 40% and all after it") {
    CHECK(step_limit({0.0, 0.1, 0.4, 0.41, 0.0}) == 3);
    CHECK(step_limit({0.0, 0.0}) == 2);
    CHECK(step_limit({0.9}) == 0);
}

TEST_CASE("grids agree with an independent implementation's example (tests/data)") {
    const std::filesystem::path dir = FITMAT_TEST_DATA;
    REQUIRE(std::filesystem::exists(dir / "white_paint.grids8.json"));
    Dataset d = read_dataset(dir / "white_paint");
    GridSet g = compute_grids(d, 8);
    std::ifstream f(dir / "white_paint.grids8.json");
    nlohmann::json ref = nlohmann::json::parse(f);
    REQUIRE(ref["steps"].size() == size_t(g.steps()));
    int compared = 0;
    for (int s = 0; s < g.steps(); ++s)
        for (int i = 0; i < 8; ++i)
            for (int j = 0; j < 8; ++j) {
                const auto &rp = ref["steps"][s]["power"][i][j];
                double p = g.power[g.at(s, i * 8 + j)];
                REQUIRE(rp.is_null() == std::isnan(p));
                CHECK(g.hits[g.at(s, i * 8 + j)] == ref["steps"][s]["hits"][i][j].get<int>());
                CHECK(g.theta_deg[g.at(s, i * 8 + j)] == Approx(ref["steps"][s]["theta_deg"][i][j].get<double>()).epsilon(1e-7));
                if (rp.is_null()) continue;
                // The reference is printed to 9 significant digits: 1e-6 relative.
                CHECK(p == Approx(rp.get<double>()).epsilon(1e-6));
                ++compared;
            }
    CHECK(compared > 80 * 64);
}

TEST_CASE("beams left out of the grids leave every power statistic but not the missing fraction") {
    // The diagnosis's mixed returns (compute_grids' left_out): the same 5 x 5 raster as the
    // missing-fraction test, every beam returning, the centre beam (ia, ie) = (2, 2), raster
    // index 12, at (0, 0) left out. It lies in the windows of the four central cells.
    Experiment e = small_experiment();
    std::vector<PlyVertex> cloud = raster_cloud(e, [](int ia, int ie) { return ia == 2 && ie == 2 ? 3000.0 : 1000.0; });
    const Dataset d = make_dataset(e, {cloud});
    std::vector<std::vector<char>> left_out(1, std::vector<char>(25, 0));
    left_out[0][12] = 1;
    const GridSet all = compute_grids(d, 4), kept = compute_grids(d, 4, left_out);
    for (int c : {1 * 4 + 1, 1 * 4 + 2, 2 * 4 + 1, 2 * 4 + 2}) {
        CAPTURE(c);
        CHECK(kept.hits[std::size_t(c)] == all.hits[std::size_t(c)] - 1);
        CHECK(all.power[std::size_t(c)] > 1.5 * power_of(e, 1000));         // the bright beam in
        CHECK(kept.power[std::size_t(c)] == Approx(power_of(e, 1000)).epsilon(1e-6));   // out
        CHECK(kept.missing_fraction[std::size_t(c)] == all.missing_fraction[std::size_t(c)]);
    }
    for (int c : {0, 3, 12, 15}) CHECK(kept.hits[std::size_t(c)] == all.hits[std::size_t(c)]);   // the corners
    CHECK(kept.roi_missing_fraction[0] == all.roi_missing_fraction[0]);
    CHECK(kept.step_limit == all.step_limit);
}
