#include "helpers.h"

#include <fitmat/bench/bench.h>
#include <fitmat/engine/engine.h>
#include <fitmat/engine/lanes.h>
#include <fitmat/engine/ray_hits.h>
#include <fitmat/engine/vulkan/context.h>
#include <fitmat/simulate/evaluate_hits.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/synth/materials.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <random>

using namespace fitmat;
using namespace fitmat::test;
using namespace fitmat::kernel;

namespace {

// One central beam onto the sample centre, one step at `angle` degrees.
Experiment one_beam(double angle = 0) {
    Experiment e = small_experiment(1);
    e.sensor.azimuth = {0, 0, 1};
    e.sensor.elevation = {0, 0, 1};
    e.steps[0].sample_to_sensor = turntable_pose(angle);
    return e;
}

SimOptions single_ray() {
    SimOptions o;
    o.subrays = 1;
    return o;
}

bool vulkan_available() { return !vk::list_devices().empty(); }

// Every family, with no lobe, one or two, under a hard and a noisy threshold: 30 variants
// of 1 to 19 sets each, shuffled. A backend that groups sets by variant then meets runs of
// every length at every offset: full, padded and single blocks of 8 (the cpu backend),
// runs that begin and end off its groups of 4 (beams.comp).
std::vector<ParamSet> variant_runs(const Experiment &e, std::mt19937 &rng) {
    std::uniform_real_distribution<float> U(0, 1);
    const int sizes[] = {1, 2, 3, 7, 8, 9, 16, 19};
    const uint lobes[] = {FM_SIMPLE_GLOSSY, FM_GGX_SMITH, FM_BECKMANN_SMITH};
    std::vector<ParamSet> batch;
    for (uint fam = 0; fam < 5; ++fam)
        for (int variant = 0; variant < 4; ++variant)
            for (int i = 0; i < sizes[(fam * 4 + variant) % 8]; ++i) {
                ParamSet p = base_params(fam, 0.05f + 0.9f * U(rng), 0.05f + 0.9f * U(rng), e, 1200.0f + 200 * U(rng));
                p.albedo_scale = 0.8f + 0.4f * U(rng);
                if (variant & 1) {
                    p.lobe_family = lobes[fam % 3];
                    p.lobe_weight = 0.3f * U(rng) + 0.01f;
                    p.lobe_roughness = 0.05f + 0.3f * U(rng);
                    if (i % 2 == 1) {  // a second lobe of the same family: a variant of its own
                        p.lobe2_weight = 0.3f * U(rng) + 0.01f;
                        p.lobe2_roughness = 0.01f + 0.1f * U(rng);
                    }
                }
                if (variant & 2) {
                    p.threshold_sigma_digits = 15;
                    p.speckle_shift_digits = 0.5f;
                    p.ceiling_digits = 1700;
                }
                batch.push_back(p);
            }
    std::shuffle(batch.begin(), batch.end(), rng);
    return batch;
}

// The sets of a batch without a noisy threshold: on them the Vulkan device stores one float
// a return and derives the detections from it (beams.comp's SINGLE), a path of its own.
std::vector<ParamSet> hard_thresholds(const std::vector<ParamSet> &batch) {
    std::vector<ParamSet> hard;
    for (const ParamSet &p : batch)
        if (p.threshold_sigma_digits == 0) hard.push_back(p);
    return hard;
}

// A Vulkan engine with the validation layers on. Where there is no device the test is
// skipped: under ctest, which sets FITMAT_TEST_SKIP_CODE and reads that exit code as
// "skipped" (SKIP_RETURN_CODE, tests/CMakeLists.txt), the process ends with it; run by hand,
// the case warns and returns null. Tests that take the shape run the device's own (a CPU
// driver's on lavapipe) and a GPU's, whose invocations hold one beam and four sets.
std::unique_ptr<Engine> validated_vulkan(VulkanShape shape = VulkanShape::device) {
    if (vulkan_available()) return make_vulkan_engine(-1, true, shape);
    if (const char *code = std::getenv("FITMAT_TEST_SKIP_CODE")) {
        std::fprintf(stderr, "skipped: no Vulkan device (install mesa-vulkan-drivers for lavapipe)\n");
        std::exit(std::atoi(code));
    }
    WARN("skipped: no Vulkan device (install mesa-vulkan-drivers for lavapipe)");
    return nullptr;
}

} // namespace

TEST_CASE("the shared exp and log are accurate to a few float ulp") {
    // fm_exp and fm_log (shaders/fm/common.h) replace the backends' own exp and log so
    // that every backend computes the same; their stated errors are < 1e-8 before float
    // rounding, so 4e-7 relative (a few ulp) is the bound.
    double worst_exp = 0, worst_log = 0;
    for (double x = -86.9; x < 88; x += 0.0137) {
        const double want = std::exp(double(float(x)));
        worst_exp = std::max(worst_exp, std::abs(fm_exp(float(x)) - want) / want);
    }
    for (double x = 1e-30; x < 1e30; x *= 1.0173) {
        const double want = std::log(double(float(x)));
        worst_log = std::max(worst_log, std::abs(fm_log(float(x)) - want) / std::max(std::abs(want), 1.0));
    }
    CHECK(worst_exp < 4e-7);
    CHECK(worst_log < 4e-7);
    CHECK(fm_exp(-200.0f) == Approx(std::exp(-87.0)).epsilon(1e-6));  // clamped, not a denormal
    CHECK(fm_exp(0.0f) == 1.0f);
}

TEST_CASE("Lambert at normal incidence gives K rho/pi / R^2") {
    Experiment e = one_beam();
    Layout L = make_layout(e, make_grid_spec(e.roi, 1), single_ray());
    auto engine = make_cpu_engine();
    for (uint family : {FM_DIFFUSE_CLASSIC, FM_DIFFUSE_FUJII}) {
        ParamSet p = base_params(family, 0.6f, 0.0f, e);
        SimGrids g = engine->simulate(L, {&p, 1}, nullptr);
        double expected = e.sensor.radiometric_constant * 0.6 / M_PI / (1.0 * 1.0);
        CHECK(g.power[0] == Approx(expected).epsilon(1e-6));
        CHECK(g.hits[0] == Approx(1.0));
    }
}

TEST_CASE("roughness 0 of both Oren-Nayar forms equals Lambert at every angle") {
    for (float c = 0.05f; c <= 1.0f; c += 0.05f) {
        CHECK(retro_diffuse_classic(0.7f, 0.0f, c, 1 - c * c) == Approx(0.7 / M_PI).epsilon(1e-6));
        CHECK(retro_diffuse_fujii(0.7f, 0.0f, c, 1 - c * c) == Approx(0.7 / M_PI).epsilon(1e-6));
    }
    // ... and through the engine at 50 degrees: P = K rho/pi cos(theta) / R^2.
    Experiment e = one_beam(50);
    Layout L = make_layout(e, make_grid_spec(e.roi, 1), single_ray());
    ParamSet p = base_params(FM_DIFFUSE_CLASSIC, 0.7f, 0.0f, e);
    SimGrids g = make_cpu_engine()->simulate(L, {&p, 1}, nullptr);
    CHECK(g.power[0] == Approx(e.sensor.radiometric_constant * 0.7 / M_PI * std::cos(50 * M_PI / 180)).epsilon(1e-5));
}

