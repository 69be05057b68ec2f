// The beam's width from the plate's edges (lib/fitmat/diagnose/knife_edge.h), on synth scans.
// synth's beam is a sunflower spiral of sub-rays whose spread is the nominal Gaussian's
// (engine/layout.h, beam_footprint); with 256 of them a straight edge crossing it sees a
// Gaussian's share closely, and the fit's divergence grid is an eighth of an octave (9%)
// apart: hence 15%. The tests read
// the truth only to check the answer; 50 steps (0-49 deg) hold every step the measurement
// uses (its widest candidate footprint fits its window only below about 48 deg).
#include "helpers.h"

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/diagnose/knife_edge.h>
#include <fitmat/report/diagnosis_report.h>
#include <fitmat/scan/dataset.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

#include <cmath>
#include <fstream>
#include <iterator>

using namespace fitmat;

namespace {

Dataset fine_beam_scan(std::uint64_t seed, const std::vector<std::string> &effects) {
    synth::Options o;
    o.material = "white_paint";
    o.seed = seed;
    o.steps = 50;
    o.subrays = 256;
    for (const auto &e : effects) synth::add_effect(o, e);
    synth::Scan scan = synth::synthesize(o);
    return make_dataset(scan.experiment, scan.clouds, "synth-white_paint");
}

} // namespace

TEST_CASE("the knife edge measures a beam wider than the datasheet and the datasheet's own", "[diagnose][knife_edge]") {
    const Dataset wide = fine_beam_scan(9, {"beam_divergence=6"});
    const diagnose::KnifeEdge k = diagnose::measure_knife_edge(wide.experiment, wide.steps);
    REQUIRE(k.measured);
    CHECK(k.divergence_mrad == Approx(6).epsilon(0.15));
    CHECK(k.lo_mrad <= k.divergence_mrad);
    CHECK(k.hi_mrad >= k.divergence_mrad);
    CHECK(k.wider());
    CHECK(k.gain > 0);
    CHECK(k.heldout_rmse_measured < k.heldout_rmse_datasheet);
    // The plate's two edges across the sweep (synth's plate: 60 mm from the centre), and
    // not the top and bottom, where the clamps stand.
    REQUIRE(k.edges.size() == 2);
    for (const auto &e : k.edges) {
        CHECK(e.axis == "u");
        CHECK(std::abs(std::abs(e.position_m) - 0.06) < 5e-4);
    }

    // The crossing follows the measured beam's Gaussian share, not the datasheet's. The
    // bins' means scatter with the texture and the speckle (5 %) of the returns in them:
    // 0.1 RMS is several times that, and the datasheet's curve misses by far more.
    REQUIRE(k.profile_z.size() > 20);
    double to_fit = 0, to_sheet = 0;
    for (std::size_t i = 0; i < k.profile_z.size(); ++i) {
        const double z = k.profile_z[i], y = k.profile_share[i];
        to_fit += std::pow(y - 0.5 * std::erfc(z * k.datasheet_mrad / k.divergence_mrad / std::sqrt(2.0)), 2);
        to_sheet += std::pow(y - 0.5 * std::erfc(z / std::sqrt(2.0)), 2);
    }
    to_fit = std::sqrt(to_fit / double(k.profile_z.size()));
    to_sheet = std::sqrt(to_sheet / double(k.profile_z.size()));
    CAPTURE(to_fit, to_sheet);
    CHECK(to_fit < 0.1);
    CHECK(to_sheet > 2 * to_fit);

    const Dataset plain = fine_beam_scan(9, {});
    const diagnose::KnifeEdge n = diagnose::measure_knife_edge(plain.experiment, plain.steps);
    REQUIRE(n.measured);
    CHECK(n.divergence_mrad == Approx(plain.experiment.sensor.beam_divergence_mrad).epsilon(0.15));
    CHECK_FALSE(n.wider());
}

TEST_CASE("the knife edge measures the beam beside a turntable offset, which it fits as a nuisance", "[diagnose][knife_edge]") {
    // A 2 deg offset moves the edges across the sample by u tan(theta) per radian (2 mm at
    // 60 mm and 45 deg), as much as the footprint is wide: under the nominal poses the edge
    // is in the wrong place at every step.
    const Dataset d = fine_beam_scan(10, {"beam_divergence=4", "angle_offset=2"});
    const diagnose::KnifeEdge k = diagnose::measure_knife_edge(d.experiment, d.steps);
    REQUIRE(k.measured);
    CHECK(k.divergence_mrad == Approx(4).epsilon(0.15));
    // The search's step is 0.1 deg; 0.3 deg, as the edges' positions trade against it.
    CHECK(k.offset_deg == Approx(2).margin(0.3));
    CHECK(k.wider());

    diagnose::KnifeEdgeOptions nominal;
    nominal.fit_pose = false;
    const diagnose::KnifeEdge s = diagnose::measure_knife_edge(d.experiment, d.steps, nominal);
    REQUIRE(s.measured);
    // Under the nominal poses the beam comes out further from the truth (3.1 mrad here).
    CHECK(std::abs(s.divergence_mrad - 4) > std::abs(k.divergence_mrad - 4));
}

