// The diagnosis on forms its model does not share: scans of real measured
// retro-reflection shapes (synth --material measured:NAME, data/README.md), which lie in
// none of the model's BSDF families. On such a scan with nothing hidden, a turntable offset
// or a tilt soaks up the difference between the real shape and the family; the free-shape
// test (Problem::free_shape_heldout) must keep it from being named. With an effect hidden,
// its signature across the plate must still name it. The rates over all 37 shapes are
// measured by studies/diagnosis_rates.py (docs/method.md); these are single,
// seeded scans at 8 x 8, the fit's default grid.
#include "helpers.h"

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/diagnose/problem.h>
#include <fitmat/scan/dataset.h>
#include <fitmat/synth/synth.h>
#include <fitmat/core/error.h>

#include <nlohmann/json.hpp>

#include <fstream>

#include <catch2/catch.hpp>

#include <glm/glm.hpp>
#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>
#include <random>
#include <set>

using namespace fitmat;

namespace {

struct Run {
    nlohmann::json report, truth;
};

// synth's scan of `material` with these effects hidden.
synth::Scan scan_of(const std::string &material, std::uint64_t seed, const std::vector<std::string> &effects) {
    synth::Options o;
    o.material = material;
    o.seed = seed;
    for (const auto &e : effects) synth::add_effect(o, e);
    return synth::synthesize(o);
}

Run diagnose_scan(synth::Options o, const std::vector<std::string> &effects, int grid = 8) {
    for (const auto &e : effects) synth::add_effect(o, e);
    synth::Scan scan = synth::synthesize(o);
    Dataset d = make_dataset(scan.experiment, scan.clouds, "synth-measured");
    auto engine = make_cpu_engine();
    diagnose::Options opts;
    opts.grid = grid;
    return {report::diagnosis_json(diagnose::diagnose(d, opts, *engine)), scan.truth};
}

Run diagnose_measured(const std::string &material, std::uint64_t seed, const std::vector<std::string> &effects,
                      const std::string &digits_law = "exponential", double max_digits = 4095) {
    synth::Options o;
    o.material = material;
    o.seed = seed;
    o.digits_law = digits_law;
    o.max_digits = max_digits;
    return diagnose_scan(o, effects);
}

// A scan of a real shape under a beam or a range report that fitmat's model does not share.
Run diagnose_receiver(const std::string &material, std::uint64_t seed, const std::string &profile, const std::string &range_report,
                      const std::vector<std::string> &effects) {
    synth::Options o;
    o.material = material;
    o.seed = seed;
    o.beam_profile = profile;
    o.range_report = range_report;
    return diagnose_scan(o, effects);
}

const nlohmann::json *finding(const nlohmann::json &report, const std::string &effect) {
    for (const auto &f : report["findings"])
        if (f["effect"] == effect) return &f;
    return nullptr;
}

// What the diagnosis named about the sensor and the geometry, less synth's own threshold
// (every synth scan has one, its truth says where), found within 5 % of its reading.
std::set<std::string> sensor_or_geometry(const Run &r) {
    std::set<std::string> s;
    for (const auto &f : r.report["findings"]) {
        const std::string e = f["effect"];
        if (e == "specular_lobe" || e == "subcell_feature") continue;
        // In the sensor's own readings where its law is not the engine's ('readings').
        const auto &p = f.contains("readings") ? f["readings"] : f["parameters"];
        if (e == "detection_threshold" && std::abs(double(p["threshold_digits"]) - double(r.truth["sensor"]["threshold_digits"])) <
                                              0.05 * double(r.truth["sensor"]["threshold_digits"]))
            continue;
        s.insert(e);
    }
    return s;
}

} // namespace

TEST_CASE("on a null scan of a real shape, the offset the family prefers is explained by a free shape", "[diagnose][offfamily][slow]") {
    // A MERL alumina oxide with nothing hidden: the diffuse base bends less at grazing
    // incidence than the measured curve, and against the family a turntable offset of
    // about 1.9 deg bought 23 % held-out gain by moving every step along the curve. Under a
    // free curve along the angle, where the offset is searched, it gains nothing.
    Run r = diagnose_measured("measured:merl/alumina-oxide", 1, {});
    INFO(r.report["findings"].dump());
    CHECK(sensor_or_geometry(r).empty());
    bool tested = false;
    for (const auto &c : r.report["candidates"])
        if (c["effect"] == "angle_offset" && c.contains("free_shape")) {
            tested = true;
            CHECK_FALSE(c["free_shape"]["passes"].get<bool>());
            CHECK(double(c["free_shape"]["gain"]) < 0.01);
            // Its value lies within two of its standard errors of 0 or 0.1 deg.
            CHECK(std::abs(double(c["free_shape"]["offset_deg"])) < std::max(0.1, 2 * double(c["free_shape"]["uncertainty"])));
        }
    CHECK(tested);
}