TEST_CASE("GGX at its peak is tint / (4 pi alpha^2)") {
    for (float a : {0.05f, 0.2f, 0.5f}) CHECK(retro_ggx_smith(0.9f, a, 1.0f, 0.0f) == Approx(0.9 / (4 * M_PI * a * a)).epsilon(1e-5));
    // Beckmann shares the peak: D(0) = 1/(pi a^2), G1(0) = 1.
    CHECK(retro_beckmann_smith(0.9f, 0.2f, 1.0f, 0.0f) == Approx(0.9 / (4 * M_PI * 0.04)).epsilon(1e-5));
    // Simple glossy at normal incidence: (n + 1)/(8 pi), n = 2/r^2.
    CHECK(retro_simple_glossy(1.0f, 0.5f, 1.0f, 0.0f) == Approx(9.0 / (8 * M_PI)).epsilon(1e-5));
}

TEST_CASE("a second lobe adds its own term to the beams' power, as a first lobe of its weight and roughness would") {
    // The mix is the plain sum (../shared/MDL.md): with no threshold and no clip, the
    // power is linear in the BSDF, so body + lobe + lobe2 = (body + lobe) + (body + lobe2) - body.
    Experiment e = turntable_experiment(10);
    Layout L = make_layout(e, make_grid_spec(e.roi, 4));
    auto engine = make_cpu_engine();
    ParamSet body = base_params(FM_DIFFUSE_FUJII, 0.3f, 0.4f, e);
    body.ceiling_digits = 1e30f;
    ParamSet one = body, other = body, two = body;
    one.lobe_family = other.lobe_family = two.lobe_family = FM_GGX_SMITH;
    one.lobe_weight = two.lobe_weight = 0.2f;
    one.lobe_roughness = two.lobe_roughness = 0.15f;
    other.lobe_weight = two.lobe2_weight = 0.1f;
    other.lobe_roughness = two.lobe2_roughness = 0.03f;
    const ParamSet batch[] = {body, one, other, two};
    const BeamReturns b = engine->beams(L, body, nullptr), b1 = engine->beams(L, one, nullptr), b2 = engine->beams(L, other, nullptr),
                      b12 = engine->beams(L, two, nullptr);
    REQUIRE(b12.power.size() == b.power.size());
    int compared = 0;
    for (std::size_t i = 0; i < b.power.size(); ++i) {
        if (!(b.prob[i] > 0.5f)) continue;
        ++compared;
        // float sums of four terms: 1e-5 relative
        CHECK(b12.power[i] == Approx(double(b1.power[i]) + b2.power[i] - b.power[i]).epsilon(1e-5));
    }
    CHECK(compared > 100);
    // In one batch, beside sets of other variants, the same grids as alone.
    SimGrids together = engine->simulate(L, batch, nullptr), alone = engine->simulate(L, {&two, 1}, nullptr);
    const std::size_t per = alone.power.size();
    for (std::size_t i = 0; i < per; ++i) {
        if (std::isnan(alone.power[i])) CHECK(std::isnan(together.power[3 * per + i]));
        else CHECK(together.power[3 * per + i] == Approx(alone.power[i]).epsilon(1e-6));
    }
}

TEST_CASE("a beam's footprint has the Gaussian's moments exactly, and one ray is the central ray") {
    // sigma = divergence / 4 on each axis (1/e^2 full angle); float-free arithmetic, so
    // the moments hold to double rounding.
    for (int n : {2, 3, 8, 16, 256})
        for (std::uint64_t seed : {1ULL, 5ULL}) {
            CAPTURE(n, seed);
            const std::vector<glm::dvec2> p = beam_footprint(n, 4.0, seed);
            REQUIRE(int(p.size()) == n);
            glm::dvec2 mean(0);
            double xx = 0, yy = 0, xy = 0;
            for (const auto &q : p) mean += q / double(n);
            for (const auto &q : p) xx += q.x * q.x / n, yy += q.y * q.y / n, xy += q.x * q.y / n;
            CHECK(std::abs(mean.x) < 1e-15);
            CHECK(std::abs(mean.y) < 1e-15);
            CHECK(std::sqrt(xx) == Approx(1e-3).epsilon(1e-12));
            // Two rays lie on one line: no spread across it to scale.
            if (n > 2) CHECK(std::sqrt(yy) == Approx(1e-3).epsilon(1e-12));
            CHECK(std::abs(xy) < 1e-18);
        }
    CHECK(beam_footprint(1, 4.0, 1) == std::vector<glm::dvec2>{glm::dvec2(0)});
    CHECK(beam_footprint(16, 4.0, 3) == beam_footprint(16, 4.0, 3));
    CHECK(beam_footprint(16, 4.0, 3) != beam_footprint(16, 4.0, 4));
}

TEST_CASE("synth's and the knife edge's beam axes turn a footprint's offsets as the kernel does") {
    // Directions on both sides of the basis's switch (|z| = 0.9), from a few raster and
    // sample-frame beams; float against double, so agreement to a few float ulp.
    const std::vector<glm::dvec3> dirs = {{0, 0, -1}, {-1, 0.02, 0.01}, {0.3, -0.4, 0.866}, {0.1, 0.2, -0.95}, {0.6, 0.8, 0}};
    for (glm::dvec3 d : dirs) {
        d = glm::normalize(d);
        const BeamAxes ax = beam_axes(d);
        CHECK(std::abs(glm::dot(ax.a, d)) < 1e-12);
        CHECK(std::abs(glm::dot(ax.b, d)) < 1e-12);
        CHECK(glm::length(ax.b) == Approx(1).epsilon(1e-12));
        for (const glm::dvec2 o : {glm::dvec2(2e-3, 0), glm::dvec2(0, -3e-3), glm::dvec2(1e-3, 1e-3)}) {
            CAPTURE(d.x, d.y, d.z, o.x, o.y);
            const glm::dvec3 host = glm::normalize(d + o.x * ax.a + o.y * ax.b);
            const glm::vec3 device = subray_direction(glm::vec3(d), float(o.x), float(o.y));
            CHECK(glm::length(host - glm::dvec3(device)) < 1e-6);
        }
    }
}

TEST_CASE("grid values at +u and -u positions agree at step 0") {
    Experiment e = turntable_experiment(1);
    e.sensor.azimuth = {-4.0, 4.0, 0.25};  // a raster symmetric about the boresight
    Layout L = make_layout(e, make_grid_spec(e.roi, 8), single_ray());
    ParamSet p = base_params(FM_GGX_SMITH, 0.8f, 0.3f, e);
    SimGrids g = make_cpu_engine()->simulate(L, {&p, 1}, nullptr);
    for (int i = 0; i < 8; ++i)
        for (int j = 0; j < 4; ++j) CHECK(g.power[i * 8 + j] == Approx(g.power[i * 8 + 7 - j]).epsilon(1e-5));
}

TEST_CASE("the measured factor multiplies by the bilinear texel lookup") {
    Experiment e = one_beam(30.25);  // theta = 30.25 deg: between rows 29 (29.5 deg) and 30 (30.5 deg)
    Layout L = make_layout(e, make_grid_spec(e.roi, 1), single_ray());
    FactorTable f{1, 90, std::vector<float>(90, 1.0f)};
    f.values[29] = 2.0f;
    f.values[30] = 4.0f;
    ParamSet p = base_params(FM_DIFFUSE_FUJII, 0.5f, 0.2f, e);
    auto engine = make_cpu_engine();
    float plain = engine->simulate(L, {&p, 1}, nullptr).power[0];
    float scaled = engine->simulate(L, {&p, 1}, &f).power[0];
    CHECK(scaled / plain == Approx(2.0 * 0.25 + 4.0 * 0.75).epsilon(1e-4));
}

TEST_CASE("the detection threshold removes weak returns and the ceiling clips strong ones") {
    Experiment e = one_beam();
    Layout L = make_layout(e, make_grid_spec(e.roi, 1), single_ray());
    auto engine = make_cpu_engine();
    ParamSet p = base_params(FM_DIFFUSE_FUJII, 0.5f, 0.0f, e);
    double d = e.sensor.digits(e.sensor.radiometric_constant * 0.5 / M_PI);
    p.threshold_digits = float(d + 1);
    CHECK(std::isnan(engine->simulate(L, {&p, 1}, nullptr).power[0]));
    p.threshold_digits = float(d - 1);
    p.ceiling_digits = float(d - 100);
    CHECK(engine->simulate(L, {&p, 1}, nullptr).power[0] == Approx(e.sensor.power(d - 100)).epsilon(1e-4));
}

