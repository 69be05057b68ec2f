// The sub-cell feature test (effects/subcell_feature.cpp): structure smaller
// than a grid cell, which a per-cell albedo averages away, found in the returns.
#pragma once

#include <fitmat/diagnose/problem.h>

#include <vector>

namespace fitmat::diagnose {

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

// Tests the returns against the model's expected grids (with its albedo), k-fold over
// steps for the held-out gain.
Subcell find_subcell_feature(Problem &problem, const Model &model, const std::vector<float> &albedo, int folds);

} // namespace fitmat::diagnose
