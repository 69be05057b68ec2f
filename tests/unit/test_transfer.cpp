// Corrected materials transfer: a material fitted on scan A under the corrections
// of A's diagnosis predicts a second scan B of the same sample better than one fitted
// without them when A's turntable zero was off, its holder tilted, its sensor clipped or
// its threshold was raised, and no worse when A had no effect or a wider beam (recorded,
// not applied). B turns the holder about the other axis, has no effect, and shares A's
// seed and so its texture.
// The diagnosis sees only A; the truth is not read.
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/fit/fit.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

#include <limits>

using namespace fitmat;

namespace {

Dataset scan(std::uint64_t seed, const std::vector<std::string> &effects, bool other_axis) {
    synth::Options o;
    o.material = "white_paint";
    o.seed = seed;
    o.horizontal_axis = other_axis;
    for (const auto &e : effects) synth::add_effect(o, e);
    synth::Scan s = synth::synthesize(o);
    return make_dataset(s.experiment, s.clouds, other_axis ? "B" : "A");
}

struct Transfer {
    Corrections corrections;
    double corrected_rmse, uncorrected_rmse;
    std::vector<float> corrected_factors, uncorrected_factors;   // the materials' factor tables
    // Where a beam was measured: the corrected material's error with that beam applied to
    // the factors' simulation as well (NaN where none was measured).
    double beam_applied_rmse = std::numeric_limits<double>::quiet_NaN();
};

// RMSE (W) of each material's prediction of B's 16 x 16 grids over B's step limit. With
// `candidates`, the diagnosis tries only those (`fitmat diagnose --effects`), to keep a
// test short; selection among all of them is tested in test_diagnose.cpp.
Transfer transfer(std::uint64_t seed, const std::vector<std::string> &effects, const std::vector<std::string> &candidates = {}) {
    const Dataset a = scan(seed, effects, false), b = scan(seed, {}, true);
    auto engine = make_cpu_engine();
    FitOptions o;
    o.grid = 16;
    o.folds = 0;
    o.compare_encodings = false;
    Transfer t;
    if (candidates.empty()) {
        t.corrections = diagnose::corrections(diagnose::diagnose_for_fit(a, o.grid, *engine).diagnosis);
    } else {
        diagnose::Options d;
        d.grid = o.grid;
        d.candidates = candidates;
        t.corrections = diagnose::corrections(diagnose::diagnose(a, d, *engine));
    }
    const GridSet ref = compute_grids(b, o.grid);
    const Layout L = make_layout(b.experiment, ref.spec, o.simulation);
    auto predict = [&](const FitOptions &fo, std::vector<float> *factors = nullptr) {
        Material m = fit_dataset(a, fo, *engine).material;
        if (factors) *factors = m.factors.values;
        SimGrids sim = simulate_material(*engine, L, m);   // B's own sensor and poses: no corrections of A
        return compare_power(ref.power, std::span<const float>(sim.power), ref.cells(), ref.step_limit).mean_rmse;
    };
    t.uncorrected_rmse = predict(o, &t.uncorrected_factors);
    o.corrections = t.corrections;
    t.corrected_rmse = predict(o, &t.corrected_factors);
    if (t.corrections.measured_divergence_mrad >= 0) {
        o.corrections.divergence_mrad = t.corrections.measured_divergence_mrad;
        t.beam_applied_rmse = predict(o);
    }
    return t;
}

} // namespace

TEST_CASE("a material corrected for a turntable offset predicts a second scan better", "[diagnose][transfer][slow]") {
    Transfer t = transfer(21, {"angle_offset=2.0"});
    REQUIRE(t.corrections.effects == std::vector<std::string>{"angle_offset"});
    CHECK(t.corrections.offset_deg == Approx(2.0).margin(0.5));   // the diagnosis test's tolerance
    // 5% is well clear of the run-to-run change of an identical fit, which is zero:
    // everything is seeded.
    CHECK(t.corrected_rmse < 0.95 * t.uncorrected_rmse);
}

TEST_CASE("a material corrected for a holder tilt predicts a second scan better", "[diagnose][transfer][slow]") {
    Transfer t = transfer(43, {"holder_tilt=4.0"}, {"holder_tilt"});
    REQUIRE(t.corrections.effects == std::vector<std::string>{"holder_tilt"});
    CHECK(t.corrections.tilt_deg == Approx(4.0).margin(0.4));   // the diagnosis test's tolerance
    CHECK(t.corrected_rmse < 0.95 * t.uncorrected_rmse);       // as for the offset
}

TEST_CASE("a material corrected for a ceiling predicts a second scan better", "[diagnose][transfer][slow]") {
    // B's sensor clips at its datasheet's max_digits: the uncorrected material carries A's
    // clipping into every cell that A's ceiling flattened.
    Transfer t = transfer(45, {"saturation=1850"}, {"saturation"});
    REQUIRE(t.corrections.effects == std::vector<std::string>{"saturation"});
    CHECK(t.corrections.ceiling_digits == Approx(1850).margin(10));   // the diagnosis test's tolerance
    CHECK(t.corrected_rmse < 0.95 * t.uncorrected_rmse);
}

TEST_CASE("a material corrected for a raised detection threshold predicts a second scan better", "[diagnose][transfer][slow]") {
    // The correction removes the survivors' upward bias only in the windows near the
    // threshold's transition, a small share of B's: `studies/transfer.sh`, which predicts B
    // under B's own 1300-digit threshold, measures 0.8 % on this scan (studies/transfer.sh). Everything
    // is seeded, so the comparison is exact, not statistical; only the direction is asked.
    Transfer t = transfer(44, {"detection_threshold=1700"}, {"detection_threshold"});
    REQUIRE(t.corrections.effects == std::vector<std::string>{"detection_threshold"});
    CHECK(t.corrections.threshold_digits == Approx(1700).margin(15));   // the diagnosis test's tolerance
    CHECK(t.corrected_rmse < t.uncorrected_rmse);
}