TEST_CASE("below the clip floor speckle's clipped mean is the power to float precision") {
    // The cpu backend takes min(P, C) for a block of beams below every set's clip floor
    // (fm/sensor.h); the GPU evaluates the log-normal formula for every beam. Over speckle
    // shifts of 0.05-50 digits and powers from 1e-4 of the floor up to it, the two agree
    // within 3e-7 of P (the formula's own float rounding: two CDFs and two logs, a few
    // ulp each). Above the floor the formula departs: at the ceiling by far more.
    const SensorLaw law{float(std::log(1.0042e-6)), float(std::log(1.00422)), 1.0f, 0};
    ParamSet p{};
    p.ceiling_digits = 2000;
    Limits lim{0.0f, 0.0f};
    lim.ceiling_power = float(1.0042e-6 * std::pow(1.00422, 2000.0));
    for (float shift : {0.05f, 0.5f, 2.0f, 10.0f, 50.0f}) {
        p.speckle_shift_digits = shift;
        const float floor_power = speckle_clip_floor(p, law, lim);
        INFO("shift " << shift << " digits, floor " << floor_power / lim.ceiling_power << " of the ceiling");
        CHECK(floor_power < lim.ceiling_power);
        for (float frac : {1e-4f, 0.01f, 0.3f, 0.9f, 1.0f}) {
            const float power = floor_power * frac;
            const float full = clipped_mean(p, law, lim, power), fast = clipped_mean(p, law, lim, power, false);
            CHECK(fast == power);
            CHECK(std::abs(full - fast) <= 3e-7f * power);
        }
        const float at_ceiling = clipped_mean(p, law, lim, lim.ceiling_power);
        CHECK(at_ceiling < (1 - 1e-3f) * lim.ceiling_power);
    }
}

// Checks the cpu backend's grids `a` of `batch` against the scalar baseline's `b`, cell by
// cell; returns the cells compared (those with a power).
int compare_to_scalar(const SimGrids &a, const SimGrids &b, const std::vector<ParamSet> &batch) {
    REQUIRE(a.power.size() == b.power.size());
    int compared = 0;
    for (size_t i = 0; i < a.power.size(); ++i) {
        const ParamSet &p = batch[i / (size_t(b.steps) * b.cells)];
        // The vectorised build reorders float arithmetic (-ffast-math): relative 1e-5,
        // 1e-3 in a noisy threshold's transition (the Vulkan test says why)
        // and past it, where the survivors' mean is a ratio of tail probabilities (a
        // window with 1e-12 expected hits differed by 1.1e-5).
        const bool transition = p.threshold_sigma_digits > 0 && b.missing[i] > 1e-3;
        const double tol = transition ? 1e-3 : 1e-5;
        CHECK(a.hits[i] == Approx(b.hits[i]).epsilon(tol).margin(1e-6));
        REQUIRE(std::isnan(a.power[i]) == std::isnan(b.power[i]));
        if (std::isnan(b.power[i])) continue;
        CHECK(a.power[i] == Approx(b.power[i]).epsilon(tol));
        CHECK(a.missing[i] == Approx(b.missing[i]).epsilon(tol).margin(1e-6));
        ++compared;
    }
    return compared;
}

TEST_CASE("the scalar baseline and the cpu backend agree") {
    // The cpu backend evaluates a batch in blocks of 8 parameter sets of one variant
    // (family, lobe, receiver), a variant's last one or two sets alone; the scalar
    // baseline evaluates every set alone. Each variant here gets 1 to 19 sets, in a
    // shuffled batch, so full, padded and single blocks all occur and each lane must land
    // in its own set's grids.
    Experiment e = turntable_experiment(20);
    Layout L = make_layout(e, make_grid_spec(e.roi, 8));
    std::mt19937 rng(11);  // fixed seed: the same batch every run
    std::uniform_real_distribution<float> U(0, 1);
    std::vector<ParamSet> batch = variant_runs(e, rng);
    FactorTable table{L.cells(), 90, std::vector<float>(size_t(L.cells()) * 90)};
    for (float &x : table.values) x = 0.5f + U(rng);
    auto cpu = make_cpu_engine(), scalar = make_scalar_engine();
    for (const FactorTable *f : {static_cast<const FactorTable *>(nullptr), static_cast<const FactorTable *>(&table)}) {
        CHECK(compare_to_scalar(cpu->simulate(L, batch, f), scalar->simulate(L, batch, f), batch) > 10000);
        std::vector<float> pa = cpu->beam_power(L, batch, f), pb = scalar->beam_power(L, batch, f);
        REQUIRE(pa.size() == pb.size());
        for (size_t i = 0; i < pa.size(); ++i) CHECK(pa[i] == Approx(pb[i]).epsilon(1e-5));
        for (size_t k = 0; k < batch.size(); k += 17) {
            BeamReturns ra = cpu->beams(L, batch[k], f), rb = scalar->beams(L, batch[k], f);
            for (size_t i = 0; i < rb.power.size(); ++i) {
                CHECK(ra.prob[i] == Approx(rb.prob[i]).epsilon(1e-3).margin(1e-6));
                CHECK(ra.power[i] == Approx(rb.power[i]).epsilon(1e-3).margin(1e-12));
            }
        }
    }
}

// How the Vulkan backend's grids of a batch agree with the cpu reference's: the cells
// compared within the bounds (checked here), and the edge flips (below), which the caller
// bounds.
struct Agreement {
    int compared = 0, flips = 0;
};
Agreement compare_to_cpu(const SimGrids &a, const SimGrids &b, const std::vector<ParamSet> &run) {
    REQUIRE(a.power.size() == b.power.size());
    // A ray whose hit lies within float rounding of a cell edge may land in either cell:
    // the two traces round differently (GLSL on the device; C++ built by GCC or clang).
    // Such a flip moves a return to the neighbouring cell. Flips are counted, and they
    // must stay rare: under one in a thousand compared cells. Everywhere else the bounds
    // below hold.
    Agreement g;
    for (size_t i = 0; i < a.power.size(); ++i) {
        const ParamSet &p = run[i / (size_t(b.steps) * b.cells)];
        bool transition = p.threshold_sigma_digits > 0 && b.missing[i] > 1e-3 && b.missing[i] < 1 - 1e-3;
        double tol = transition ? 1e-3 : 1e-5;
        if (std::isnan(a.power[i]) != std::isnan(b.power[i]) ||
            std::abs(a.hits[i] - b.hits[i]) > 1e-4 + tol * std::abs(b.hits[i])) {
            ++g.flips;
            continue;
        }
        if (std::isnan(b.power[i])) continue;
        // Relative 1e-5. One exception, stated: under a noisy threshold a
        // cell whose beams are partly lost weighs them by Phi((d - thr)/sigma), and
        // d = ln(P/scale)/ln(base) turns a 1e-6 float difference in P into 2.4e-4
        // digits, which Phi's tail (phi/Phi ~ 4 at -4 sigma) amplifies ~70-fold. There
        // the bound is 1e-3.
        CHECK(a.power[i] == Approx(b.power[i]).epsilon(tol));
        ++g.compared;
    }
    return g;
}

