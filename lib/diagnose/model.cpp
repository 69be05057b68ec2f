#include <fitmat/diagnose/model.h>
#include <fitmat/core/named.h>
#include <fitmat/core/error.h>

#include <glm/gtc/matrix_transform.hpp>

namespace fitmat::diagnose {

ParamSet Model::params(float value) const {
    ParamSet p{};
    p.family = family;
    p.value = value;
    p.roughness = float(roughness);
    p.lobe_family = lobe_family;
    p.lobe_weight = float(lobe_weight);
    p.lobe_roughness = float(lobe_roughness);
    p.threshold_digits = float(threshold_digits);
    p.threshold_sigma_digits = threshold_digits > -1e29 ? float(noise_digits) : 0.0f;
    p.ceiling_digits = float(ceiling_digits);
    p.speckle_shift_digits = float(speckle_shift_digits);
    p.albedo_scale = 1;
    return p;
}

SimOptions Model::simulation(SimOptions s) const {
    s.angle_offset_deg = offset_deg;
    // holder_tilt: about the sample's own +u axis, right-hand rule, in M before the pose.
    s.sample_correction = glm::rotate(glm::dmat4(1), glm::radians(tilt_deg), glm::dvec3(1, 0, 0));
    s.divergence_mrad = divergence_mrad;
    return s;
}

const std::vector<Effect> &effects() {
    static const std::vector<Effect> all = {detection_threshold_effect(), saturation_effect(), angle_offset_effect(),
                                            holder_tilt_effect(), specular_lobe_effect()};
    return all;
}

const Effect &find_effect(const std::string &name) {
    return find_named(effects(), name, "effect");
}

} // namespace fitmat::diagnose