TEST_CASE("a turntable offset on a real shape is named through the free shape", "[diagnose][offfamily][slow]") {
    for (double offset : {-1.5, 1.5}) {
        CAPTURE(offset);
        Run r = diagnose_measured("measured:merl/alumina-oxide", 2, {"angle_offset=" + std::to_string(offset)});
        INFO(r.report["findings"].dump());
        const auto *f = finding(r.report, "angle_offset");
        REQUIRE(f);
        CHECK((*f)["free_shape"]["passes"].get<bool>());
        // Within three of its own standard errors, and 0.3 deg.
        const double u = (*f)["uncertainty"]["offset_deg"];
        CHECK(std::abs(double((*f)["parameters"]["offset_deg"]) - offset) < std::max(0.3, 3 * u));
        auto others = sensor_or_geometry(r);
        others.erase("angle_offset");
        CHECK(others.empty());
    }
}

TEST_CASE("a holder tilt on a real shape is named through the free shape", "[diagnose][offfamily][slow]") {
    Run r = diagnose_measured("measured:rgl-isotropic/acrylic_felt_purple_rgb", 3, {"holder_tilt=2.0"});
    INFO(r.report["findings"].dump());
    const auto *f = finding(r.report, "holder_tilt");
    REQUIRE(f);
    CHECK((*f)["free_shape"]["passes"].get<bool>());
    const double u = (*f)["uncertainty"]["tilt_deg"];
    CHECK(std::abs(double((*f)["parameters"]["tilt_deg"]) - 2.0) < std::max(0.3, 3 * u));
}

TEST_CASE("a holder tilt on a glossy real shape is named beside a raised threshold", "[diagnose][offfamily][slow]") {
    // An RGL golden yellow paint with a -1.11 deg tilt and a 1672-digit threshold: the lobe
    // and the threshold are named first, and the tilt is searched beside the threshold. With
    // the threshold in the free shape, the fit near the vanishing angle moved the tilt's score
    // more than the tilt did (-0.66 +- 0.69, not named); under a linear receiver's free shape
    // the tilt is as plain as before the threshold.
    Run r = diagnose_measured("measured:rgl-isotropic/vch_golden_yellow_rgb", 1, {"holder_tilt=-1.1085", "detection_threshold=1671.9301"});
    INFO(r.report["findings"].dump());
    const auto *f = finding(r.report, "holder_tilt");
    REQUIRE(f);
    REQUIRE(finding(r.report, "detection_threshold"));
    CHECK((*f)["free_shape"]["passes"].get<bool>());
    const double u = (*f)["uncertainty"]["tilt_deg"];
    CHECK(std::abs(double((*f)["parameters"]["tilt_deg"]) + 1.1085) < std::max(0.3, 3 * u));   // as the tilt test above
    auto others = sensor_or_geometry(r);
    others.erase("holder_tilt");
    others.erase("detection_threshold");
    CHECK(others.empty());
}