TEST_CASE("vulkan grids match the cpu reference for every family and encoding, in both dispatch shapes") {
    const VulkanShape shape = GENERATE(VulkanShape::device, VulkanShape::gpu);
    auto gpu = validated_vulkan(shape);
    if (!gpu) return;
    INFO(gpu->device());
    auto cpu = make_cpu_engine();
    Experiment e = turntable_experiment(90);
    Layout L = make_layout(e, make_grid_spec(e.roi, 8));
    std::mt19937 rng(7);  // fixed seed: the same batch every run
    std::uniform_real_distribution<float> U(0, 1);
    std::vector<ParamSet> batch;
    for (int k = 0; k < 40; ++k) {
        ParamSet p = base_params(uint(k % 5), 0.05f + 0.9f * U(rng), 0.05f + 0.9f * U(rng), e, 1200.0f + 200 * U(rng));
        if (k % 3 == 0) {
            p.lobe_family = FM_GGX_SMITH;
            p.lobe_weight = 0.3f * U(rng);
            p.lobe_roughness = 0.05f + 0.3f * U(rng);
            if (k % 2 == 0) {
                p.lobe2_weight = 0.3f * U(rng);
                p.lobe2_roughness = 0.01f + 0.1f * U(rng);
            }
        }
        if (k % 4 == 1) {
            p.threshold_sigma_digits = 15;
            p.speckle_shift_digits = 0.5f;
            p.ceiling_digits = 1700;
        }
        if (k % 4 == 2) {  // speckle under a hard threshold
            p.speckle_shift_digits = 0.5f;
            p.ceiling_digits = 1700;
        }
        batch.push_back(p);
    }
    // The same without the noisy thresholds: beams.comp's SINGLE path.
    const std::vector<ParamSet> hard = hard_thresholds(batch);
    // Factor tables as each encoding leaves them: u8 (1/255 steps, at most 1), u16, float.
    std::vector<FactorTable> tables(3, FactorTable{64, 90, std::vector<float>(64 * 90)});
    for (size_t i = 0; i < tables[0].values.size(); ++i) {
        float x = 0.5f + U(rng);
        tables[0].values[i] = std::round(std::min(x, 1.0f) * 255) / 255;
        tables[1].values[i] = std::round(std::min(x, 1.0f) * 65535) / 65535;
        tables[2].values[i] = x;
    }
    const FactorTable *cases[] = {nullptr, &tables[0], &tables[1], &tables[2]};
    const std::vector<ParamSet> *all = &batch;
    for (auto [f, sets] : {std::pair{cases[0], &hard}, std::pair{cases[2], &hard}, std::pair{cases[0], all},
                           std::pair{cases[1], all}, std::pair{cases[2], all}, std::pair{cases[3], all}}) {
        const std::vector<ParamSet> &run = *sets;
        SimGrids a = gpu->simulate(L, run, f), b = cpu->simulate(L, run, f);
        const Agreement g = compare_to_cpu(a, b, run);
        INFO(g.flips << " edge flips in " << g.compared << " cells");
        CHECK(g.flips * 1000 <= g.compared);
        CHECK(g.compared > 1000);
    }
    auto messages = vulkan_validation_messages(*gpu);
    INFO((messages.empty() ? std::string() : messages.front()));
    CHECK(messages.empty());
}

TEST_CASE("vulkan grids of a batch that is no multiple of 8 and of range samples match the cpu") {
    auto gpu = validated_vulkan();
    if (!gpu) return;
    auto cpu = make_cpu_engine();
    Experiment e = turntable_experiment(90);
    // Three range samples per beam: every beam enters the weights three times, and hits
    // are counted per sample (grid.comp's sums, the host's scale).
    SimOptions o;
    o.range_samples = 3;
    Layout L = make_layout(e, make_grid_spec(e.roi, 8), o);
    std::vector<ParamSet> batch;
    for (int k = 0; k < 13; ++k)  // the returns and grids are stored in blocks of 8 sets
        batch.push_back(base_params(uint(k % 3), 0.1f + 0.06f * k, 0.05f + 0.07f * k, e, 1200.0f + 30 * k));
    SimGrids a = gpu->simulate(L, batch, nullptr), b = cpu->simulate(L, batch, nullptr);
    REQUIRE(a.power.size() == b.power.size());
    int compared = 0, flips = 0;
    for (size_t i = 0; i < a.power.size(); ++i) {
        // Edge flips as in the test above: a return rounded into the neighbouring cell.
        if (std::isnan(a.power[i]) != std::isnan(b.power[i]) || std::abs(a.hits[i] - b.hits[i]) > 1e-4 + 1e-5 * b.hits[i]) {
            ++flips;
            continue;
        }
        CHECK(std::isnan(a.missing[i]) == std::isnan(b.missing[i]));  // NaN: a cell no beam reaches
        if (!std::isnan(b.missing[i])) CHECK(a.missing[i] == Approx(b.missing[i]).margin(1e-5));
        if (std::isnan(b.power[i])) continue;
        CHECK(a.power[i] == Approx(b.power[i]).epsilon(1e-5));
        ++compared;
    }
    INFO(flips << " edge flips in " << compared << " cells");
    CHECK(flips * 1000 <= compared);
    CHECK(compared > 1000);
    // The last set, alone in its block of 8, is the same simulated alone.
    SimGrids last = gpu->simulate(L, std::span(batch).last(1), nullptr);
    const size_t rows = size_t(L.steps) * L.cells();
    for (size_t i = 0; i < rows; i += 7) {
        CHECK(std::isnan(last.power[i]) == std::isnan(a.power[12 * rows + i]));
        if (!std::isnan(last.power[i])) CHECK(last.power[i] == a.power[12 * rows + i]);
        CHECK(last.hits[i] == a.hits[12 * rows + i]);
    }
    // Per-beam returns (what `fitmat simulate` writes) of a hard threshold, which the device
    // stores as one float and derives the detection from, and of a noisy one, stored as pairs.
    ParamSet hard = batch[4], noisy = batch[5];
    {
        // The threshold at the median reading: half the beams lost, half kept.
        BeamReturns all = cpu->beams(L, hard, nullptr);
        std::vector<float> seen;
        for (size_t beam = 0; beam < all.power.size(); ++beam)
            if (all.prob[beam] > 0.5f) seen.push_back(all.power[beam]);
        REQUIRE(seen.size() > 2000);
        std::nth_element(seen.begin(), seen.begin() + std::ptrdiff_t(seen.size() / 2), seen.end());
        const float median = seen[seen.size() / 2];
        hard.threshold_digits = noisy.threshold_digits = (std::log(median) - L.law.log_scale) / L.law.log_base;
    }
    noisy.threshold_sigma_digits = 15;
    for (const ParamSet &p : {hard, noisy}) {
        BeamReturns g = gpu->beams(L, p, nullptr), c = cpu->beams(L, p, nullptr);
        REQUIRE(g.power.size() == c.power.size());
        int differ = 0, detected = 0, lost = 0;
        for (size_t beam = 0; beam < c.power.size(); ++beam) {
            // A sub-ray within float rounding of the plate's edge may hit on one and miss on
            // the other (the traces round differently, as above): counted, and rare. Where a
            // noisy threshold is partly lost, 1e-3 (Phi's tail, as in the test above).
            const bool transition = c.prob[beam] > 0 && c.prob[beam] < 1 - 1e-3f;
            const double tol = transition ? 1e-3 : 1e-5;
            if (std::abs(g.power[beam] - c.power[beam]) > tol * std::abs(c.power[beam]) + 1e-30 ||
                std::abs(g.prob[beam] - c.prob[beam]) > tol * std::abs(c.prob[beam]) + 1e-6) {
                ++differ;
                continue;
            }
            detected += c.prob[beam] > 0.5f;
            lost += c.prob[beam] < 0.5f;
        }
        INFO(differ << " of " << c.power.size() << " beams differ");
        CHECK(differ * 1000 <= int(c.power.size()));
        CHECK(detected > 1000);
        CHECK(lost > 1000);
    }
    CHECK(vulkan_validation_messages(*gpu).empty());
}

