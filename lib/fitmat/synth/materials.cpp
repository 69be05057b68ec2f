#include <fitmat/synth/materials.h>
#include <fitmat/synth/measured.h>
#include <fitmat/core/named.h>
#include <fitmat/core/error.h>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace fitmat::synth {

namespace {
constexpr double pi = std::numbers::pi;

// Oren & Nayar (1994), qualitative model, retro-reflection (phi_i = phi_r, theta_i = theta_r):
// f = rho/pi (A + B sin(theta) tan(theta)).
double oren_nayar(double rho, double sigma, double theta) {
    double s2 = sigma * sigma;
    double A = 1 - 0.5 * s2 / (s2 + 0.33), B = 0.45 * s2 / (s2 + 0.09);
    return rho / pi * (A + B * std::sin(theta) * std::tan(theta));
}

// Microfacet specular in retro-reflection: h = k, so D(theta_h = theta), F = F0 and
// f = F D G2 / (4 cos^2 theta) with G2 = 1 / (1 + 2 Lambda) (height-correlated Smith, GGX).
double ggx_retro(double f0, double alpha, double theta) {
    double c = std::cos(theta), c2 = c * c, s2 = 1 - c2, a2 = alpha * alpha;
    double den = a2 * c2 + s2;
    double D = a2 / (pi * den * den);
    double t2 = s2 / std::max(c2, 1e-12);
    double lambda = 0.5 * (-1 + std::sqrt(1 + a2 * t2));
    double G2 = 1 / (1 + 2 * lambda);
    return f0 * D * G2 / (4 * std::max(c2, 1e-12));
}

std::uint64_t mix(std::uint64_t x) {
    x ^= x >> 33; x *= 0xff51afd7ed558ccdULL; x ^= x >> 33; x *= 0xc4ceb9fe1a85ec53ULL; x ^= x >> 33;
    return x;
}
double lattice(std::uint64_t seed, long i, long j) {
    std::uint64_t h = mix(seed ^ mix(static_cast<std::uint64_t>(i) * 0x9E3779B97F4A7C15ULL ^ static_cast<std::uint64_t>(j)));
    return (h >> 11) * (1.0 / 9007199254740992.0) * 2 - 1; // uniform -1..1
}
// Value noise, smoothstep-interpolated, unit lattice, range about -1..1.
double value_noise(std::uint64_t seed, double x, double y) {
    long i = static_cast<long>(std::floor(x)), j = static_cast<long>(std::floor(y));
    double fx = x - i, fy = y - j;
    fx = fx * fx * (3 - 2 * fx);
    fy = fy * fy * (3 - 2 * fy);
    double a = lattice(seed, i, j), b = lattice(seed, i + 1, j), c = lattice(seed, i, j + 1), d = lattice(seed, i + 1, j + 1);
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy;
}
// A flat, uniform Lambertian (Oren-Nayar at sigma 0 is rho / pi).
Material panel(const char *name, const char *description, double rho) {
    Material m;
    m.name = name;
    m.description = description;
    m.albedo = rho;
    m.sigma = 0;
    m.contrast = 0;
    m.reference_reflectance = rho;
    return m;
}
} // namespace

double Material::retro_bsdf(double theta) const {
    if (!curve.empty()) return measured_retro(curve, theta);
    double shadow = aspect > 0 ? std::max(0.0, 1 - aspect * std::tan(theta)) : 1.0;
    return shadow * (oren_nayar(albedo, sigma, theta) + (f0 > 0 ? ggx_retro(f0, alpha, theta) : 0.0));
}

