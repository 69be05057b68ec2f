#include "cli.h"

#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/synth/materials.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>

using namespace fitmat;
using namespace fitmat::test;

namespace {
double mean_power(const GridSet &g, int step) {
    double s = 0;
    int n = 0;
    for (int k = 0; k < g.cells(); ++k)
        if (!std::isnan(g.power[g.at(step, k)])) { s += g.power[g.at(step, k)]; ++n; }
    return n ? s / n : kNoValue;
}
int first_missing_step(const GridSet &g, double share) {
    for (int s = 0; s < g.steps(); ++s)
        if (g.roi_missing_fraction[s] > share) return s;
    return g.steps();
}
GridSet synth_grids(const std::string &material, int n = 8) {
    synth::Options o;
    o.material = material;
    synth::Scan s = synth::synthesize(o);
    return compute_grids(make_dataset(s.experiment, s.clouds), n);
}
} // namespace

TEST_CASE("synth writes a dataset, and its truth outside it, that reads back") {
    TempDir dir;
    CliResult r = run_cli("synth '" + (dir / "scan").string() + "' --material black_paint --seed 3 --steps 10");
    REQUIRE(r.code == 0);
    CHECK(std::filesystem::exists(dir / "scan.truth.json"));
    CHECK(!std::filesystem::exists(dir / "scan/truth.json"));
    Dataset d = read_dataset(dir / "scan");
    CHECK(d.steps.size() == 10);
    auto truth = nlohmann::json::parse(slurp(dir / "scan.truth.json"));
    CHECK(truth["material"]["name"] == "black_paint");
    CHECK(truth["seed"] == 3);
}

TEST_CASE("synth scans are seeded: the same seed gives the same clouds") {
    synth::Options o;
    o.material = "kapton";
    o.steps = 3;
    auto a = synth::synthesize(o), b = synth::synthesize(o);
    o.seed = 2;
    auto c = synth::synthesize(o);
    REQUIRE(a.clouds[2].size() == b.clouds[2].size());
    CHECK(a.clouds[2][10].intensity == b.clouds[2][10].intensity);
    CHECK(!a.clouds[2].empty());
    bool differs = a.clouds[2].size() != c.clouds[2].size();
    for (size_t i = 0; !differs && i < a.clouds[2].size(); ++i) differs = a.clouds[2][i].intensity != c.clouds[2][i].intensity;
    CHECK(differs);
}

TEST_CASE("synth clouds hold the holder, clamps and wall, which stay out of the grids") {
    synth::Options o;
    o.material = "white_paint";
    o.steps = 61;
    synth::Scan s = synth::synthesize(o);
    // At 60 deg the plate and holder no longer fill the raster: the wall shows beside them.
    glm::dmat4 to_sample = glm::affineInverse(s.experiment.steps[60].sample_to_sensor);
    int wall = 0, proud = 0, behind = 0;
    for (const auto &p : s.clouds[60]) {
        glm::dvec4 m = to_sample * glm::dvec4(p.x, p.y, p.z, 1);
        wall += m.z < -0.3;
        proud += m.z > 0.004 && std::abs(m.y) > 0.04;
        behind += m.z < -0.003 && m.z > -0.01;
    }
    CHECK(wall > 100);
    CHECK(proud > 10);
    CHECK(behind > 10);
    GridSet g = compute_grids(make_dataset(s.experiment, s.clouds), 8);
    // White paint at normal incidence, 1 m: P = K rho/pi (A + 0) ~ 3.5 mW per the truth's
    // albedo; the wall (0.2 mW at 2.5 m) or the black holder would pull cells far below.
    const auto &m = synth::find_material("white_paint");
    double s2 = m.sigma * m.sigma, A = 1 - 0.5 * s2 / (s2 + 0.33);
    double expected = s.experiment.sensor.radiometric_constant * m.albedo / M_PI * A;
    for (int k = 0; k < 64; ++k) CHECK(g.power[k] == Approx(expected).epsilon(0.2)); // texture 3% + speckle 5%/sqrt(n)
}

TEST_CASE("synth grids fall with angle and lose returns at material-dependent angles") {
    GridSet white = synth_grids("white_paint"), black = synth_grids("black_paint"), honey = synth_grids("honeycomb");
    CHECK(mean_power(white, 60) < mean_power(white, 0));
    CHECK(mean_power(black, 40) < mean_power(black, 0));
    // The paper: returns vanish near 80 deg for most, 50 for black paint, 30 for honeycomb.
    int w = first_missing_step(white, 0.05), b = first_missing_step(black, 0.05), h = first_missing_step(honey, 0.05);
    CHECK(w > 75);
    CHECK(b > 40);
    CHECK(b < 65);
    CHECK(h > 25);
    CHECK(h < 45);
}

