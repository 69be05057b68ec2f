// Corrected materials transfer (issue 6): a material fitted on scan A under the corrections
// of A's diagnosis predicts a second scan B of the same sample better than one fitted
// without them when A's turntable zero was off, and no worse when A had no effect. B turns
// the holder about the other axis, has no effect, and shares A's seed and so its texture.
// The diagnosis sees only A; the truth is not read.
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/fit/fit.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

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
};

// RMSE (W) of each material's prediction of B's 16 x 16 grids over B's step limit.
Transfer transfer(std::uint64_t seed, const std::vector<std::string> &effects) {
    const Dataset a = scan(seed, effects, false), b = scan(seed, {}, true);
    auto engine = make_cpu_engine();
    FitOptions o;
    o.grid = 16;
    o.folds = 0;
    o.compare_encodings = false;
    Transfer t;
    t.corrections = diagnose::corrections(diagnose::diagnose_for_fit(a, o.grid, *engine).diagnosis);
    const GridSet ref = compute_grids(b, o.grid);
    const Layout L = make_layout(b.experiment, ref.spec, o.simulation);
    auto predict = [&](const FitOptions &fo) {
        Material m = fit_dataset(a, fo, *engine).material;
        SimGrids sim = simulate_material(*engine, L, m);   // B's own sensor and poses: no corrections of A
        return compare_power(ref.power, std::span<const float>(sim.power), ref.cells(), ref.step_limit).mean_rmse;
    };
    t.uncorrected_rmse = predict(o);
    o.corrections = t.corrections;
    t.corrected_rmse = predict(o);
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

TEST_CASE("without a hidden effect, the corrected material predicts a second scan no worse", "[diagnose][transfer][slow]") {
    Transfer t = transfer(31, {});
    // The detection threshold every LiDAR has may be found; a correction for it must not hurt.
    for (const auto &e : t.corrections.effects) CHECK(e == "detection_threshold");
    CHECK(t.corrected_rmse <= 1.01 * t.uncorrected_rmse);
}
