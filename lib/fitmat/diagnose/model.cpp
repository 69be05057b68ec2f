#include <fitmat/diagnose/model.h>
#include <fitmat/core/error.h>


namespace fitmat::diagnose {

Corrections Model::corrections() const {
    Corrections c;
    c.threshold_digits = threshold_digits;
    c.noise_digits = noise_digits;
    c.speckle_shift_digits = speckle_shift_digits;
    c.ceiling_digits = ceiling_digits;
    c.offset_deg = offset_deg;
    c.tilt_deg = tilt_deg;
    c.divergence_mrad = divergence_mrad;
    return c;
}

void Model::apply(const Corrections &c) {
    if (c.has_threshold()) {
        threshold_digits = c.threshold_digits;
        noise_digits = c.noise_digits;
        speckle_shift_digits = c.speckle_shift_digits;
    }
    if (c.ceiling_digits < 1e29) ceiling_digits = c.ceiling_digits;
    offset_deg = c.offset_deg;
    tilt_deg = c.tilt_deg;
    divergence_mrad = c.divergence_mrad;
}

ParamSet Model::params(float value) const {
    ParamSet p{};
    p.family = family;
    p.value = value;
    p.roughness = float(roughness);
    p.lobe_family = lobe_family;
    p.lobe_weight = float(lobe_weight);
    p.lobe_roughness = float(lobe_roughness);
    p.lobe2_weight = float(lobe2_weight);
    p.lobe2_roughness = float(lobe2_roughness);
    p.albedo_scale = 1;
    p.threshold_digits = -1e30f;
    p.threshold_sigma_digits = 0;
    p.speckle_shift_digits = 0;
    return corrections().apply(p);
}

SimOptions Model::simulation(SimOptions s) const { return corrections().apply(s); }

const std::vector<Effect> &effects() {
    static const std::vector<Effect> all = {detection_threshold_effect(), saturation_effect(), angle_offset_effect(),
                                            holder_tilt_effect(), specular_lobe_effect(), beam_divergence_effect()};
    return all;
}

const std::vector<ReturnsEffect> &returns_effects() {
    static const std::vector<ReturnsEffect> all = {subcell_feature_effect()};
    return all;
}

const Effect &find_effect(const std::string &name) {
    for (const auto &e : effects())
        if (e.name == name) return e;
    std::string known;
    for (const auto &e : effects()) known += (known.empty() ? "" : ", ") + e.name;
    for (const auto &e : returns_effects()) known += ", " + e.name;
    throw Error(ErrorKind::bad_input, "unknown effect '" + name + "' (known: " + known + ")");
}

const ReturnsEffect *find_returns_effect(const std::string &name) {
    for (const auto &e : returns_effects())
        if (e.name == name) return &e;
    return nullptr;
}

nlohmann::json effects_json() {
    nlohmann::json list = nlohmann::json::array();
    auto add = [&](const std::string &name, const std::string &meaning, const std::vector<Parameter> &parameters) {
        nlohmann::json ps = nlohmann::json::array();
        for (const auto &p : parameters) ps.push_back({{"name", p.name}, {"unit", p.unit}});
        list.push_back({{"name", name}, {"meaning", meaning}, {"parameters", ps}});
    };
    for (const auto &e : effects()) add(e.name, e.meaning, e.parameters);
    for (const auto &e : returns_effects()) add(e.name, e.meaning, e.parameters);
    return list;
}

} // namespace fitmat::diagnose
