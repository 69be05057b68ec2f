#include <fitmat/simulate/scan_material.h>
#include <fitmat/core/error.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/simulate/evaluate_hits.h>

#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>
#include <random>

namespace fitmat {

std::vector<std::vector<PlyVertex>> scan_material(Engine &engine, const Material &m, const Experiment &experiment, const ScanOptions &o) {
    // An experiment without a calibrated K scans at the K the material's reflectances are
    // relative to (its metadata.sensor, as fm_material_evaluate).
    Experiment e = experiment;
    if (!e.sensor.radiometric_calibrated) e.sensor.radiometric_constant = hit_sensor(m).radiometric_constant;
    SimOptions so;
    so.all_beams = true;
    so.subrays = o.subrays;
    Layout L = make_layout(e, make_grid_spec(e.roi, m.grid), so);
    ParamSet p = base_params(m.family, m.value, m.roughness, e, o.threshold_digits ? float(e.sensor.engine_digits(*o.threshold_digits)) : -1e30f);
    const ParamSet mix = material_base(m);   // the material's lobes beside its body
    p.lobe_family = mix.lobe_family;
    p.lobe_weight = mix.lobe_weight;
    p.lobe_roughness = mix.lobe_roughness;
    p.lobe2_weight = mix.lobe2_weight;
    p.lobe2_roughness = mix.lobe2_roughness;
    BeamReturns r = engine.beams(L, p, &m.factors);
    std::vector<std::vector<PlyVertex>> clouds(e.steps.size());
    std::mt19937_64 rng(o.seed);
    const double k_shape = 1.0 / (o.speckle * o.speckle);
    std::gamma_distribution<double> speckle(k_shape, 1.0 / k_shape);
    std::normal_distribution<double> N(0, 1);
    for (int b = 0; b < L.beams(); ++b) {
        if (!(r.prob[b] > 0.5f) || !(r.power[b] > 0)) continue;
        const int st = L.step_of(b);
        glm::dmat4 pose = glm::affineInverse(glm::dmat4(L.sensor_to_sample[st]));
        glm::dvec3 hit(pose * glm::dvec4(glm::dvec2(L.beam_hit_uv[b]), 0, 1));
        double range = glm::length(hit);
        double power = r.power[b] / r.prob[b];
        if (o.noise) {
            power *= speckle(rng);
            range += e.sensor.range_noise_m * N(rng);
        }
        double d = std::clamp(std::round(e.sensor.digits(power)), 0.0, e.sensor.max_digits);
        glm::dvec3 x = glm::normalize(hit) * range;
        clouds[st].push_back({x.x, x.y, x.z, d});
    }
    return clouds;
}

GridMetrics compare_scans(const Material &m, const Dataset &measured, const Dataset &simulated) {
    if (measured.steps.size() != simulated.steps.size())
        throw Error(ErrorKind::bad_input, "compare: the measured scan has " + std::to_string(measured.steps.size()) +
                                              " steps and the simulated one " + std::to_string(simulated.steps.size()));
    const GridSet ref = compute_grids(measured, m.grid), sim = compute_grids(simulated, m.grid);
    return compare_power(ref.power, std::span<const double>(sim.power), ref.cells(), ref.step_limit);
}

} // namespace fitmat
