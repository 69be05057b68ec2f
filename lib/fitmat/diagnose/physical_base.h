// The sample's physical model as a material's base (../shared/MDL.md, "A base of more than
// one lobe"): a body of one family with its roughness, optionally a GGX lobe beside it,
// or a diffuse body with two GGX lobes (a broad sheen and a sharp spike), fitted to the scan's
// grids with the per-cell albedo profiled out (Problem), each lobe kept only where it
// predicts held-out steps better. The measured factors then hold only the
// residual of this model, close to 1.
#pragma once

#include <fitmat/diagnose/problem.h>
#include <fitmat/model/material.h>

namespace fitmat::diagnose {

struct PhysicalOptions {
    bool classic_diffuse = false;   // the diffuse body's generation (MDL.md)
    int folds = 5;                  // k-fold over steps for the lobe's held-out test
    // Held-out power chi^2 share a lobe must gain to be kept. A lobe has two parameters
    // more than the body alone; on a scan of a shape the body family holds, its held-out
    // gain is the noise it fits, well under 1 % on the synth library (docs/method.md).
    double min_lobe_gain = 0.02;
    int budget = 60;                // Nelder-Mead evaluations per refinement
    bool operator==(const PhysicalOptions &) const = default;
};

// How fit_physical_base chose (fit.json's bases.physical.fitted).
struct PhysicalFitReport {
    PhysicalBase without_lobe, with_lobe;   // the best of each kind, at the flat field's tint
    double chi2_without_lobe = 0, chi2_with_lobe = 0;                   // in-sample power chi^2
    double heldout_chi2_without_lobe = 0, heldout_chi2_with_lobe = 0;   // k-fold over steps
    double lobe_heldout_gain = 0, min_lobe_gain = 0;
    bool lobe_kept = false;
    int folds = 0;
    // A diffuse body with two GGX lobes (a sheen and a spike), kept where its held-out chi^2
    // is min_lobe_gain below the better of the two above.
    bool two_lobes_tried = false;
    PhysicalBase with_two_lobes;
    double chi2_with_two_lobes = 0, heldout_chi2_with_two_lobes = 0, two_lobes_heldout_gain = 0;
    bool two_lobes_kept = false;
};

// `sensor` carries the sensor and geometry the fit simulates under (its corrections);
// family, roughness and lobe are what this fits. `report` (optional) gets the candidates'
// scores and the choice.
PhysicalBase fit_physical_base(Problem &problem, const Model &sensor, const PhysicalOptions &options,
                               PhysicalFitReport *report = nullptr);

} // namespace fitmat::diagnose