TEST_CASE("synth rejects unknown materials and effects, naming what is known") {
    synth::Options o;
    CHECK_THROWS_WITH(synth::add_effect(o, "wobble=1"), Catch::Contains("unknown effect") && Catch::Contains("angle_offset"));
    CHECK_THROWS_WITH(synth::add_effect(o, "angle_offset=abc"), Catch::Contains("not a number"));
    CHECK_THROWS_WITH(synth::add_effect(o, "angle_offset.bogus=1"), Catch::Contains("no parameter"));
    synth::add_effect(o, "specular_lobe.roughness=0.2");
    CHECK(o.effects["specular_lobe"]["roughness"] == 0.2);
    CHECK_THROWS_WITH(synth::find_material("unobtainium"), Catch::Contains("white_paint"));
    CliResult r = run_cli("synth /tmp/never-written --material unobtainium");
    CHECK(r.code == 1);
    CHECK(!std::filesystem::exists("/tmp/never-written"));
}

TEST_CASE("a dataset that keeps more points than the cap is refused naming the cloud that passed it") {
    // The cap itself (limits::max_points_per_dataset, 200 million) is too large to write
    // here; the same check runs with a small one. 10 steps of a synth scan keep about
    // 1,000 points each.
    TempDir dir;
    REQUIRE(run_cli("synth '" + (dir / "scan").string() + "' --material white_paint --seed 3 --steps 10").code == 0);
    Dataset d = read_dataset(dir / "scan");
    std::int64_t kept = 0;
    for (const auto &s : d.steps) kept += static_cast<std::int64_t>(s.points.size());
    REQUIRE(kept > 3000);
    CHECK_NOTHROW(read_dataset(dir / "scan", kept));
    try {
        read_dataset(dir / "scan", kept - 1);
        FAIL("no error");
    } catch (const Error &e) {
        CHECK(e.kind() == ErrorKind::limit);
        CHECK_THAT(e.what(), Catch::Contains("steps/009.ply") && Catch::Contains("more than " + std::to_string(kept - 1)));
    }
    try {
        read_dataset(dir / "scan", 2500);
        FAIL("no error");
    } catch (const Error &e) {
        CHECK_THAT(e.what(), Catch::Contains("steps/00") && !Catch::Contains("steps/009.ply"));
    }
}

TEST_CASE("the reader keeps the beams it drops off the surface, so a beam with no vertex returned nothing") {
    // At 0 deg every raster beam aimed within the reader's reach meets the plate, the holder
    // (brighter than synth's threshold there), a clamp or the wall: each is a kept return or
    // an off-surface one, never both, and none is missing (the knife edge counts the missing
    // ones as lost under the threshold).
    synth::Options o;
    o.material = "white_paint";
    o.steps = 1;
    synth::Scan s = synth::synthesize(o);
    Dataset d = make_dataset(s.experiment, s.clouds, "synth");
    const Experiment &e = d.experiment;
    const glm::dmat4 to_sample = glm::affineInverse(e.steps[0].sample_to_sensor);
    const glm::dvec3 origin(to_sample * glm::dvec4(0, 0, 0, 1));
    const glm::dvec2 lo = e.roi.lo() - e.roi.size, hi = e.roi.hi() + e.roi.size;
    std::vector<int> seen(std::size_t(e.sensor.azimuth.count() * e.sensor.elevation.count()), 0);
    for (const SamplePoint &p : d.steps[0].points)
        if (p.beam >= 0) seen[std::size_t(p.beam)] |= 1;
    for (std::int32_t b : d.steps[0].off_surface) seen[std::size_t(b)] |= 2;
    int aimed = 0, kept = 0, off = 0, both = 0, missing = 0;
    for (int ie = 0; ie < e.sensor.elevation.count(); ++ie)
        for (int ia = 0; ia < e.sensor.azimuth.count(); ++ia) {
            const glm::dvec3 dir = glm::dmat3(to_sample) * e.sensor.beam_direction(e.sensor.azimuth.value(ia), e.sensor.elevation.value(ie));
            const double t = -origin.z / dir.z;
            const glm::dvec2 h = glm::dvec2(origin) + t * glm::dvec2(dir);
            // A millimetre inside the reach: range noise moves a vertex, not its beam.
            if (!(t > 0) || h.x < lo.x + 1e-3 || h.x > hi.x - 1e-3 || h.y < lo.y + 1e-3 || h.y > hi.y - 1e-3) continue;
            ++aimed;
            const int v = seen[std::size_t(ie * e.sensor.azimuth.count() + ia)];
            kept += v == 1, off += v == 2, both += v == 3, missing += v == 0;
        }
    CHECK(aimed > 500);
    CHECK(off > 0);          // the clamps
    CHECK(both == 0);
    CHECK(missing == 0);
    CHECK(kept + off == aimed);
}