TEST_CASE("vulkan grids and per-beam powers of variant runs of every length and offset match the cpu, in both dispatch shapes") {
    // beams.comp evaluates a run of one variant four sets at a time, from the first set
    // whose place in the batch is a multiple of 4, one at a time before and after; the
    // runs here begin and end at every offset, with pairs (a noisy threshold in the
    // batch), one float a return (hard thresholds only) and the raw powers of beam_power.
    // In a CPU driver's shape an invocation holds 4 beams, the last one's past the layout's
    // end, which must not be stored.
    const VulkanShape shape = GENERATE(VulkanShape::device, VulkanShape::gpu);
    auto gpu = validated_vulkan(shape);
    if (!gpu) return;
    INFO(gpu->device());
    auto cpu = make_cpu_engine();
    Experiment e = turntable_experiment(20);
    // One beam of step 0 left out, so that the count is no multiple of 4 and a CPU driver's
    // last invocation runs past the end (at 18 to 22 steps, every count is a multiple of 4).
    const Layout full = make_layout(e, make_grid_spec(e.roi, 8));
    SimOptions one_out;
    one_out.left_out_beams.assign(1, std::vector<char>(full.raster.size(), 0));
    one_out.left_out_beams[0][full.beam_raster[0]] = 1;
    const Layout L = make_layout(e, make_grid_spec(e.roi, 8), one_out);
    REQUIRE(L.beams() % 4 != 0);
    std::mt19937 rng(13);  // fixed seed: the same batch every run
    const std::vector<ParamSet> batch = variant_runs(e, rng);
    const std::vector<ParamSet> hard = hard_thresholds(batch);
    for (const std::vector<ParamSet> *run : {&batch, &hard}) {
        const Agreement g = compare_to_cpu(gpu->simulate(L, *run, nullptr), cpu->simulate(L, *run, nullptr), *run);
        INFO(run->size() << " sets: " << g.flips << " edge flips in " << g.compared << " cells");
        CHECK(g.flips * 1000 <= g.compared);
        CHECK(g.compared > 10000);
    }
    // The expected power of every beam for every set, before the receiver: relative 1e-5,
    // but for beams with a sub-ray within float rounding of the plate's edge (the traces
    // round differently, see compare_to_cpu), which must stay rare.
    const std::vector<float> pg = gpu->beam_power(L, batch, nullptr), pc = cpu->beam_power(L, batch, nullptr);
    REQUIRE(pg.size() == pc.size());
    int differ = 0, lit = 0;
    for (size_t i = 0; i < pc.size(); ++i) {
        if (std::abs(pg[i] - pc[i]) > 1e-5 * std::abs(pc[i]) + 1e-30) ++differ;
        lit += pc[i] > 0;
    }
    INFO(differ << " of " << pc.size() << " beam powers differ");
    CHECK(differ * 1000 <= int(pc.size()));
    CHECK(lit * 2 > int(pc.size()));
    // A slot past the last beam, were it stored, would land on the first beams of the set 8
    // places on, which a later run's dispatch overwrites unless that set is in the same run:
    // one long run of a variant with several beams an invocation (no lobe, hard threshold).
    // Too few beams to show in the share above, so each must match.
    std::vector<ParamSet> one_run;
    for (int i = 0; i < 40; ++i) one_run.push_back(base_params(FM_DIFFUSE_FUJII, 0.2f + 0.015f * float(i), 0.5f, e, 1300));
    const std::vector<float> rg = gpu->beam_power(L, one_run, nullptr), rc = cpu->beam_power(L, one_run, nullptr);
    const size_t B = L.beams();
    int first_differ = 0;
    for (size_t set = 0; set < one_run.size(); ++set)
        for (size_t b = 0; b < 4; ++b)
            first_differ += std::abs(rg[set * B + b] - rc[set * B + b]) > 1e-5 * std::abs(rc[set * B + b]) + 1e-30;
    CHECK(first_differ == 0);
    CHECK(vulkan_validation_messages(*gpu).empty());
}

TEST_CASE("grids too large for the cache, written with streaming stores, match the scalar baseline on both backends") {
    // Past half the last-level cache the cpu kernels and the Vulkan engine's copy write the
    // grids with non-temporal stores (engine/lanes.h), and the copy runs on all cores. The
    // batch grows in rounds of variant_runs (every variant, runs of every length) until its
    // grids pass that size, and each backend must give the scalar baseline's grids, set by
    // set: a lane written to another set's grids, or a store not yet visible, fails here.
    // Two threads at least, so that both backends' copies run in parallel even where ctest
    // sets OMP_NUM_THREADS=1 (each test is its own process).
    omp_set_num_threads(std::max(2, omp_get_max_threads()));
    Experiment e = turntable_experiment(90);
    Layout L = make_layout(e, make_grid_spec(e.roi, 8));
    const std::size_t per_set = 3 * sizeof(float) * std::size_t(L.steps) * L.cells();
    std::mt19937 rng(17);  // fixed seed: the same batch every run
    std::vector<ParamSet> batch;
    while (!lanes::stream_output(per_set * batch.size()) && batch.size() < 8192) {
        const std::vector<ParamSet> more = variant_runs(e, rng);
        batch.insert(batch.end(), more.begin(), more.end());
    }
    REQUIRE(lanes::stream_output(per_set * batch.size()));
    const SimGrids expected = make_scalar_engine()->simulate(L, batch, nullptr);
    const SimGrids a = make_cpu_engine()->simulate(L, batch, nullptr);
    // The streaming stores need 16-byte aligned rows: the storage's start and each set's
    // grids (rows of 8 x 8 cells) are.
    REQUIRE(reinterpret_cast<std::uintptr_t>(a.power.data()) % 16 == 0);
    REQUIRE(L.cells() % 4 == 0);
    INFO(batch.size() << " sets, " << (per_set * batch.size() >> 20) << " MiB of grids");
    CHECK(compare_to_scalar(a, expected, batch) > 1000000);
    auto gpu = validated_vulkan();
    if (!gpu) return;
    const Agreement g = compare_to_cpu(gpu->simulate(L, batch, nullptr), expected, batch);
    INFO(g.flips << " edge flips in " << g.compared << " cells");
    CHECK(g.flips * 1000 <= g.compared);
    CHECK(g.compared > 1000000);
    CHECK(vulkan_validation_messages(*gpu).empty());
}

