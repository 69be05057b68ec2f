#include <fitmat/grid/metrics.h>

#include <catch2/catch.hpp>

#include <cmath>

using namespace fitmat;

TEST_CASE("metrics ignore steps past the step limit and positions without reference values") {
    const double nan = kNoValue;
    // 3 steps x 2 cells; step 2 is past the limit and would dominate if counted.
    std::vector<double> ref = {1.0, nan, 2.0, 4.0, 1.0, 1.0};
    std::vector<double> sim = {1.5, 9.0, 1.0, 4.0, 100, 100};
    GridMetrics m = compare_power(ref, sim, 2, 2);
    // Cell 0: errors 0.5, -1 -> MAE 0.75, MRE (0.5/1 + 1/2)/2 = 0.5, RMSE sqrt(1.25/2).
    CHECK(m.mae[0] == Approx(0.75));
    CHECK(m.mre[0] == Approx(0.5));
    CHECK(m.rmse[0] == Approx(std::sqrt(1.25 / 2)));
    // Cell 1: only step 1 (step 0 has no reference value), error 0.
    CHECK(m.samples[1] == 1);
    CHECK(m.rmse[1] == Approx(0.0));
    CHECK(m.mean_rmse == Approx(std::sqrt(1.25 / 2) / 2));
    CHECK(m.reward == Approx(1 / m.mean_rmse));
}

TEST_CASE("a simulated grid without a value counts as zero power") {
    std::vector<double> ref = {2.0}, sim = {kNoValue};
    GridMetrics m = compare_power(ref, sim, 1, 1);
    CHECK(m.mae[0] == Approx(2.0));
    CHECK(m.mre[0] == Approx(1.0));
}
