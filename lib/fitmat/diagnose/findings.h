// What a diagnosis names, record by record: a finding with its parameters, uncertainties
// and held-out gain, and the evidence behind it (a free angular shape's test, the plate's
// edges, the returns near a sub-cell feature). report/diagnosis_json.h writes them.
#pragma once

#include <fitmat/diagnose/knife_edge.h>

#include <optional>
#include <string>
#include <vector>

namespace fitmat::diagnose {

// A parameter's name and value, in the effect's order.
struct NamedValue {
    std::string name;
    double value = 0;
};
using NamedValues = std::vector<NamedValue>;

// A sensor or geometric candidate against a free angular shape of the sample
// (Problem::free_shape_heldout): held-out RMS before and after, its gain and paired z.
struct FreeShapeTest {
    double heldout_rmse_before = 0, heldout_rmse_after = 0, gain = 0, z = 0, min_gain = 0;
    bool passes = false;
    double seconds = 0;
};

// An offset or a tilt searched under the free shape (nested k-fold over steps).
struct ShapeSearch {
    std::string parameter;                // the effect's main parameter
    double value = 0, uncertainty = 0;    // all folds' best (training steps summed), 1 sigma
    std::vector<double> fold_values;      // per fold, the value its own training steps choose
    double rms_before = 0, rms_after = 0, gain = 0, z = 0;
    // The same gain in the likelihood's weights (Score::chi2: a range term counts as one
    // independent value, as in the paired z), which the selection and the z are made in.
    double gain_likelihood = 0;
    // The held-out range terms' chi^2 (Score::chi2_range) at the null value and at the folds'
    // values: the returns' ranges see the plate's pose directly.
    double range_chi2_before = 0, range_chi2_after = 0;
    int points = 0;
    double seconds = 0;
};

// The free shape's part in a candidate's test: a test after the fit, or the search that set
// its value; `passes` whether it let the candidate through.
struct FreeShape {
    std::optional<FreeShapeTest> test;
    std::optional<ShapeSearch> search;
    bool passes = false;
};

// A structure smaller than a grid cell, found in the returns (effects/subcell_feature.cpp).
struct Subcell {
    bool found = false;
    double u_m = 0, v_m = 0, width_m = 0, contrast = 0;             // the feature (synth's names)
    double u_sigma = 0, v_sigma = 0, width_sigma = 0, contrast_sigma = 0;
    double log10_p = 0;               // Bonferroni-adjusted, over the boxes tried
    int steps_seen = 0;               // steps with an outlier return on it
    long outliers = 0, returns = 0;
    double sigma = 0;                 // robust spread of ln(P / S) over all returns
    int resolving_grid = 0;           // the grid N whose spacing is half its width
    double raster_spacing_m = 0;      // beams' spacing on the sample at the scan's range
    double heldout_rmse_before = 0, heldout_rmse_after = 0, gain = 0;   // robust sigmas, near it
};

struct Finding {
    std::string effect, meaning;
    NamedValues parameters, uncertainty;      // uncertainty: 1 sigma, per parameter
    double heldout_rmse_before = 0, heldout_rmse_after = 0, gain = 0;
    std::optional<double> delta_bic;          // the quasi-BIC's change, where the grids chose it
    std::string bsdf;                         // a lobe's family
    // A sensor finding in the dataset's own readings, where its law is not the engine's.
    NamedValues readings;
    std::optional<FreeShape> free_shape;
    std::string same_rotation_as;             // an offset that is a tilt on this sweep, and the converse
    // A beam measured on the plate's edges, with the grids' held-out RMS before and after.
    std::optional<KnifeEdge> edge;
    double grid_heldout_rmse_before = 0, grid_heldout_rmse_after = 0;
    // A ceiling measured on the readings' plateau: the returns on the top reading and the
    // mean per reading on the five readings below it.
    std::optional<std::pair<int, double>> plateau;
    // A sub-cell feature, and the grid that resolves it, in words.
    std::optional<Subcell> subcell;
    std::string resolution;
};

} // namespace fitmat::diagnose