TEST_CASE("the diagnosis names the measured beam and its report plots the crossing", "[diagnose][knife_edge][slow]") {
    const Dataset d = fine_beam_scan(9, {"beam_divergence=6"});
    auto engine = make_cpu_engine();
    diagnose::Options opts;
    opts.grid = 16;
    opts.candidates = {"beam_divergence"};
    diagnose::Problem P(d, opts.grid, *engine, opts.simulation);
    const diagnose::Diagnosis dg = diagnose::diagnose(P, opts);
    const nlohmann::json j = report::diagnosis_json(dg);
    REQUIRE(j["findings"].size() == 1);
    const auto &f = j["findings"][0];
    CHECK(f["effect"] == "beam_divergence");
    CHECK(double(f["parameters"]["divergence_mrad"]) == Approx(6).epsilon(0.15));
    CHECK(double(f["heldout_rmse_after"]) < double(f["heldout_rmse_before"]));
    // The model carries it from the start, and no grids' trial of it was run.
    CHECK(dg.stages.at(1).effect == "beam_divergence");
    CHECK(j["candidates"].empty());
    test::TempDir dir;
    report::write_diagnosis_report(dir / "rep", P, dg);
    std::ifstream in(dir / "rep/report.html");
    const std::string page((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    CHECK(page.find("src=\"report_beam_edge.png\"") != std::string::npos);
    CHECK(page.find("wider than the datasheet") != std::string::npos);
    CHECK(std::filesystem::file_size(dir / "rep/report_beam_edge.png") > 1000);
}

TEST_CASE("the knife edge says why where a scan holds no edge", "[diagnose][knife_edge]") {
    // Only the returns inside the ROI: the plate's edges lie beyond it.
    Dataset d = fine_beam_scan(9, {});
    for (auto &s : d.steps)
        std::erase_if(s.points, [&](const SamplePoint &p) { return !d.experiment.roi.contains({p.u, p.v}); });
    const diagnose::KnifeEdge k = diagnose::measure_knife_edge(d.experiment, d.steps);
    CHECK_FALSE(k.measured);
    CHECK_FALSE(k.wider());
    CHECK(k.reason.find("no edge") != std::string::npos);
    CHECK(report::knife_edge_json(k)["reason"] == k.reason);
}

TEST_CASE("the knife edge reads the crossing through a ceiling and under a raised threshold", "[diagnose][knife_edge]") {
    // White paint reads about 1900 digits on the plate and 1600 on the holder behind it. A
    // ceiling at 1850 clips the plate's side of every crossing up to about 45 deg, and a
    // threshold at 1700 loses the holder's side of all of them: the clipped readings enter
    // as censored readings, the lost beams count for their side, and a side that reads
    // nothing has its level tied to the other's (knife_edge.cpp). 20%: as the netting test in test_diagnose.cpp, the
    // divergence grid's 9% and the footprint's finite pattern.
    const Dataset clipped = fine_beam_scan(46, {"beam_divergence=8", "saturation=1850"});
    const diagnose::KnifeEdge c = diagnose::measure_knife_edge(clipped.experiment, clipped.steps);
    REQUIRE(c.measured);
    CHECK(c.divergence_mrad == Approx(8).epsilon(0.2));
    CHECK(c.wider());
    CHECK(c.ceiling_digits == Approx(1850).margin(1));   // the plateau's own reading
    CHECK(c.tie.used);
    long clipped_n = 0;
    for (const auto &e : c.edges) clipped_n += e.clipped;
    CHECK(clipped_n > 100);
    CHECK(report::knife_edge_json(c)["censored"]["ceiling_digits"].is_number());

    const Dataset lost = fine_beam_scan(47, {"beam_divergence=8", "detection_threshold=1700"});
    const diagnose::KnifeEdge t = diagnose::measure_knife_edge(lost.experiment, lost.steps);
    REQUIRE(t.measured);
    CHECK(t.divergence_mrad == Approx(8).epsilon(0.2));
    CHECK(t.wider());
    CHECK(t.tie.used);
    // The interval refits the tied ratio in each resample: the ratio and the divergence
    // trade, and with the ratio held all 400 resamples of this scan picked one grid point,
    // an interval of zero width. It must hold the truth and have width.
    CHECK(t.lo_mrad <= 8);
    CHECK(t.hi_mrad >= 8);
    CHECK(t.lo_mrad < t.hi_mrad);
    long lost_n = 0;
    for (const auto &e : t.edges) lost_n += e.lost;
    CHECK(lost_n > 100);

    // The same ceiling with the datasheet's beam: measured, and no wider one.
    const Dataset ceiling = fine_beam_scan(46, {"saturation=1850"});
    const diagnose::KnifeEdge n = diagnose::measure_knife_edge(ceiling.experiment, ceiling.steps);
    INFO(report::knife_edge_json(n).dump());
    REQUIRE(n.measured);
    CHECK(n.divergence_mrad < 1.5);
    CHECK_FALSE(n.wider());

    // The same threshold with the datasheet's beam: every holder beam is lost and a lost
    // beam is no term of the fit, so the plate's side alone has no crossing to read. The
    // knife edge says so rather than measuring; the diagnosis then names the threshold
    // alone (test_diagnose.cpp, "diagnosis finds a raised detection threshold").
    const Dataset threshold = fine_beam_scan(47, {"detection_threshold=1700"});
    const diagnose::KnifeEdge m = diagnose::measure_knife_edge(threshold.experiment, threshold.steps);
    INFO(report::knife_edge_json(m).dump());
    CHECK_FALSE(m.measured);
    CHECK_FALSE(m.wider());
    CHECK(m.reason.find("lost under the threshold") != std::string::npos);
}