TEST_CASE("a beam's range samples share one weight entry per window and without range noise give one sample's grids") {
    Experiment e = turntable_experiment(90);
    SimOptions o;
    o.range_samples = 8;
    // With range noise the samples spread along the beam: a row lists each beam once,
    // with how many of its samples fell in the window, and the row's sample count is the
    // sum of those.
    Layout L = make_layout(e, make_grid_spec(e.roi, 16), o);
    REQUIRE(L.row_samples.size() == L.row_beam.size());
    REQUIRE(L.row_entries.size() + 1 == L.row_begin.size());
    size_t several = 0;
    for (size_t row = 0; row + 1 < L.row_begin.size(); ++row) {
        float total = 0;
        for (uint e0 = L.row_begin[row]; e0 < L.row_begin[row + 1]; ++e0) {
            total += L.row_samples[e0];
            several += L.row_samples[e0] > 1;
            if (e0 > L.row_begin[row]) CHECK(L.row_beam[e0] != L.row_beam[e0 - 1]);
            CHECK(L.row_samples[e0] >= 1);
            CHECK(L.row_samples[e0] <= 8);
        }
        CHECK(L.row_entries[row] == total);
    }
    CHECK(several * 2 > L.row_beam.size());  // most entries hold several samples (2 mm noise, 5 mm cells)
    // Without range noise all eight samples sit at the central hit: one entry of eight
    // samples, whose grids are those of one sample (weights and counts scale together).
    e.sensor.range_noise_m = 0;
    Layout L8 = make_layout(e, make_grid_spec(e.roi, 8), o), L1 = make_layout(e, make_grid_spec(e.roi, 8));
    REQUIRE(L8.row_beam == L1.row_beam);
    std::vector<ParamSet> batch;
    for (int k = 0; k < 11; ++k) {
        ParamSet p = base_params(uint(k % 5), 0.1f + 0.07f * k, 0.05f + 0.08f * k, e, 1200.0f + 30 * k);
        if (k % 2) {
            p.threshold_sigma_digits = 15;
            p.speckle_shift_digits = 0.5f;
        }
        batch.push_back(p);
    }
    std::vector<std::unique_ptr<Engine>> engines;
    engines.push_back(make_cpu_engine());
    if (auto gpu = validated_vulkan()) engines.push_back(std::move(gpu));
    for (auto &engine : engines) {
        INFO(engine->name());
        SimGrids a = engine->simulate(L8, batch, nullptr), b = engine->simulate(L1, batch, nullptr);
        REQUIRE(a.power.size() == b.power.size());
        for (size_t i = 0; i < a.power.size(); ++i) {
            REQUIRE(std::isnan(a.power[i]) == std::isnan(b.power[i]));
            if (!std::isnan(b.power[i])) CHECK(a.power[i] == Approx(b.power[i]).epsilon(1e-6));
            CHECK(a.hits[i] == Approx(b.hits[i]).epsilon(1e-6));
            REQUIRE(std::isnan(a.missing[i]) == std::isnan(b.missing[i]));
            if (!std::isnan(b.missing[i])) CHECK(a.missing[i] == Approx(b.missing[i]).margin(1e-6));
        }
    }
}

TEST_CASE("simulated grids of a flat textureless material match noiseless synth scans") {
    synth::Options o;
    o.material = "white_paint";
    o.noise = false;
    o.texture = false;
    synth::Scan s = synth::synthesize(o);
    GridSet measured = compute_grids(make_dataset(s.experiment, s.clouds), 8);
    // white_paint is an Oren-Nayar body with sigma in rad: the classic family's form.
    const auto &m = synth::find_material("white_paint");
    Layout L = make_layout(s.experiment, make_grid_spec(s.experiment.roi, 8));
    ParamSet p = base_params(FM_DIFFUSE_CLASSIC, float(m.albedo), float(m.sigma), s.experiment, float(o.threshold_digits));
    SimGrids g = make_cpu_engine()->simulate(L, {&p, 1}, nullptr);
    int compared = 0;
    for (int st = 0; st < measured.step_limit; ++st)
        for (int c = 0; c < 64; ++c) {
            double ref = measured.power[measured.at(st, c)];
            if (std::isnan(ref)) continue;
            // Synth rounds to whole digits (+-0.21 %) and places returns at the
            // footprint's mean range; 0.5 % covers both.
            CHECK(g.power[g.at(0, st, c)] == Approx(ref).epsilon(5e-3));
            ++compared;
        }
    CHECK(compared > 80 * 64);
}

TEST_CASE("beams left out of a layout are no active beam and enter no grid row, at their step only") {
    // SimOptions::left_out_beams, the diagnosis's mixed returns: raster beam r at step 0.
    const Experiment e = small_experiment(2);
    const GridSpec spec = make_grid_spec(e.roi, 4);
    const Layout all = make_layout(e, spec);
    REQUIRE(all.step_begin[1] > 0);
    const std::uint32_t r = all.beam_raster[0];
    SimOptions o;
    o.left_out_beams = {std::vector<char>(all.raster.size(), 0)};
    o.left_out_beams[0][r] = 1;
    const Layout kept = make_layout(e, spec, o);
    CHECK(kept.step_begin[1] == all.step_begin[1] - 1);
    CHECK(kept.beams() == all.beams() - 1);
    for (std::uint32_t b = kept.step_begin[0]; b < kept.step_begin[1]; ++b) CHECK(kept.beam_raster[b] != r);
    bool at_step_1 = false;
    for (std::uint32_t b = kept.step_begin[1]; b < kept.step_begin[2]; ++b) at_step_1 |= kept.beam_raster[b] == r;
    CHECK(at_step_1);
    CHECK(kept.row_beam.size() < all.row_beam.size());
}

TEST_CASE("grid search finds the parameters a reference was simulated with") {
    Experiment e = turntable_experiment(45);
    Layout L = make_layout(e, make_grid_spec(e.roi, 8));
    auto engine = make_cpu_engine();
    // On-grid truth (value 44/63 of 0..1, roughness 25/63): the search must land on it.
    ParamSet truth = base_params(FM_DIFFUSE_FUJII, float(44.0 / 63), float(25.0 / 63), e, 1300);
    GridSet ref = simulated_reference(engine->simulate(L, {&truth, 1}, nullptr), 0, L);
    GridSearchSpec spec;
    spec.families = {FM_DIFFUSE_FUJII, FM_SIMPLE_GLOSSY};
    spec.value_min = 0;
    GridSearchResult r = grid_search(*engine, L, ref, truth, spec);
    CHECK(r.evaluations == 2 * 64 * 64);
    CHECK(r.best_family == FM_DIFFUSE_FUJII);
    CHECK(r.best_value == Approx(44.0 / 63).margin(1e-6));
    CHECK(r.best_roughness == Approx(25.0 / 63).margin(1e-6));
    // The value sweep agrees with simulating each parameter set in full.
    ParamSet other = truth;
    other.value = float(r.values[20]);
    other.roughness = float(r.roughnesses[10]);
    double direct = compare_power(ref.power, power_of(engine->simulate(L, {&other, 1}, nullptr), 0), L.cells(), L.steps).reward;
    CHECK(r.reward[0][20 * 64 + 10] == Approx(direct).epsilon(1e-4));
}

TEST_CASE("a batch over the caps is refused before anything is allocated") {
    Experiment e = turntable_experiment(90);
    Layout L = make_layout(e, make_grid_spec(e.roi, 64));
    // 90 steps x 4096 cells x 12 B = 4.2 MiB per set: 2000 sets pass 4 GiB.
    std::vector<ParamSet> batch(2000, base_params(FM_DIFFUSE_FUJII, 0.5f, 0.2f, e));
    CHECK_THROWS_WITH(make_cpu_engine()->simulate(L, batch, nullptr), Catch::Contains("split the batch"));
}

