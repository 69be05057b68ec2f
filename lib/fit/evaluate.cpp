#include <fitmat/fit/evaluate.h>
#include <fitmat/engine/kernel.h>
#include <fitmat/scan/experiment.h>

#include <algorithm>
#include <cmath>

namespace fitmat {

HitSensor hit_sensor(const Material &m) {
    auto get = [&](const char *key, double fallback) {
        const auto &md = m.metadata;
        if (md.contains("sensor") && md["sensor"].contains(key) && md["sensor"][key].is_number()) return md["sensor"][key].get<double>();
        return fallback;
    };
    Sensor s;
    return {get("radiometric_constant", s.radiometric_constant), get("power_scale", s.power_scale), get("power_base", s.power_base),
            get("max_digits", s.max_digits)};
}

void evaluate_hits(const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m, std::size_t count,
                   float *power, float *digits) {
    const HitSensor hs = hit_sensor(m);
    const double ln_scale = std::log(hs.power_scale), ln_base = std::log(hs.power_base);
    const int N = m.grid;
    const auto rows = static_cast<kernel::uint>(m.factors.rows);
    const bool factors = !m.factors.values.empty();
    #pragma omp parallel for schedule(static)
    for (long long h = 0; h < static_cast<long long>(count); ++h) {
        const std::size_t i = std::size_t(h);
        float p = 0;
        if (theta_deg[i] >= 0 && theta_deg[i] < 90 && range_m[i] > 0 && std::isfinite(u[i]) && std::isfinite(v[i])) {
            const double th = double(theta_deg[i]) * M_PI / 180.0;
            const float c = float(std::cos(th)), s2 = float(std::sin(th) * std::sin(th));
            float f = kernel::retro_bsdf(m.family, m.value, m.roughness, c, s2);
            if (factors) {
                int ju = std::clamp(int(std::floor(u[i] * float(N))), 0, N - 1), iv = std::clamp(int(std::floor(v[i] * float(N))), 0, N - 1);
                const float *col = &m.factors.values[std::size_t(iv * N + ju) * rows];
                kernel::TexelPair tp = kernel::texel_pair(theta_deg[i], rows);
                f *= col[tp.j0] * (1 - tp.t) + col[tp.j1] * tp.t;
            }
            p = float(hs.radiometric_constant * f * c / (double(range_m[i]) * range_m[i]));
        }
        if (power) power[i] = p;
        if (digits) digits[i] = p > 0 ? float(std::clamp((std::log(double(p)) - ln_scale) / ln_base, 0.0, hs.max_digits)) : 0.0f;
    }
}

void evaluate_hits(Engine &engine, const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m,
                   std::size_t count, float *power, float *digits, std::uint64_t factors_id) {
    const HitSensor hs = hit_sensor(m);
    HitMaterial hm;
    hm.family = m.family;
    hm.value = m.value;
    hm.roughness = m.roughness;
    hm.grid = m.grid;
    hm.rows = m.factors.rows;
    hm.factors = m.factors.values;
    hm.factors_id = factors_id;
    hm.radiometric_constant = hs.radiometric_constant;
    hm.power_scale = hs.power_scale;
    hm.power_base = hs.power_base;
    hm.max_digits = hs.max_digits;
    if (!vulkan_evaluate_hits(engine, hm, u, v, theta_deg, range_m, count, power, digits))
        evaluate_hits(m, u, v, theta_deg, range_m, count, power, digits);
}

} // namespace fitmat