TEST_CASE("a tilt that the power favours and the returns' ranges refute is not named", "[diagnose][offfamily][slow]") {
    // An RGL golden yellow paint with a 2 deg tilt, each of the plate's returns then moved along its ray
    // onto the nominal plate's plane, with the datasheet's range noise: the readings keep the
    // tilt's incidence-angle map, the ranges say the plate was never tilted. A receiver whose
    // range and power disagree so is not one any candidate describes, and the ranges, which
    // see the pose directly, have the last word (Selection::shape_passes).
    synth::Scan scan = scan_of("measured:rgl-isotropic/vch_golden_yellow_rgb", 1, {"holder_tilt=2"});
    std::mt19937_64 rng(11);   // fixed seed: the same range noise every run
    std::normal_distribution<double> noise(0, scan.experiment.sensor.range_noise_m);
    for (std::size_t k = 0; k < scan.clouds.size(); ++k) {
        const glm::dmat4 to_sample = glm::affineInverse(scan.experiment.steps[k].sample_to_sensor);
        const glm::dvec3 o_s(to_sample * glm::dvec4(0, 0, 0, 1));
        for (PlyVertex &v : scan.clouds[k]) {
            const glm::dvec3 x(v.x, v.y, v.z);
            const glm::dvec3 q(to_sample * glm::dvec4(x, 1));
            if (std::abs(q.z) > 0.01) continue;   // the holder, the clamps, the wall
            const glm::dvec3 d = glm::dmat3(to_sample) * glm::normalize(x);
            if (!(d.z < 0)) continue;
            const double r = -o_s.z / d.z + noise(rng);   // along the ray to the nominal plane
            const glm::dvec3 y = glm::normalize(x) * r;
            v.x = y.x, v.y = y.y, v.z = y.z;
        }
    }
    Dataset d = make_dataset(scan.experiment, scan.clouds, "synth-ranges-nominal");
    auto engine = make_cpu_engine();
    diagnose::Options opts;
    opts.grid = 8;
    opts.candidates = {"holder_tilt"};
    const nlohmann::json j = report::diagnosis_json(diagnose::diagnose(d, opts, *engine));
    INFO(j["candidates"].dump());
    CHECK(finding(j, "holder_tilt") == nullptr);
    REQUIRE(!j["candidates"].empty());
    const auto &fs = j["candidates"][0]["free_shape"];
    // The power's own signature: the search finds a tilt of the hidden one's sign (the
    // returns' positions moved with their ranges, so not its size), and would pass on it.
    CHECK(double(fs["tilt_deg"]) > 0.5);
    CHECK(double(fs["z"]) > opts.min_z);
    CHECK(double(fs["range_chi2_after"]) > double(fs["range_chi2_before"]));
    CHECK_FALSE(fs["passes"].get<bool>());
}

TEST_CASE("beside a threshold a pose is searched as under a linear receiver, on a mirror too", "[diagnose][offfamily][slow]") {
    // A MERL chrome with nothing hidden: its returns vanish a few degrees from normal
    // incidence. With synth's threshold in the free shape, the tilt's search beside it
    // favoured 6.2 deg by 28 % (z 22), which only the returns' ranges refuted. The search
    // sees no threshold: after the threshold's stage it is the first stage's, and names
    // nothing. Three candidates: the others do not change the stages that matter here, and
    // cost time.
    const synth::Scan scan = scan_of("measured:merl/chrome", 1, {});
    Dataset d = make_dataset(scan.experiment, scan.clouds, "synth-measured");
    auto engine = make_cpu_engine();
    diagnose::Options opts;
    opts.grid = 8;
    opts.candidates = {"detection_threshold", "holder_tilt", "specular_lobe"};
    const nlohmann::json j = report::diagnosis_json(diagnose::diagnose(d, opts, *engine));
    INFO(j["candidates"].dump());
    CHECK(finding(j, "holder_tilt") == nullptr);
    const auto *thr = finding(j, "detection_threshold");
    REQUIRE(thr);
    std::vector<nlohmann::json> searches;
    for (const auto &c : j["candidates"])
        if (c["effect"] == "holder_tilt") searches.push_back(c["free_shape"]);
    REQUIRE(searches.size() >= 2);   // before and beside the threshold
    for (auto &s : searches) s.erase("seconds");
    CHECK(searches[1] == searches[0]);
    CHECK(std::abs(double(searches[1]["tilt_deg"])) <= 2 * double(searches[1]["uncertainty"]));
}

TEST_CASE("a raised threshold on a real shape lies within the uncertainty that the free shape widens", "[diagnose][offfamily][slow]") {
    // An RGL napoli paint with a 1696-digit threshold: the family places it 39 digits high
    // with a standard error of 7 from its curvature and folds; the free shape places it
    // 11 digits high, and the difference enters the uncertainty (docs/method.md).
    const double hidden = 1696.4477;
    Run r = diagnose_measured("measured:rgl-isotropic/colodur_napoli_4f_rgb", 1, {"detection_threshold=1696.4477"});
    INFO(r.report["findings"].dump());
    const auto *f = finding(r.report, "detection_threshold");
    REQUIRE(f);
    const auto &search = (*f)["free_shape"];
    REQUIRE(search.value("search", false));
    CHECK(search["fold_values"].size() == 5);
    const double t = (*f)["parameters"]["threshold_digits"], u = (*f)["uncertainty"]["threshold_digits"];
    const double under_shape = search["threshold_digits"];
    CHECK(u >= std::abs(t - under_shape) / std::sqrt(2.0));
    // Three standard errors: the rate studies' rule for a threshold placed right.
    CHECK(std::abs(t - hidden) <= 3 * u);
}