TEST_CASE("the per-hit evaluation on vulkan matches the cpu path for every family with and without factors") {
    auto gpu = validated_vulkan();
    if (!gpu) return;
    std::mt19937 rng(5);  // fixed seed: the same hits every run
    std::uniform_real_distribution<float> U(0, 1);
    const std::size_t n = 5000;
    std::vector<float> u(n), v(n), th(n), r(n);
    for (std::size_t i = 0; i < n; ++i) u[i] = U(rng), v[i] = U(rng), th[i] = 89.9f * U(rng), r[i] = 0.3f + 2 * U(rng);
    // Hits that return nothing: angle out of range, no range, a non-finite coordinate.
    th[0] = 90;
    th[1] = -1;
    r[2] = 0;
    u[3] = std::numeric_limits<float>::quiet_NaN();
    for (uint family = 0; family < 5; ++family)
        for (bool factors : {false, true})
            for (int lobes = 0; lobes <= 2; ++lobes) {
            Material m;
            m.grid = 8;
            m.family = family;
            m.value = 0.5f;
            m.roughness = family >= FM_SIMPLE_GLOSSY ? 0.3f : 0.5f;
            if (lobes > 0) {
                m.lobe_family = FM_GGX_SMITH;
                m.lobe_weight = 0.2f;
                m.lobe_roughness = 0.15f;
            }
            if (lobes > 1) {
                m.lobe2_weight = 0.1f;
                m.lobe2_roughness = 0.03f;
            }
            if (factors) {
                m.factors = FactorTable{64, 360, std::vector<float>(64 * 360)};
                for (float &x : m.factors.values) x = 0.5f + U(rng);
            }
            std::vector<float> pc(n), dc(n), pg(n), dg(n);
            evaluate_hits(m, u.data(), v.data(), th.data(), r.data(), n, pc.data(), dc.data());
            evaluate_hits(*gpu, m, u.data(), v.data(), th.data(), r.data(), n, pg.data(), dg.data());
            for (std::size_t i = 0; i < n; ++i) {
                INFO("family " << family << (factors ? " with" : " without") << " factors, " << lobes << " lobes, hit " << i << " at " << th[i] << " deg");
                // Both work in float with fm/common.h's cos, sin and log, in the same order
                // (the CPU path without FMA contraction), but a driver may contract or
                // reorder: 1e-5 relative in power, and in digits
                // 1e-5 of ln P amplified by 1/ln(base) = 237: 0.01 digit. Far down a steep
                // lobe (exp of -50 or less) float rounding of the exponent exceeds 1e-5
                // relative; there the margin is 1e-5 of the sensor's lowest reading (eq. 1
                // at 0 digits), a difference no digit can show.
                const double floor_w = 1e-5 * hit_sensor(m).power_scale;
                CHECK(pg[i] == Approx(pc[i]).epsilon(1e-5).margin(floor_w));
                CHECK(dg[i] == Approx(dc[i]).margin(0.01));
            }
            CHECK(pg[0] == 0);
            CHECK(pg[1] == 0);
            CHECK(pg[2] == 0);
            CHECK(pg[3] == 0);
        }
    auto messages = vulkan_validation_messages(*gpu);
    INFO((messages.empty() ? std::string() : messages.front()));
    CHECK(messages.empty());
}

TEST_CASE("factor tables kept on the device under an id give each material its own values") {
    auto gpu = validated_vulkan();
    if (!gpu) return;
    std::mt19937 rng(9);  // fixed seed: the same factors every run
    std::uniform_real_distribution<float> U(0.5f, 1.5f);
    auto material = [&] {
        Material m;
        m.grid = 4;
        m.family = FM_DIFFUSE_FUJII;
        m.value = 0.6f;
        m.roughness = 0.4f;
        m.factors = FactorTable{16, 90, std::vector<float>(16 * 90)};
        for (float &x : m.factors.values) x = U(rng);
        return m;
    };
    const Material a = material(), b = material();
    const std::size_t n = 64;
    std::vector<float> u(n), v(n), th(n), r(n, 1.0f);
    for (std::size_t i = 0; i < n; ++i) u[i] = (float(i % 8) + 0.5f) / 8, v[i] = (float(i / 8) + 0.5f) / 8, th[i] = float(i);
    auto run = [&](const Material &m, std::uint64_t id) {
        std::vector<float> p(n);
        evaluate_hits(*gpu, m, u.data(), v.data(), th.data(), r.data(), n, p.data(), nullptr, id);
        return p;
    };
    auto cpu = [&](const Material &m) {
        std::vector<float> p(n);
        evaluate_hits(m, u.data(), v.data(), th.data(), r.data(), n, p.data(), nullptr);
        return p;
    };
    auto agree = [&](const std::vector<float> &g, const std::vector<float> &c) {
        for (std::size_t i = 0; i < n; ++i) CHECK(g[i] == Approx(c[i]).epsilon(1e-5));
    };
    const auto first = run(a, 1);
    agree(first, cpu(a));
    CHECK(run(a, 1) == first);   // kept: the same values without a copy
    agree(run(b, 2), cpu(b));    // another id: b's own factors
    CHECK(run(a, 1) == first);   // and a's again after b's
    agree(run(b, 0), cpu(b));    // id 0: always copied
    agree(run(a, 0), cpu(a));
}

TEST_CASE("the benchmark reports every backend's rates and its ratios to the scalar baseline of the same run") {
    // Two small batch sizes keep it to seconds; `fitmat bench` runs 1 to 8192.
    BenchOptions o;
    o.batches = {1, 64};
    o.factor_batches = {64};
    o.grid_search = false;
    o.scalar_budget_s = 5;
    o.rounds = 2;
    const nlohmann::json j = run_bench(o);
    REQUIRE(j["machine"].is_string());
    CHECK(double(j["experiment"]["rays_per_parameter_set"]) == double(j["experiment"]["beams"]) * double(j["experiment"]["subrays"]));
    for (const char *name : {"scalar", "cpu", "vulkan"}) {
        CAPTURE(name);
        const auto &b = j["backends"][name];
        REQUIRE(b.contains("batches"));
        CHECK(b["device"].is_string());
        CHECK(double(b["first_call_s"]) > 0);
        CHECK(double(b["per_call_s_at_p1"]) > 0);
        CHECK(b["rounds"] == 2);
        double best = 0;
        for (const char *p : {"1", "64"}) {
            const auto &r = b["batches"][p];
            const double rate = r["rays_per_s"], scalar = j["backends"]["scalar"]["batches"][p]["rays_per_s"];
            CHECK(rate > 0);
            CHECK(double(r["ratio_to_scalar"]) == Approx(rate / scalar).epsilon(1e-9));
            // Up to P = 1024, the rate of the beams alone, before the grids.
            CHECK(double(r["beams_only_rays_per_s"]) > 0);
            best = std::max(best, rate);
        }
        CHECK(double(b["best_rays_per_s"]) == Approx(best));
        // With a factor table, against the scalar's own rate with it.
        const auto &f = b["with_factors"]["64"];
        CHECK(double(f["rays_per_s"]) > 0);
        CHECK(double(f["ratio_to_scalar"]) ==
              Approx(double(f["rays_per_s"]) / double(j["backends"]["scalar"]["with_factors"]["64"]["rays_per_s"])).epsilon(1e-9));
    }
    CHECK(double(j["backends"]["scalar"]["best_ratio_to_scalar"]) == Approx(1.0));
}

