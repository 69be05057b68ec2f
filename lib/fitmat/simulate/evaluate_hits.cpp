#include <fitmat/simulate/evaluate_hits.h>
#include <fitmat/engine/kernel.h>
#include <fitmat/scan/experiment.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace fitmat {

HitSensor hit_sensor(const Material &m) {
    auto get = [&](const char *key, double fallback) {
        const auto &md = m.metadata;
        if (md.contains("sensor") && md["sensor"].contains(key) && md["sensor"][key].is_number()) return md["sensor"][key].get<double>();
        return fallback;
    };
    Sensor s;
    HitSensor h{get("radiometric_constant", s.radiometric_constant), get("power_scale", s.power_scale), get("power_base", s.power_base),
                get("max_digits", s.max_digits)};
    const auto &md = m.metadata;
    if (md.contains("sensor") && md["sensor"].contains("digits_law") && md["sensor"]["digits_law"].is_string()) {
        const std::string law = md["sensor"]["digits_law"];
        if (law == "linear") h.law = DigitsLaw::linear;
        if (law == "table" && md["sensor"].contains("table_digits") && md["sensor"].contains("table_power_w")) {
            h.law = DigitsLaw::table;
            h.table_digits = md["sensor"]["table_digits"].get<std::vector<double>>();
            h.table_power_w = md["sensor"]["table_power_w"].get<std::vector<double>>();
        }
    }
    return h;
}

namespace {
// The digits of a law other than the exponential one, from the power, on the host.
void law_digits(const HitSensor &hs, const float *power, float *digits, std::size_t count) {
    Sensor s;
    s.law = hs.law;
    s.power_scale = hs.power_scale;
    s.table_digits = hs.table_digits;
    s.table_power_w = hs.table_power_w;
    for (std::size_t i = 0; i < count; ++i)
        digits[i] = power[i] > 0 ? float(std::clamp(s.digits(double(power[i])), 0.0, hs.max_digits)) : 0.0f;
}
} // namespace

namespace {

// What one hit's evaluation reads of the material and the sensor, computed once per call.
struct HitConstants {
    kernel::BsdfConsts k;      // the BSDF's per-material constants (fm/bsdf/terms.h)
    kernel::BsdfConsts lobe;   // the lobe's, beside the body (zero without)
    kernel::BsdfConsts lobe2;  // the second lobe's, of the same family (zero without)
    float K, ln_scale, ln_base, max_digits;
    int grid, rows;
    const float *table;        // the factors, [cell * rows + row]; null without
};

constexpr int kBlock = 256;  // hits per vector loop

// A block of kBlock hits, the same float arithmetic as shaders/evaluate.comp (fm_cos_deg,
// fm_log), with the family and the factor lookup fixed so that the compiler vectorises it
// (SIMD lanes over hits, no branch). The inputs come sanitised: an invalid hit (ok 0) is
// evaluated at 0 deg, 1 m and the cell (0, 0), and dropped.
// Not inlined: inside the OpenMP region GCC 12 leaves some families' loops scalar.
template <kernel::uint Family, kernel::uint Lobe, bool Two, bool Factors>
[[gnu::noinline]] void evaluate_block(const HitConstants &hc, const float *tb, const float *rb, const float *ub, const float *vb, const float *ok,
                    float *pw, float *dg) {
    const kernel::BsdfConsts k = hc.k, kl = hc.lobe, kl2 = hc.lobe2;
    const float K = hc.K, ln_scale = hc.ln_scale, ln_base = hc.ln_base, max_digits = hc.max_digits;
    const int N = hc.grid, rows = hc.rows;
    const float *table = hc.table;
    #pragma omp simd
    for (int j = 0; j < kBlock; ++j) {
        const float t = tb[j], r = rb[j];
        const float c = kernel::fm_cos_deg(t), s = kernel::fm_sin_deg(t);
        const kernel::SubrayTerms st = kernel::subray_terms(c, s * s);
        float f = kernel::bsdf_eval(Family, k, st);
        if constexpr (Lobe != kernel::FM_NO_LOBE) f += kernel::bsdf_eval(Lobe, kl, st);
        if constexpr (Lobe != kernel::FM_NO_LOBE && Two) f += kernel::bsdf_eval(Lobe, kl2, st);
        if constexpr (Factors) {
            const int ju = std::clamp(int(std::floor(ub[j] * float(N))), 0, N - 1);
            const int iv = std::clamp(int(std::floor(vb[j] * float(N))), 0, N - 1);
            const int col = (iv * N + ju) * rows;
            const kernel::TexelPair tp = kernel::texel_pair(t, kernel::uint(rows));
            f *= table[col + int(tp.j0)] * (1 - tp.t) + table[col + int(tp.j1)] * tp.t;
        }
        pw[j] = ok[j] * (K * f * c / (r * r));
    }
    // Eq. 1 inverted, clipped to 0..max, in a loop of its own: within the loop above GCC 12
    // gives up vectorising it ("no vectype"), and so it does with std::clamp.
    #pragma omp simd
    for (int j = 0; j < kBlock; ++j) {
        const float p = pw[j];
        const float d = (kernel::fm_log(p > 1e-38f ? p : 1e-38f) - ln_scale) / ln_base;
        const float lo = d > 0 ? d : 0.0f;
        dg[j] = p > 0 ? (lo < max_digits ? lo : max_digits) : 0.0f;
    }
}

// One family's call: blocks of hits across the OpenMP threads, each copied into local
// arrays (a short tail padded with invalid hits), evaluated, then copied to the outputs
// asked for.
template <kernel::uint Family, kernel::uint Lobe, bool Two, bool Factors>
void evaluate_family(const Material &m, const HitSensor &hs, const float *u, const float *v, const float *theta_deg,
                     const float *range_m, std::size_t count, float *power, float *digits) {
    const kernel::BsdfConsts lobe = Lobe != kernel::FM_NO_LOBE ? kernel::bsdf_consts(Lobe, m.lobe_weight, m.lobe_roughness) : kernel::BsdfConsts{0, 0, 0};
    const kernel::BsdfConsts lobe2 = Lobe != kernel::FM_NO_LOBE && Two ? kernel::bsdf_consts(Lobe, m.lobe2_weight, m.lobe2_roughness) : kernel::BsdfConsts{0, 0, 0};
    const HitConstants hc{kernel::bsdf_consts(Family, m.value, m.roughness), lobe, lobe2, float(hs.radiometric_constant),
                          float(std::log(hs.power_scale)), float(std::log(hs.power_base)), float(hs.max_digits), m.grid,
                          m.factors.rows, Factors ? m.factors.values.data() : nullptr};
    const long long blocks = (static_cast<long long>(count) + kBlock - 1) / kBlock;
    #pragma omp parallel for schedule(static)
    for (long long blk = 0; blk < blocks; ++blk) {
        const std::size_t h0 = std::size_t(blk) * kBlock, n = std::min<std::size_t>(kBlock, count - h0);
        alignas(32) float tb[kBlock], rb[kBlock], ub[kBlock], vb[kBlock], ok[kBlock], pw[kBlock], dg[kBlock];
        for (int j = 0; j < kBlock; ++j) {
            const bool in = std::size_t(j) < n;
            const float th = in ? theta_deg[h0 + j] : -1.0f, r = in ? range_m[h0 + j] : 0.0f;
            const float uu = in ? u[h0 + j] : 0.0f, vv = in ? v[h0 + j] : 0.0f;
            const bool valid = th >= 0 && th < 90 && r > 0 && std::isfinite(uu) && std::isfinite(vv);
            tb[j] = valid ? th : 0.0f;
            rb[j] = valid ? r : 1.0f;
            ub[j] = valid ? uu : 0.0f;
            vb[j] = valid ? vv : 0.0f;
            ok[j] = valid ? 1.0f : 0.0f;
        }
        evaluate_block<Family, Lobe, Two, Factors>(hc, tb, rb, ub, vb, ok, pw, dg);
        if (power) std::copy_n(pw, n, power + h0);
        if (digits) std::copy_n(dg, n, digits + h0);
    }
}

} // namespace