double texture(const Material &m, std::uint64_t seed, double u, double v) {
    double s = m.scale_m, t = 0;
    switch (m.pattern) {
    case Pattern::noise: t = 0.7 * value_noise(seed, u / s, v / s) + 0.3 * value_noise(seed + 1, 2 * u / s, 2 * v / s); break;
    case Pattern::brushed: t = value_noise(seed, u / (6 * s), v / (0.4 * s)); break;
    case Pattern::weave: t = std::sin(2 * pi * u / s) * std::sin(2 * pi * v / s) + 0.3 * value_noise(seed, u / s, v / s); break;
    case Pattern::cells: t = std::abs(std::sin(pi * u / s)) * std::abs(std::sin(pi * v / s)) * 2 - 1; break;
    case Pattern::fingers: {
        double f = std::fmod(std::abs(u), s) / s;             // thin metal fingers along v
        t = (f < 0.12 ? 1.0 : -0.12) + 0.2 * value_noise(seed, u / s, v / s);
        break;
    }
    }
    return std::max(0.0, 1 + m.contrast * t);
}

const std::vector<Material> &library() {
    static const std::vector<Material> lib = {
        {"white_paint", "rough white paint: bright, rough diffuse", 0.85, 0.30, 0, 0.2, 0, Pattern::noise, 0.03, 0.010, false},
        {"black_paint", "black paint: dark rough diffuse, returns vanish near 50 deg", 0.095, 0.35, 0, 0.2, 0, Pattern::noise, 0.05, 0.010, false},
        {"silica_black", "silica black coating: very rough, dark, strong back-scatter", 0.10, 0.70, 0, 0.2, 0, Pattern::noise, 0.06, 0.008, false},
        {"kapton", "kapton film: amber body under a glossy polyimide surface", 0.22, 0.15, 0.07, 0.10, 0, Pattern::noise, 0.03, 0.012, true},
        {"kapton_netting", "kapton netting: open weave, dark, slightly glossy", 0.10, 0.40, 0.03, 0.18, 0, Pattern::weave, 0.20, 0.006, true},
        {"honeycomb", "honeycomb core: cell walls shadow the floor from 30 deg", 0.45, 0.30, 0, 0.2, 1.2, Pattern::cells, 0.12, 0.006, false},
        {"astroquartz", "astroQuartz-like fabric: bright woven quartz, rough diffuse", 0.70, 0.50, 0, 0.2, 0, Pattern::weave, 0.06, 0.004, false},
        {"brushed_aluminium", "brushed aluminium: metallic lobe over a weak diffuse", 0.15, 0.25, 0.90, 0.28, 0, Pattern::brushed, 0.05, 0.010, true},
        {"mli_foil", "MLI foil: crinkled metallised film, sharp lobe, dark at angle", 0.05, 0.30, 0.85, 0.14, 0, Pattern::noise, 0.10, 0.006, true},
        {"solar_cell", "solar cell: dark AR-coated silicon, cover glass, metal fingers", 0.15, 0.20, 0.04, 0.05, 0, Pattern::fingers, 0.40, 0.0025, true},
        {"cfrp", "CFRP: woven carbon fibre in glossy resin", 0.12, 0.30, 0.05, 0.20, 0, Pattern::weave, 0.10, 0.005, true},
        panel("panel_white", "white calibration panel: Lambertian, reflectance 0.99 (Spectralon-like)", 0.99),
        panel("panel_grey", "grey calibration panel: Lambertian, reflectance 0.5", 0.5),
    };
    return lib;
}

const Material &find_material(const std::string &name) {
    if (name.rfind(kMeasuredPrefix, 0) != 0) return find_named(library(), name, "material");
    const auto &all = measured_library();
    for (const auto &m : all)
        if (m.name == name) return m;
    // "measured:NAME": the one curve of that name, whatever its source.
    const Material *found = nullptr;
    for (const auto &m : all)
        if (m.name.substr(m.name.find('/') + 1) == name.substr(kMeasuredPrefix.size())) {
            if (found) throw Error(ErrorKind::bad_input, "measured material '" + name + "' is ambiguous: name its source (" + found->name + ", " + m.name + ")");
            found = &m;
        }
    if (found) return *found;
    return find_named(all, name, "measured material");
}

} // namespace fitmat::synth