TEST_CASE("a beam measured wider than the datasheet is recorded and not applied to the factors", "[diagnose][transfer][slow]") {
    // Simulated under the measured beam, the factors deconvolve A's grids and carry A's
    // noise, amplified, into B (docs/limits.md): the beam is
    // recorded, and the material is the one fitted without it.
    Transfer t = transfer(46, {"beam_divergence=8"}, {"beam_divergence"});
    REQUIRE(t.corrections.effects == std::vector<std::string>{"beam_divergence"});
    CHECK(t.corrections.measured_divergence_mrad > 1.5);
    CHECK(t.corrections.divergence_mrad < 0);
    CHECK(t.corrections.json().contains("not_applied"));
    // Not applied: the corrected material's factors are the uncorrected one's, value for value.
    CHECK(t.corrected_factors == t.uncorrected_factors);
    // Why it is not applied: applied, the material predicts B worse than without it. This
    // is studies/transfer.sh's figure (run with -s to see the values); seeded, so exact.
    CHECK(t.beam_applied_rmse > t.corrected_rmse);
}

TEST_CASE("without a hidden effect, the corrected material predicts a second scan no worse", "[diagnose][transfer][slow]") {
    Transfer t = transfer(31, {});
    // The detection threshold every LiDAR has may be found; a correction for it must not hurt.
    for (const auto &e : t.corrections.effects) CHECK(e == "detection_threshold");
    CHECK(t.corrected_rmse <= 1.01 * t.uncorrected_rmse);
}

TEST_CASE("a material fitted under a noisy threshold's correction matches the sample where its returns vanish", "[transfer]") {
    // The fit is given the sensor that made the scan: a 1700-digit threshold with synth's
    // threshold noise, and synth's speckle as the log-normal of the same spread (fm/sensor.h:
    // sigma_s = speckle / ln base digits, shift = ln base sigma_s^2). So the material must
    // describe the sample itself, which the same scan without noise or threshold shows.
    synth::Options o;
    o.material = "white_paint";
    o.seed = 44;
    synth::add_effect(o, "detection_threshold=1700");
    synth::Scan s = synth::synthesize(o);
    const Dataset a = make_dataset(s.experiment, s.clouds, "A");
    synth::Options clean = o;
    clean.effects.clear();
    clean.noise = false;
    clean.threshold_digits = 0;
    synth::Scan t = synth::synthesize(clean);
    const GridSet truth = compute_grids(make_dataset(t.experiment, t.clouds, "truth"), 16);

    const double ln_base = std::log(s.experiment.sensor.power_base), speckle_digits = o.speckle / ln_base;
    FitOptions fo;
    fo.grid = 16;
    fo.folds = 0;
    fo.compare_encodings = false;
    fo.values = fo.roughnesses = 16;
    fo.corrections.effects = {"detection_threshold"};
    fo.corrections.threshold_digits = 1700;
    fo.corrections.noise_digits = std::hypot(o.threshold_noise_digits, speckle_digits);
    fo.corrections.speckle_shift_digits = ln_base * speckle_digits * speckle_digits;
    auto engine = make_cpu_engine();
    FitResult r = fit_dataset(a, fo, *engine);
    const GridSet &ref = r.reference;
    SimGrids m = simulate_material(*engine, make_layout(a.experiment, ref.spec, fo.simulation), r.material);   // no sensor

    // Mean relative difference to the truth over the windows, at each one's last measured
    // step (the fewest survivors, the largest bias) and at the three before it.
    double last = 0, before = 0, measured_bias = 0;
    int n_last = 0, n_before = 0;
    for (int k = 0; k < ref.cells(); ++k) {
        int end = -1;
        for (int st = 0; st < ref.step_limit; ++st)
            if (std::isfinite(ref.power[ref.at(st, k)])) end = st;
        for (int back = 0; back < 4 && end - back >= 0; ++back) {
            const int st = end - back;
            const double tv = truth.power[truth.at(st, k)], mv = m.power[m.at(0, st, k)], rv = ref.power[ref.at(st, k)];
            if (!(std::isfinite(tv) && std::isfinite(mv) && std::isfinite(rv))) continue;
            if (back == 0) { last += mv / tv - 1; measured_bias += rv / tv - 1; ++n_last; }
            else { before += mv / tv - 1; ++n_before; }
        }
    }
    REQUIRE(n_last > 100);
    last /= n_last;
    before /= n_before;
    measured_bias /= n_last;
    INFO("material - truth at the last step " << 100 * last << " %, before it " << 100 * before << " %; the scan's survivors "
                                              << 100 * measured_bias << " %");
    // The survivors of the last step are biased high (about 1.5 % here): a correction
    // must remove bias, not add to it. Over seeds 40-47 (a throwaway copy of this test,
    // 2026-12-20) the material at the windows' last steps came out 0.6 % low on average
    // with a spread of 0.7 % from seed to seed (the same before and after the footprints
    // became spirals), and at the three steps before them 0.3 % low with 0.35 %: the
    // windows share the fit's factors, so their errors do not average out as independent
    // windows' would (0.3 % for 100+ of them). 2 % and 1 % are two spreads beyond those
    // means; this seed reads -1.1 % and -0.5 %. Before the ratios were held at the curves'
    // ends, the material was 5 % high here.
    CHECK(measured_bias > 0.005);
    CHECK(std::abs(last) < 0.02);
    CHECK(std::abs(before) < 0.01);
}