void evaluate_hits(const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m, std::size_t count,
                   float *power, float *digits) {
    const HitSensor hs = hit_sensor(m);
    if (hs.law != DigitsLaw::exponential && digits) {
        std::vector<float> own;
        if (!power) own.resize(count), power = own.data();
        evaluate_hits(m, u, v, theta_deg, range_m, count, power, nullptr);
        law_digits(hs, power, digits, count);
        return;
    }
    bool known = false;
    kernel::with_family(m.family, [&](auto family) {
        known = true;
        constexpr kernel::uint F = decltype(family)::value;
        auto with_lobe = [&](auto lobe) {
            constexpr kernel::uint Lb = decltype(lobe)::value;
            const bool two = Lb != kernel::FM_NO_LOBE && m.has_second_lobe();
            if (m.factors.values.empty()) {
                if (two) evaluate_family<F, Lb, true, false>(m, hs, u, v, theta_deg, range_m, count, power, digits);
                else evaluate_family<F, Lb, false, false>(m, hs, u, v, theta_deg, range_m, count, power, digits);
            } else {
                if (two) evaluate_family<F, Lb, true, true>(m, hs, u, v, theta_deg, range_m, count, power, digits);
                else evaluate_family<F, Lb, false, true>(m, hs, u, v, theta_deg, range_m, count, power, digits);
            }
        };
        // Only the glossy families are lobes (read_material checks it).
        if (!m.has_lobe()) with_lobe(std::integral_constant<kernel::uint, kernel::FM_NO_LOBE>{});
        else if (m.lobe_family == kernel::FM_SIMPLE_GLOSSY) with_lobe(std::integral_constant<kernel::uint, kernel::FM_SIMPLE_GLOSSY>{});
        else if (m.lobe_family == kernel::FM_BECKMANN_SMITH) with_lobe(std::integral_constant<kernel::uint, kernel::FM_BECKMANN_SMITH>{});
        else with_lobe(std::integral_constant<kernel::uint, kernel::FM_GGX_SMITH>{});
    });
    if (!known) {  // no such family: no return, as bsdf_eval gives
        if (power) std::fill_n(power, count, 0.0f);
        if (digits) std::fill_n(digits, count, 0.0f);
    }
}

void evaluate_hits(Engine &engine, const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m,
                   std::size_t count, float *power, float *digits, std::uint64_t factors_id) {
    const HitSensor hs = hit_sensor(m);
    if (hs.law != DigitsLaw::exponential && digits) {
        std::vector<float> own;
        if (!power) own.resize(count), power = own.data();
        evaluate_hits(engine, m, u, v, theta_deg, range_m, count, power, nullptr, factors_id);
        law_digits(hs, power, digits, count);
        return;
    }
    HitMaterial hm;
    hm.family = m.family;
    hm.value = m.value;
    hm.roughness = m.roughness;
    if (m.has_lobe()) {
        hm.lobe_family = m.lobe_family;
        hm.lobe_weight = m.lobe_weight;
        hm.lobe_roughness = m.lobe_roughness;
        if (m.has_second_lobe()) {
            hm.lobe2_weight = m.lobe2_weight;
            hm.lobe2_roughness = m.lobe2_roughness;
        }
    }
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