TEST_CASE("on a 16-bit linear receiver the diagnosis names synth's threshold in the sensor's own readings", "[diagnose][offfamily][slow]") {
    // The engine models any law by an exponential one through its end readings
    // (Sensor::engine_sensor); the threshold's finding gives both. synth's threshold is the
    // power of 1300 digits of the paper's law, 275 readings of this receiver, which black
    // paint's grazing steps reach.
    Run r = diagnose_measured("black_paint", 4, {}, "linear", 65535);
    INFO(r.report["findings"].dump());
    CHECK(sensor_or_geometry(r).empty());
    const auto *f = finding(r.report, "detection_threshold");
    REQUIRE(f);
    REQUIRE(f->contains("readings"));
    const double truth = r.truth["sensor"]["threshold_digits"];
    // Within 5 % of the reading: 5 % in power is about the threshold's own noise.
    CHECK(double((*f)["readings"]["threshold_digits"]) == Approx(truth).epsilon(0.05));
}

TEST_CASE("on a tabulated and on an 8-bit receiver the diagnosis names no sensor or geometry effect", "[diagnose][offfamily][slow]") {
    // synth's receiver has a threshold on every scan, so naming one is no false alarm; where
    // it lands on a real shape is not checked here (the study's 'thresholds_misplaced' counts
    // it: the family's misfit moves it, 4 % of the reading on the table, 4 of 255 digits at
    // 8 bits on this scan).
    for (auto [law, bits] : {std::pair<const char *, double>{"table", 4095}, {"exponential", 255}}) {
        CAPTURE(law, bits);
        Run r = diagnose_measured("measured:merl/alumina-oxide", 5, {}, law, bits);
        INFO(r.report["findings"].dump());
        auto n = sensor_or_geometry(r);
        n.erase("detection_threshold");
        CHECK(n.empty());
    }
}

TEST_CASE("a reading outside a tabulated law is an error naming the cloud", "[offfamily]") {
    synth::Options o;
    o.material = "white_paint";
    o.digits_law = "table";
    o.steps = 3;
    synth::Scan scan = synth::synthesize(o);
    test::TempDir dir;
    synth::write_scan(scan, dir / "scan");
    CHECK_NOTHROW(read_dataset(dir / "scan"));
    // A table that stops below the scan's brightest readings.
    nlohmann::json j = nlohmann::json::parse(std::ifstream(dir / "scan" / "experiment.json"));
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 1000}}, {"power_w", {1e-6, 1e-3}}};
    std::ofstream(dir / "scan" / "experiment.json") << j.dump();
    try {
        (void)read_dataset(dir / "scan");
        FAIL("no error");
    } catch (const Error &e) {
        CHECK(e.kind() == ErrorKind::bad_input);
        CHECK_THAT(e.what(), Catch::Contains("steps/000.ply") && Catch::Contains("outside sensor.power_from_digits' table"));
    }
}

TEST_CASE("under a top-hat or an elliptical beam, or strongest-return ranges, a null scan gets no sensor or geometry finding",
          "[diagnose][offfamily][slow]") {
    // fitmat's model has a round Gaussian beam (sigma a quarter of the divergence) and
    // power-weighted ranges; synth's top-hat has the same second moment, its elliptical beam
    // the same area, and a strongest-return receiver reports one part of the footprint.
    for (auto [profile, ranges] : {std::pair<const char *, const char *>{"tophat", "mean"}, {"elliptical", "mean"}, {"gaussian", "strongest"}}) {
        CAPTURE(profile, ranges);
        Run r = diagnose_receiver("measured:merl/alumina-oxide", 6, profile, ranges, {});
        INFO(r.report["findings"].dump());
        CHECK(sensor_or_geometry(r).empty());
    }
}

TEST_CASE("a turntable offset is named under a top-hat beam with strongest-return ranges", "[diagnose][offfamily][slow]") {
    Run r = diagnose_receiver("measured:rgl-isotropic/acrylic_felt_purple_rgb", 7, "tophat", "strongest", {"angle_offset=-1.2"});
    INFO(r.report["findings"].dump());
    const auto *f = finding(r.report, "angle_offset");
    REQUIRE(f);
    const double u = (*f)["uncertainty"]["offset_deg"];
    CHECK(std::abs(double((*f)["parameters"]["offset_deg"]) + 1.2) < std::max(0.3, 3 * u));
    auto others = sensor_or_geometry(r);
    others.erase("angle_offset");
    CHECK(others.empty());
}

