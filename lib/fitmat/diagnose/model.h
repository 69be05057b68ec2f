// The diagnosis's constrained physical model: one base BSDF family with shared
// roughness, a per-cell albedo (one scalar per grid position, not per degree), the
// datasheet's sensor and the nominal poses; and the candidate extensions that change it.
// Each extension is one file in effects/: its parameters with units and ranges, and how
// it changes the forward model.
#pragma once

#include <fitmat/diagnose/findings.h>
#include <fitmat/engine/engine.h>
#include <fitmat/model/corrections.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdint>
#include <span>
#include <string>
#include <utility>
#include <vector>

namespace fitmat::diagnose {

struct Model {
    std::uint32_t family = kernel::FM_DIFFUSE_FUJII;
    double roughness = 0.3;
    // Sensor. Baseline: the datasheet's law and max_digits, no threshold.
    double threshold_digits = -1e30;   // returns below are lost; very negative = none
    double noise_digits = 0;           // 1 sigma of the threshold's noise and speckle, digits
    double speckle_shift_digits = 0;   // survivors' bias of a noisy threshold (fm/sensor.h), from the data
    double ceiling_digits = 4095;      // readings clip here (datasheet_model: the sensor's max_digits)
    double datasheet_ceiling_digits = 4095;   // the sensor's max_digits, where no ceiling is named
    // Geometry. Baseline: the nominal poses and the datasheet's divergence.
    double offset_deg = 0;             // turned about the turntable axis
    double tilt_deg = 0;               // sample tilted about its +u axis
    double divergence_mrad = -1;       // < 0: the datasheet's
    // An added microfacet lobe.
    std::uint32_t lobe_family = kernel::FM_NO_LOBE;
    double lobe_weight = 0, lobe_roughness = 0.2;
    // A second lobe of lobe_family beside the first (weight 0: none).
    double lobe2_weight = 0, lobe2_roughness = 0.02;

    // The engine's parameter set with base value `value` (per-cell albedo / value goes into
    // the factor table).
    ParamSet params(float value) const;
    // The geometry of the simulation this model needs.
    SimOptions simulation(SimOptions base) const;
    // Its sensor and geometry as the forward model's corrections (all of them, found or not).
    Corrections corrections() const;
    // The inverse: what `c` sets (a threshold, a ceiling, the geometry) replaces its own.
    void apply(const Corrections &c);
    bool has_threshold() const { return threshold_digits > -1e29; }
    // The same model without its detection threshold (a linear receiver below the ceiling).
    Model without_threshold() const {
        Model m = *this;
        m.threshold_digits = -1e30;
        return m;
    }
    bool same_geometry(const Model &o) const {
        return offset_deg == o.offset_deg && tilt_deg == o.tilt_deg && divergence_mrad == o.divergence_mrad;
    }
};

// What the data says before any fit, for starting points: never the generator's
// settings, only the reference grids.
struct Evidence {
    double min_digits = 0, max_digits = 0;   // of the cells' mean readings within the step limit
    double max_return_digits = 0;            // the highest single reading within the step limit
    int max_return_count = 0;                // the returns reading that digit (within half a digit)
    double below_top_count = 0;              // mean returns per reading on the five readings below it
    double datasheet_max_digits = 4095;
    // The receiver's lowest reading (0, or half a reading where 0 is no power, as under the
    // linear law), in engine digits: a threshold there loses no return.
    double lowest_reading_digits = 0;
    // The engine's digits per unit of ln P (Sensor::engine_log_base; ln 1.00422 for the
    // paper's law): ranges and starts that are relative in power are given in ln P and
    // divided by it, so that they hold for any law and bit depth.
    double ln_base = 0.00421;
    // One digit of the paper's law (eq. 1: ln 1.00422 in ln P) in the engine's digits.
    double paper_digit() const { return std::log(1.00422) / ln_base; }
    double half_reading = 0.5;               // half a reading at the top one, in engine digits
    double datasheet_divergence_mrad = 1;
    double cell_m = 0.005;                   // grid spacing
};

struct Parameter {
    std::string name, unit;
    double lo, hi;                           // search range
    std::string meaning;
};

struct Effect {
    std::string name, meaning;
    std::vector<Parameter> parameters;
    bool geometric = false;                  // changes the rays (needs its own layout per value)
    void (*set)(Model &, std::span<const double>) = nullptr;
    std::vector<double> (*get)(const Model &) = nullptr;
    // A coarse grid of starting values, from the data and the current model; null for the
    // beam, which is measured on the plate's edges and never fitted to the grids.
    std::vector<std::vector<double>> (*starts)(const Evidence &, const Model &) = nullptr;
    // Whether the model already carries it.
    bool (*active)(const Model &) = nullptr;
    // What `fitmat fit` corrects for once it is found (the scan's sensor or geometry);
    // null for what belongs to the sample (a lobe), which the measured factors keep.
    void (*correct)(const Model &, Corrections &) = nullptr;
    // The part of a parameter's range that the data leaves (null: all of it), for what the
    // data rules out outright rather than merely disfavours.
    std::pair<double, double> (*range)(const Evidence &, const Parameter &) = nullptr;
};

class Problem;

// A candidate found in the returns, after the grid model's selection, where no expected grid
// of a per-cell albedo can show it. `find` tests the final model's residuals and gives the
// finding (none when there is none).
struct ReturnsEffect {
    std::string name, meaning;
    std::vector<Parameter> parameters;
    std::optional<Finding> (*find)(Problem &, const Model &, const std::vector<float> &albedo, int folds) = nullptr;
};

// The candidate extensions of the grid model, one file each in effects/, and the candidates
// found in the returns: a new one is its file and one line in effects() or returns_effects().
const std::vector<Effect> &effects();
const std::vector<ReturnsEffect> &returns_effects();
// Throws a bad-input Error naming every candidate when `name` is neither.
const Effect &find_effect(const std::string &name);
// Null when `name` is not a returns effect.
const ReturnsEffect *find_returns_effect(const std::string &name);
// Every candidate with its meaning and parameters (name, unit), as fm_diagnose_effects
// lists them.
nlohmann::json effects_json();

Effect detection_threshold_effect();
Effect saturation_effect();
Effect angle_offset_effect();
Effect holder_tilt_effect();
Effect specular_lobe_effect();
Effect beam_divergence_effect();
ReturnsEffect subcell_feature_effect();

} // namespace fitmat::diagnose