TEST_CASE("a factor table on material cells finer than the grid is looked up per sub-ray on both backends") {
    Experiment e = turntable_experiment(90);
    const int n = 8, k = 3, m = n * k;
    SimOptions coarse_o, fine_o;
    fine_o.material_subdivision = k;
    Layout coarse = make_layout(e, make_grid_spec(e.roi, n), coarse_o), fine = make_layout(e, make_grid_spec(e.roi, n), fine_o);
    REQUIRE(fine.material_cells() == m * m);
    std::mt19937 rng(11);
    std::uniform_real_distribution<float> u(0.5f, 1.5f);
    FactorTable c{n * n, 1, std::vector<float>(std::size_t(n * n))};
    for (float &v : c.values) v = u(rng);
    // The same values on the fine cells, constant within each grid cell: the same grids.
    FactorTable same{m * m, 1, std::vector<float>(std::size_t(m * m))};
    for (int i = 0; i < m; ++i)
        for (int j = 0; j < m; ++j) same.values[std::size_t(i * m + j)] = c.values[std::size_t((i / k) * n + j / k)];
    ParamSet p = base_params(FM_DIFFUSE_FUJII, 0.5f, 0.3f, e);
    auto cpu = make_cpu_engine();
    SimGrids a = cpu->simulate(coarse, {&p, 1}, &c), b = cpu->simulate(fine, {&p, 1}, &same);
    int compared = 0, differ = 0;
    for (std::size_t i = 0; i < a.power.size(); ++i) {
        if (std::isnan(a.power[i]) || std::isnan(b.power[i])) continue;
        ++compared;
        // A sub-ray within float rounding of a cell's edge may fall on either side of it.
        differ += std::abs(a.power[i] - b.power[i]) > 1e-5f * a.power[i];
    }
    INFO(differ << " of " << compared << " cells differ");
    CHECK(compared > 1000);
    CHECK(differ * 1000 <= compared);
    // Values that vary within the grid cells change what the grids see, and the device
    // agrees with the cpu reference on them.
    FactorTable varied = same;
    for (float &v : varied.values) v *= u(rng);
    SimGrids d = cpu->simulate(fine, {&p, 1}, &varied);
    int changed = 0;
    for (std::size_t i = 0; i < b.power.size(); ++i)
        changed += !std::isnan(b.power[i]) && std::abs(d.power[i] - b.power[i]) > 1e-3f * b.power[i];
    CHECK(changed * 2 > compared);
    // A table of the grid's cells on a finer layout is refused, naming both sizes.
    CHECK_THROWS_WITH(cpu->simulate(fine, {&p, 1}, &c), Catch::Contains("64 cells for 576"));
    if (auto gpu = validated_vulkan()) {
        SimGrids g = gpu->simulate(fine, {&p, 1}, &varied);
        int close = 0, seen = 0;
        for (std::size_t i = 0; i < d.power.size(); ++i) {
            if (std::isnan(d.power[i]) || std::isnan(g.power[i])) continue;
            ++seen;
            close += std::abs(g.power[i] - d.power[i]) <= 1e-5f * d.power[i];
        }
        CHECK(seen > 1000);
        CHECK(close * 1000 >= seen * 999);
        CHECK_THROWS_WITH(gpu->simulate(fine, {&p, 1}, &c), Catch::Contains("64 cells for 576"));
        CHECK(vulkan_validation_messages(*gpu).empty());
    }
}

TEST_CASE("a separable factor table gives the grids of its expanded values on every backend, and wrong sizes are refused") {
    Experiment e = turntable_experiment(90);
    const int n = 8, k = 4, m = n * k, rows = 360;
    SimOptions o;
    o.material_subdivision = k;
    Layout L = make_layout(e, make_grid_spec(e.roi, n), o);
    std::mt19937 rng(23);
    std::uniform_real_distribution<double> u(0.5, 1.5);
    FactorTable sep;
    sep.cells = m * m;
    sep.rows = rows;
    for (int c = 0; c < sep.cells; ++c) sep.cell_scale.push_back(u(rng));
    // A curve along the angle that varies from texel to texel, as a free shape's does.
    for (int j = 0; j < rows; ++j) sep.row_scale.push_back(1.0 + 0.5 * std::sin(j * 0.1) * u(rng));
    REQUIRE(sep.separable());
    FactorTable full{sep.cells, rows, expanded_values(sep)};
    REQUIRE_FALSE(full.separable());
    CHECK(full.values[std::size_t(5 * rows + 7)] == float(sep.cell_scale[5] * sep.row_scale[7]));
    ParamSet p = base_params(FM_DIFFUSE_FUJII, 0.5f, 0.3f, e);
    std::vector<std::unique_ptr<Engine>> engines;
    engines.push_back(make_cpu_engine());
    engines.push_back(make_scalar_engine());
    if (auto gpu = validated_vulkan()) engines.push_back(std::move(gpu));
    for (auto &engine : engines) {
        INFO(engine->name());
        const SimGrids a = engine->simulate(L, {&p, 1}, &sep), b = engine->simulate(L, {&p, 1}, &full);
        REQUIRE(a.power.size() == b.power.size());
        int compared = 0, equal = 0;
        for (std::size_t i = 0; i < a.power.size(); ++i) {
            if (std::isnan(a.power[i]) && std::isnan(b.power[i])) continue;
            ++compared;
            // The same float at every texel, looked up alike: the same sums.
            equal += a.power[i] == b.power[i] && a.missing[i] == b.missing[i];
        }
        CHECK(compared > 1000);
        CHECK(equal == compared);
        FactorTable short_rows = sep;
        short_rows.row_scale.pop_back();
        CHECK_THROWS_WITH(engine->simulate(L, {&p, 1}, &short_rows), Catch::Contains("359 row scales for 1024 cells by 360 rows"));
    }
    // The free shape's factors differ from a uniform table's: the curve reaches the grids.
    FactorTable flat = sep;
    std::fill(flat.row_scale.begin(), flat.row_scale.end(), 1.0);
    const SimGrids a = engines[0]->simulate(L, {&p, 1}, &sep), f = engines[0]->simulate(L, {&p, 1}, &flat);
    int changed = 0;
    for (std::size_t i = 0; i < a.power.size(); ++i) changed += std::isfinite(a.power[i]) && std::abs(a.power[i] - f.power[i]) > 1e-3f * f.power[i];
    CHECK(changed > 1000);
}

TEST_CASE("batched ray tests give the scalar hit_triangle's hits bit for bit, misses and grazing rays included") {
    // A plate and a second, tilted quad in front of part of it, so that nearer hits replace
    // farther ones; rays from one origin towards every side, through the shared diagonal,
    // parallel to the plate and away from it.
    Mesh mesh = Mesh::plate(Roi{{0, 0}, {0.08, 0.08}}, 0.01);
    mesh.add_quad({-0.02, -0.02, 0.01}, {0.03, 0, 0.005}, {0, 0.03, 0}, {0, 0}, {1, 0}, {0, 1}, 1);
    const glm::vec3 o(0.01f, -0.005f, 0.8f);
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(-0.07f, 0.07f);
    std::vector<glm::vec3> dirs;
    for (int i = 0; i < 4000; ++i) dirs.push_back(glm::normalize(glm::vec3(u(rng), u(rng), 0) - o));
    for (int i = 0; i < 200; ++i) {
        const float t = float(i) / 199;   // along the plate's diagonal, where its two triangles meet
        dirs.push_back(glm::normalize(glm::vec3(-0.05f + 0.1f * t, -0.05f + 0.1f * t, 0) - o));
    }
    dirs.push_back({1, 0, 0});   // parallel to the plate
    dirs.push_back({0, 0, 1});   // away from it
    RayHits h;
    h.resize(int(dirs.size()));
    for (std::size_t i = 0; i < dirs.size(); ++i) h.dx[i] = dirs[i].x, h.dy[i] = dirs[i].y, h.dz[i] = dirs[i].z;
    hit_mesh(mesh.triangles, o, int(dirs.size()), h);
    int hits = 0, second = 0;
    for (std::size_t i = 0; i < dirs.size(); ++i) {
        MeshHit ref = no_hit();
        for (const auto &tri : mesh.triangles) ref = hit_triangle(tri, o, dirs[i], ref);
        INFO("ray " << i);
        REQUIRE(std::memcmp(&ref.t, &h.t[i], sizeof(float)) == 0);
        CHECK(std::memcmp(&ref.u, &h.u[i], sizeof(float)) == 0);
        CHECK(std::memcmp(&ref.v, &h.v[i], sizeof(float)) == 0);
        CHECK(std::memcmp(&ref.cos_theta, &h.cos_theta[i], sizeof(float)) == 0);
        CHECK(std::memcmp(&ref.sin2_theta, &h.sin2_theta[i], sizeof(float)) == 0);
        CHECK(ref.surface == h.surface[i]);
        hits += ref.t >= 0;
        second += ref.t >= 0 && ref.surface == 1;
    }
    // The case covers hits on both surfaces and misses.
    CHECK(hits > 2000);
    CHECK(second > 100);
    CHECK(hits < int(dirs.size()));
}
