#include <fitmat/model/corrections.h>

#include <glm/gtc/matrix_transform.hpp>

namespace fitmat {

SimOptions Corrections::apply(SimOptions s) const {
    s.angle_offset_deg = offset_deg;
    // holder_tilt: about the sample's own +u axis, right-hand rule, in M before the pose.
    s.sample_correction = glm::rotate(glm::dmat4(1), glm::radians(tilt_deg), glm::dvec3(1, 0, 0));
    s.divergence_mrad = divergence_mrad;
    return s;
}

ParamSet Corrections::apply(ParamSet p) const {
    if (has_threshold()) {
        p.threshold_digits = float(threshold_digits);
        p.threshold_sigma_digits = float(noise_digits);
    }
    if (ceiling_digits < 1e29) p.ceiling_digits = float(ceiling_digits);
    if (speckle_shift_digits != 0) p.speckle_shift_digits = float(speckle_shift_digits);
    return p;
}

nlohmann::json Corrections::json() const {
    nlohmann::json j = {{"effects", effects}};
    if (has_threshold()) {
        j["threshold_digits"] = threshold_digits;
        j["noise_digits"] = noise_digits;
        j["speckle_shift_digits"] = speckle_shift_digits;
    }
    if (ceiling_digits < 1e29) j["ceiling_digits"] = ceiling_digits;
    if (offset_deg != 0) j["offset_deg"] = offset_deg;
    if (tilt_deg != 0) j["tilt_deg"] = tilt_deg;
    if (divergence_mrad >= 0) j["divergence_mrad"] = divergence_mrad;
    if (measured_divergence_mrad >= 0) {
        j["measured_divergence_mrad"] = measured_divergence_mrad;
        j["not_applied"] = {{"beam_divergence",
                             "the factors are not simulated under the measured beam: a per-cell factor table fitted under it "
                             "is a deconvolution of the scan's grids, which amplifies their noise, and predicted a second scan "
                             "worse; simulate with the measured beam where the same sensor scans again"}};
    }
    return j;
}

} // namespace fitmat
