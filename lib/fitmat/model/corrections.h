// What a diagnosis found about a scan's sensor and geometry, in the terms of the
// forward model. `fitmat fit` applies them to the simulation that computes the measured
// factors, so that the factors describe the sample rather than this sensor's threshold and
// ceiling or this holder's offset and tilt; a material simulated under a new experiment
// never carries them.
#pragma once

#include <fitmat/engine/engine.h>

#include <nlohmann/json.hpp>

#include <string>
#include <vector>

namespace fitmat {

struct Corrections {
    // Sensor (fm/sensor.h): a detection threshold with its noise and the survivors' bias,
    // and a ceiling, in digits. Defaults: none of them.
    double threshold_digits = -1e30, noise_digits = 0, speckle_shift_digits = 0;
    double ceiling_digits = 1e30;
    // Geometry (layout.h): the turntable's zero offset and the holder's tilt about the
    // sample's +u axis (right-hand rule), deg; the beam's divergence, mrad (< 0: the datasheet's).
    double offset_deg = 0, tilt_deg = 0, divergence_mrad = -1;
    // A beam measured wider than the datasheet (diagnose/knife_edge.h), mrad: recorded, not
    // applied. Simulated under it, the factors become a deconvolution of the scan's grids,
    // which amplifies its noise (docs/limits.md). < 0: none.
    double measured_divergence_mrad = -1;
    std::vector<std::string> effects;   // the findings they come from, in order

    bool any() const { return !effects.empty(); }
    bool has_threshold() const { return threshold_digits > -1e29; }
    // The simulation options with the geometry corrected.
    SimOptions apply(SimOptions s) const;
    // The parameter set with the sensor corrected: only what is set replaces its fields.
    ParamSet apply(ParamSet p) const;
    nlohmann::json json() const;
};

} // namespace fitmat