TEST_CASE("a ceiling beside a turntable offset on real shapes is named from the readings' plateau", "[diagnose][offfamily][slow]") {
    // Two of the pair study's scans (seed 1) whose ceiling the grids' candidate missed although
    // it clipped over a tenth of the returns: a green and a silver metallic paint.
    for (const auto &[material, offset, ceiling] : {std::tuple{"measured:merl/green-metallic-paint", 0.7, 2211.8},
                                                    std::tuple{"measured:merl/silver-metallic-paint", -1.0, 2568.5}}) {
        CAPTURE(material);
        Run r = diagnose_measured(material, 1, {"angle_offset=" + std::to_string(offset), "saturation=" + std::to_string(ceiling)});
        INFO(r.report["findings"].dump());
        const auto *c = finding(r.report, "saturation");
        REQUIRE(c);
        // Synth's readings are whole digits: the plateau sits on the ceiling's reading.
        CHECK(std::abs(double((*c)["parameters"]["ceiling_digits"]) - ceiling) <= 1.0);
        // Named from the plateau alone: its held-out gain on the grids is reported, not
        // required (on the silver paint the family's misfit leaves it at -0.2 %).
        CHECK(int((*c)["evidence"]["returns_on_top_reading"]) >= 50);
        const auto *o = finding(r.report, "angle_offset");
        REQUIRE(o);
        CHECK(std::abs(double((*o)["parameters"]["offset_deg"]) - offset) < std::max(0.2, 3 * double((*o)["uncertainty"]["offset_deg"])));
        auto others = sensor_or_geometry(r);
        others.erase("angle_offset");
        others.erase("saturation");
        CHECK(others.empty());
    }
}

TEST_CASE("a pose that only reshuffles a family's misfit is not named on the family's quasi-BIC", "[diagnose][offfamily][slow]") {
    // A MERL green metallic paint under a 3 mrad beam and a 2200-digit ceiling, nothing else
    // hidden, at the default grid: the family misfits the shape beside the lobe and the
    // ceiling, and a 0.03 deg offset (z 3.4 under the free shape, the family's quasi-BIC
    // down by 1060) gained 0.09 % of the free shape's likelihood, under the 0.2 % a pose on
    // that path needs (shape_gain_with_family).
    synth::Options o;
    o.material = "measured:merl/green-metallic-paint";
    o.seed = 1;
    Run r = diagnose_scan(o, {"beam_divergence=3", "saturation=2200"}, 16);
    const diagnose::Options opts;   // the rule's defaults
    INFO(r.report["findings"].dump());
    const auto named = sensor_or_geometry(r);
    CHECK(named.count("beam_divergence") == 1);
    CHECK(named.count("saturation") == 1);
    CHECK(named.count("angle_offset") == 0);
    CHECK(named.count("holder_tilt") == 0);
    // The offset was searched, and what kept it out is its gain, not its z.
    bool tested = false;
    for (const auto &c : r.report["candidates"])
        if (c["effect"] == "angle_offset" && c.contains("free_shape") && double(c["free_shape"]["z"]) > opts.min_z) {
            tested = true;
            CHECK(double(c["free_shape"]["gain_likelihood"]) < opts.shape_gain_with_family);
            CHECK_FALSE(c["free_shape"]["passes"].get<bool>());
        }
    CHECK(tested);
}

TEST_CASE("a threshold ruled out beside an unmodelled offset is tried again once the offset is named", "[diagnose][offfamily][slow]") {
    // The offset + threshold study's tungsten carbide (seed 1): at the first stage, with the
    // -2 deg offset not yet in the model, the threshold's fit came out at 0 +- 87 digits and was
    // ruled out by its interval; beside the named offset it lies near synth's 1656 digits.
    const double threshold = 1655.8964;
    Run r = diagnose_measured("measured:merl/tungsten-carbide", 1, {"angle_offset=-2.0071", "detection_threshold=" + std::to_string(threshold)});
    INFO(r.report["findings"].dump());
    const auto *o = finding(r.report, "angle_offset");
    REQUIRE(o);
    CHECK(std::abs(double((*o)["parameters"]["offset_deg"]) + 2.0071) < std::max(0.2, 3 * double((*o)["uncertainty"]["offset_deg"])));
    const auto *t = finding(r.report, "detection_threshold");
    REQUIRE(t);
    CHECK(std::abs(double((*t)["parameters"]["threshold_digits"]) - threshold) < 3 * double((*t)["uncertainty"]["threshold_digits"]));
    // It was tried, and ruled out, before the offset was named.
    bool ruled_out_first = false;
    for (const auto &c : r.report["candidates"])
        if (c["effect"] == "detection_threshold" && int(c["stage"]) == 1 && c.contains("why_not"))
            ruled_out_first = std::string(c["why_not"]).find("interval") != std::string::npos;
    CHECK(ruled_out_first);
}
