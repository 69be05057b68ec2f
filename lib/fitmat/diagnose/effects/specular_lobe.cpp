// specular_lobe: a lobe the one base family lacks. The extension adds
// microfacet_ggx_smith_bsdf (../shared/MDL.md, fm/bsdf/ggx.h) of tint `weight` and
// roughness `roughness` to the base, as df::normalized_mix of the two with weights 1 and
// `weight` would; both are scaled by the cell's albedo.
#include <fitmat/diagnose/model.h>

namespace fitmat::diagnose {

Effect specular_lobe_effect() {
    Effect e;
    e.name = "specular_lobe";
    e.meaning = "a glossy lobe that the one base family lacks (a coat on a diffuse base, a sharp peak on a rough one)";
    e.parameters = {{"weight", "1", 0, 1, "tint of the added GGX lobe (clamped to 1 by libbsdf)"},
                    {"roughness", "1", 0.01, 1, "roughness of the added GGX lobe (MDL's roughness_u = roughness_v)"}};
    e.set = [](Model &m, std::span<const double> x) {
        m.lobe_family = kernel::FM_GGX_SMITH;
        m.lobe_weight = x[0];
        m.lobe_roughness = x[1];
    };
    e.get = [](const Model &m) { return std::vector<double>{m.lobe_weight, m.lobe_roughness}; };
    e.active = [](const Model &m) { return m.lobe_family != kernel::FM_NO_LOBE; };
    e.starts = [](const Evidence &, const Model &) {
        std::vector<std::vector<double>> s;
        for (double w : {0.02, 0.05, 0.1, 0.2, 0.4, 0.8})
            for (double r : {0.05, 0.1, 0.2, 0.4}) s.push_back({w, r});
        return s;
    };
    return e;
}

} // namespace fitmat::diagnose
