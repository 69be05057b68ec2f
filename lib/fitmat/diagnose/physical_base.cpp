#include <fitmat/diagnose/physical_base.h>
#include <fitmat/core/error.h>
#include <fitmat/model/bsdf.h>

#include <algorithm>
#include <cmath>
#include <numeric>

namespace fitmat::diagnose {

namespace {

// A candidate shape: the body's family and roughness, and the lobe as a share of the body's
// tint (the lobe's tint over the body's, kept when the body's tint changes) and its roughness.
struct Shape {
    std::uint32_t family;
    double roughness;
    double lobe_ratio = 0, lobe_roughness = 0;   // ratio 0: no lobe
    double lobe2_ratio = 0, lobe2_roughness = 0; // a second GGX lobe beside the first; ratio 0: none
};

constexpr std::uint32_t kLobeFamily = kernel::FM_GGX_SMITH;
// The sharpest lobe tried: a mirror's spike falls some 300-fold from 0 to 1 deg (MERL
// chrome, data/), which a GGX lobe follows at alpha ~ 0.004 (D(1 deg) / D(0) =
// (1 + tan^2(1 deg) / alpha^2)^-2); the kernels hold alpha down to 0.001 (shaders/fm/bsdf).
constexpr double kMinLobeRoughness = 0.003;
// Models per engine batch.
constexpr std::size_t kBatch = 32;

double clamp_rough(std::uint32_t family, double r) {
    const BsdfFamily &f = bsdf_family(family);
    return std::clamp(r, f.roughness_min, f.roughness_max);
}

Model model_of(const Model &sensor, const Shape &s, double value) {
    Model m = sensor;
    m.family = s.family;
    m.roughness = clamp_rough(s.family, s.roughness);
    m.lobe_family = s.lobe_ratio > 0 ? kLobeFamily : kernel::FM_NO_LOBE;
    m.lobe_weight = std::min(1.0, s.lobe_ratio * value);
    m.lobe_roughness = std::clamp(s.lobe_roughness, kMinLobeRoughness, 1.0);
    m.lobe2_weight = s.lobe_ratio > 0 && s.lobe2_ratio > 0 ? std::min(1.0, s.lobe2_ratio * value) : 0.0;
    m.lobe2_roughness = std::clamp(s.lobe2_roughness, kMinLobeRoughness, 1.0);
    return m;
}

struct Scored {
    Shape shape;
    double chi2 = INFINITY;
    std::vector<float> albedo;
};

// Every shape scored on all steps from the start albedo, in one engine batch.
std::vector<Scored> score(Problem &P, const Model &sensor, const std::vector<Shape> &shapes, const std::vector<float> &albedo, double value) {
    std::vector<Model> models;
    for (const Shape &s : shapes) models.push_back(model_of(sensor, s, value));
    std::vector<Score> sc;
    for (std::size_t i = 0; i < models.size(); i += kBatch) {
        std::vector<Score> part = P.evaluate(std::span<const Model>(models).subspan(i, std::min(kBatch, models.size() - i)), albedo);
        sc.insert(sc.end(), part.begin(), part.end());
    }
    std::vector<Scored> out;
    for (std::size_t i = 0; i < shapes.size(); ++i) out.push_back({shapes[i], std::isfinite(sc[i].chi2_power) ? sc[i].chi2_power : INFINITY, sc[i].albedo});
    return out;
}

const Scored &best_of(const std::vector<Scored> &v) {
    return *std::min_element(v.begin(), v.end(), [](const Scored &a, const Scored &b) { return a.chi2 < b.chi2; });
}

// Two rounds of finer grids around the best point, each one batch: the roughness (and the
// lobe's ratio, in log, and roughness) at +-2 of a spacing that halves each round.
Scored refine(Problem &P, const Model &sensor, Scored best, const std::vector<float> &albedo, double value, double step_r, double step_lr,
              double step_lobe_r) {
    for (int round = 0; round < 2; ++round) {
        std::vector<Shape> shapes;
        const Shape c = best.shape;
        for (int i = -2; i <= 2; ++i) {
            const double r = clamp_rough(c.family, c.roughness + i * step_r);
            if (c.lobe_ratio <= 0) {
                shapes.push_back({c.family, r});
                continue;
            }
            for (int j = -2; j <= 2; ++j)
                for (int k = -2; k <= 2; ++k)
                    shapes.push_back({c.family, r, c.lobe_ratio * std::exp(j * step_lr), std::clamp(c.lobe_roughness * std::exp(k * step_lobe_r), kMinLobeRoughness, 1.0)});
        }
        const Scored b = best_of(score(P, sensor, shapes, albedo, value));   // a copy: the batch is a temporary
        if (b.chi2 < best.chi2) best = b;
        step_r *= 0.5;
        step_lr *= 0.5;
        step_lobe_r *= 0.5;
    }
    return best;
}

// Two rounds of finer grids around a three-component shape, each one batch: the two lobes'
// ratios (in log) and roughnesses at -1, 0, +1 of a spacing that halves each round, then
// the body's roughness.
Scored refine_two_lobes(Problem &P, const Model &sensor, Scored best, const std::vector<float> &albedo, double value) {
    double step_lr = 0.5, step_r = 0.3;
    for (int round = 0; round < 2; ++round) {
        std::vector<Shape> shapes;
        const Shape c = best.shape;
        for (int i = -1; i <= 1; ++i)
            for (int j = -1; j <= 1; ++j)
                for (int k = -1; k <= 1; ++k)
                    for (int l = -1; l <= 1; ++l) {
                        Shape s = c;
                        s.lobe_ratio = c.lobe_ratio * std::exp(i * step_lr);
                        s.lobe_roughness = std::clamp(c.lobe_roughness * std::exp(j * step_r), kMinLobeRoughness, 1.0);
                        s.lobe2_ratio = c.lobe2_ratio * std::exp(k * step_lr);
                        s.lobe2_roughness = std::clamp(c.lobe2_roughness * std::exp(l * step_r), kMinLobeRoughness, 1.0);
                        shapes.push_back(s);
                    }
        for (int i = -2; i <= 2; ++i) {
            Shape s = c;
            s.roughness = clamp_rough(c.family, c.roughness + i * 0.15 * std::pow(0.5, round));
            shapes.push_back(s);
        }
        const Scored b = best_of(score(P, sensor, shapes, albedo, value));
        if (b.chi2 < best.chi2) best = b;
        step_lr *= 0.5;
        step_r *= 0.5;
    }
    return best;
}

// Held-out power chi^2 of each shape, k-fold over steps (step k in fold k mod K): the
// albedo profiled on the other steps, the shape's parameters as fitted on all.
std::vector<double> held_out(Problem &P, const Model &sensor, const std::vector<Shape> &shapes, const std::vector<float> &albedo, double value,
                             int folds) {
    std::vector<Model> models;
    for (const Shape &s : shapes) models.push_back(model_of(sensor, s, value));
    std::vector<double> out(shapes.size(), 0.0);
    for (int f = 0; f < folds; ++f) {
        std::vector<char> fit(std::size_t(P.steps())), use(std::size_t(P.steps()));
        for (int k = 0; k < P.steps(); ++k) {
            fit[std::size_t(k)] = k % folds != f;
            use[std::size_t(k)] = k % folds == f;
        }
        std::vector<Score> sc = P.evaluate(models, albedo, fit, use);
        for (std::size_t i = 0; i < shapes.size(); ++i) out[i] += sc[i].chi2_power;
    }
    return out;
}

// A candidate shape as a base, at the flat field's tint `value`.
PhysicalBase as_base(const Shape &s, double value) {
    PhysicalBase b;
    b.family = s.family;
    b.value = value;
    b.roughness = clamp_rough(s.family, s.roughness);
    if (s.lobe_ratio > 0) {
        b.lobe_family = kLobeFamily;
        b.lobe_weight = std::min(1.0, s.lobe_ratio * value);
        b.lobe_roughness = s.lobe_roughness;
        if (s.lobe2_ratio > 0) {
            b.lobe2_weight = std::min(1.0, s.lobe2_ratio * value);
            b.lobe2_roughness = s.lobe2_roughness;
        }
    }
    return b;
}

} // namespace

PhysicalBase fit_physical_base(Problem &P, const Model &sensor, const PhysicalOptions &o, PhysicalFitReport *report) {
    const std::uint32_t diffuse = o.classic_diffuse ? kernel::FM_DIFFUSE_CLASSIC : kernel::FM_DIFFUSE_FUJII;
    // The start albedo: a diffuse body's, profiled once from a flat field.
    std::vector<float> albedo(std::size_t(P.cells()), 0.5f);
    {
        Model d = model_of(sensor, {diffuse, 0.3}, 0.5);
        albedo = P.evaluate({&d, 1}, albedo)[0].albedo;
    }
    FactorTable unused;
    const double value = albedo_field(albedo, P.reference().spec.n, 1, unused);

    // Coarse candidates: each family alone over its roughness, and the diffuse body with a
    // GGX lobe over the lobe's share and roughness; and a broad GGX sheen as the body with a
    // sharper GGX spike as the lobe, the two glossy lobes of a metal or a clear coat whose
    // spike at normal incidence falls faster than one lobe's tail (../shared/MDL.md, "A base
    // of more than one lobe": a normalized_mix of two microfacet_ggx_smith_bsdf).
    std::vector<Shape> alone, lobed;
    for (int i = 0; i <= 10; ++i) alone.push_back({diffuse, 0.1 * i});
    const double glossy_r[] = {0.02, 0.03, 0.05, 0.08, 0.12, 0.18, 0.25, 0.35, 0.5, 0.7, 1.0};
    for (std::uint32_t fam : {kernel::FM_SIMPLE_GLOSSY, kernel::FM_GGX_SMITH, kernel::FM_BECKMANN_SMITH})
        for (double r : glossy_r) alone.push_back({fam, r});
    for (double r : {0.0, 0.35, 0.7, 1.0})
        // The lobe's share reaches a mirror's (a metal's body is a thousandth of its spike);
        // its tint stays within libbsdf's clamp at 1 (model_of).
        for (double ratio : {0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0})
            for (double lr : {0.003, 0.006, 0.01, 0.02, 0.04, 0.08, 0.15, 0.3, 0.5}) lobed.push_back({diffuse, r, ratio, lr});
    for (double r : {0.08, 0.15, 0.3, 0.5})
        for (double ratio : {0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0})
            for (double lr : {0.003, 0.006, 0.01, 0.02, 0.04, 0.08, 0.15, 0.3})
                if (lr < 0.75 * r) lobed.push_back({kernel::FM_GGX_SMITH, r, ratio, lr});
    std::vector<Shape> all = alone;
    all.insert(all.end(), lobed.begin(), lobed.end());
    std::vector<Scored> coarse = score(P, sensor, all, albedo, value);
    const Scored a0 = best_of(std::vector<Scored>(coarse.begin(), coarse.begin() + std::ptrdiff_t(alone.size())));
    const Scored b0 = best_of(std::vector<Scored>(coarse.begin() + std::ptrdiff_t(alone.size()), coarse.end()));
    const bool glossy_alone = bsdf_family(a0.shape.family).glossy;
    const Scored a = refine(P, sensor, a0, albedo, value, glossy_alone ? 0.25 * a0.shape.roughness : 0.05, 0, 0);
    const bool glossy_body = bsdf_family(b0.shape.family).glossy;
    const Scored b = refine(P, sensor, b0, albedo, value, glossy_body ? 0.25 * b0.shape.roughness : 0.15, 0.5, 0.3);

    // Three components: a diffuse body under a broad sheen and a sharp spike, both GGX (a
    // paint or a plastic whose gloss has a specular peak at normal incidence beside a wider
    // sheen: ../shared/MDL.md, "A base of more than one lobe"). The best diffuse body with one
    // lobe gets a second lobe, at least twice as sharp or twice as broad as the first; the
    // refinement then moves both, and they may end alike where one lobe's tint would pass 1.
    Scored seed = b;
    if (bsdf_family(b.shape.family).glossy) {
        seed = Scored{};
        for (std::size_t i = alone.size(); i < coarse.size(); ++i)
            if (!bsdf_family(coarse[i].shape.family).glossy && coarse[i].chi2 < seed.chi2) seed = coarse[i];
    }
    std::vector<Shape> two;
    if (std::isfinite(seed.chi2))
        for (double ratio : {0.003, 0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0})
            for (double lr : {0.003, 0.006, 0.01, 0.02, 0.04, 0.08, 0.15, 0.3, 0.5, 0.8}) {
                const double q = lr / seed.shape.lobe_roughness;
                if (q > 0.5 && q < 2) continue;
                Shape s = seed.shape;
                s.lobe2_ratio = ratio;
                s.lobe2_roughness = lr;
                two.push_back(s);
            }
    Scored c;
    if (!two.empty()) {
        const Scored c0 = best_of(score(P, sensor, two, albedo, value));
        c = refine_two_lobes(P, sensor, c0, albedo, value);
    }

    std::vector<Shape> tried = {a.shape, b.shape};
    if (std::isfinite(c.chi2)) tried.push_back(c.shape);
    std::vector<double> h = held_out(P, sensor, tried, albedo, value, o.folds);
    const double gain = h[0] > 0 ? 1.0 - h[1] / h[0] : 0.0;
    const bool keep_lobe = std::isfinite(gain) && gain >= o.min_lobe_gain;
    // The second lobe is kept where it gains as much again over the better of the others.
    const double h_before = keep_lobe ? h[1] : h[0];
    const double gain2 = tried.size() > 2 && h_before > 0 ? 1.0 - h[2] / h_before : 0.0;
    const bool keep_two = tried.size() > 2 && std::isfinite(gain2) && gain2 >= o.min_lobe_gain;
    const Scored &chosen = keep_two ? c : keep_lobe ? b : a;

    // The material's tint: the chosen shape's profiled albedo, as the diagnosis's value.
    FactorTable t;
    double v = albedo_field(chosen.albedo, P.reference().spec.n, 1, t);
    PhysicalBase out;
    out.family = chosen.shape.family;
    out.roughness = clamp_rough(chosen.shape.family, chosen.shape.roughness);
    out.value = v;
    if (keep_lobe || keep_two) {
        // The lobes keep their shares of the body; a share above 1 lowers the body's tint so
        // that each lobe's stays within libbsdf's clamp at 1.
        const double ratio = chosen.shape.lobe_ratio, ratio2 = keep_two ? chosen.shape.lobe2_ratio : 0.0;
        if (std::max(ratio, ratio2) * v > 1) v = out.value = 1 / std::max(ratio, ratio2);
        out.lobe_family = kLobeFamily;
        out.lobe_weight = ratio * v;
        out.lobe_roughness = chosen.shape.lobe_roughness;
        if (keep_two) {
            out.lobe2_weight = ratio2 * v;
            out.lobe2_roughness = chosen.shape.lobe2_roughness;
        }
    }
    out.from = "physical fit";
    if (report) {
        *report = {as_base(a.shape, value), as_base(b.shape, value), a.chi2, b.chi2, h[0], h[1], gain, o.min_lobe_gain, keep_lobe, o.folds};
        if (tried.size() > 2) {
            report->two_lobes_tried = true;
            report->with_two_lobes = as_base(c.shape, value);
            report->chi2_with_two_lobes = c.chi2;
            report->heldout_chi2_with_two_lobes = h[2];
            report->two_lobes_heldout_gain = gain2;
            report->two_lobes_kept = keep_two;
        }
    }
    return out;
}

} // namespace fitmat::diagnose
