#include <fitmat/fit/calibrate.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>

namespace fitmat {

namespace {

// Per step, the sums of measured x simulated and simulated^2 over its cells with a value.
struct StepSums { double xy = 0, yy = 0; int n = 0; };

} // namespace

Calibration calibrate(const Dataset &d, Engine &engine, int grid, int resamples, std::uint64_t seed) {
    const Experiment &e = d.experiment;
    if (!(e.reference_reflectance > 0))
        fail_input(d.folder, "not a calibration panel scan: experiment.json has no sample.reference_reflectance");
    GridSet ref = compute_grids(d, grid);
    Experiment unit = e;
    unit.sensor.radiometric_constant = 1;
    Layout L = make_layout(unit, ref.spec, SimOptions{});
    // A Lambertian: Fujii's Oren-Nayar at roughness 0 is tint / pi (MDL.md); no threshold
    // and no ceiling in the simulation, the measured grids keep what the sensor kept.
    ParamSet p = base_params(kernel::FM_DIFFUSE_FUJII, float(e.reference_reflectance), 0.0f, unit);
    p.ceiling_digits = 1e30f;
    SimGrids sim = engine.simulate(L, {&p, 1}, nullptr);
    std::vector<StepSums> steps;
    Calibration c;
    c.reference_reflectance = e.reference_reflectance;
    const double ceiling = e.sensor.power(e.sensor.max_digits - 1);
    for (int s = 0; s < ref.step_limit; ++s) {
        StepSums t;
        for (int k = 0; k < ref.cells(); ++k) {
            const double x = ref.power[ref.at(s, k)], y = sim.power[std::size_t(ref.at(s, k))];
            // A cell at the receiver's ceiling holds a clipped reading: it bounds K, it does not measure it.
            if (!std::isfinite(x) || !(y > 0) || x >= ceiling) continue;
            t.xy += x * y;
            t.yy += y * y;
            ++t.n;
        }
        if (t.n > 0) steps.push_back(t);
    }
    if (steps.empty()) fail_input(d.folder, "the panel scan has no cell with a value below the receiver's ceiling within the step limit");
    auto scale = [](const std::vector<StepSums> &v, const std::vector<int> *pick) {
        double xy = 0, yy = 0;
        for (std::size_t i = 0; i < (pick ? pick->size() : v.size()); ++i) {
            const StepSums &t = v[pick ? std::size_t((*pick)[i]) : i];
            xy += t.xy;
            yy += t.yy;
        }
        return xy / yy;
    };
    c.radiometric_constant = scale(steps, nullptr);
    c.steps_used = int(steps.size());
    for (const auto &t : steps) c.values_used += t.n;
    std::mt19937_64 rng(seed);
    std::uniform_int_distribution<int> any(0, int(steps.size()) - 1);
    double s1 = 0, s2 = 0;
    for (int b = 0; b < resamples; ++b) {
        std::vector<int> pick(steps.size());
        for (int &i : pick) i = any(rng);
        const double k = scale(steps, &pick);
        s1 += k;
        s2 += k * k;
    }
    const double mean = s1 / resamples;
    c.uncertainty = std::sqrt(std::max(0.0, s2 / resamples - mean * mean));
    return c;
}

void write_radiometric_constant(const std::filesystem::path &dataset, double k) {
    if (!(k > 0 && std::isfinite(k))) throw Error(ErrorKind::bad_input, "radiometric constant must be positive and finite");
    const std::filesystem::path file = dataset / "experiment.json";
    std::ifstream in(file, std::ios::binary);
    if (!in) fail_input(file, "cannot open file");
    std::ostringstream ss;
    ss << in.rdbuf();
    nlohmann::json j = nlohmann::json::parse(ss.str(), nullptr, false);
    if (j.is_discarded() || !j.is_object() || !j.contains("sensor") || !j["sensor"].is_object())
        fail_input(file, "not a fitmat-scan/1 experiment.json (no 'sensor' object)");
    // Only a file that reads as a dataset is changed.
    parse_experiment(ss.str(), file);
    j["sensor"]["radiometric_constant"] = k;
    write_file_atomically(file, j.dump(1) + "\n");
}

} // namespace fitmat
