// The radiometric constant an uncalibrated scan's reflectances are relative to. Without a
// calibrated K (P = K f cos(theta) / R^2, W m^2 sr), a scan's powers fix only K f; fitmat
// assumes the default K. A scan brighter than any material reaches at that K within
// libbsdf's bound of 1 on each tint (../shared/MDL.md) would have its shape clamped: the
// physical base (physical_base.h) is then fitted at K raised fourfold at a time while a tint
// stays at the bound, and the K whose base predicts held-out steps best is kept where it gains
// kMinScaleGain over the default's; failing that, the first K with no tint at the bound, where
// it predicts held-out steps as well (within kMinScaleGain).
#pragma once

#include <fitmat/diagnose/physical_base.h>
#include <fitmat/diagnose/problem.h>
#include <fitmat/scan/dataset.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace fitmat::diagnose {

struct RelativeScale {
    double constant = 0;        // the K used, W m^2 sr
    bool calibrated = false;    // the scan's own: never changed
    double scale = 1;           // over the scan's recorded (default) K
    struct Try {
        double scale = 1;
        double heldout_chi2 = 0;   // the physical base's k-fold held-out power chi^2
        bool at_bound = false;     // a tint of the base or of one of its rivals (fewer or more lobes) at 1
        bool corrected = false;    // fitted under a diagnosis's corrections (rescale_corrected)
    };
    std::vector<Try> tried;     // empty for a calibrated scan
    std::string why;
    double seconds = 0;         // the fits it took
};

// A scan ready to diagnose and fit: the Problem on it at the K its reflectances are relative
// to. `dataset` is the recorded scan's copy with that K where it differs (null: the recorded
// one), which `problem` reads: keep both alive together.
struct ScaledScan {
    std::unique_ptr<Dataset> dataset;
    std::unique_ptr<Problem> problem;
    RelativeScale scale;
    // The physical base fitted at the chosen K while choosing it, under the corrections the
    // choice was made under (scale_scan: none; rescale_corrected: its own) and `options`;
    // empty for a calibrated scan.
    struct Fitted {
        PhysicalBase base;
        PhysicalFitReport report;
        PhysicalOptions options;
    };
    std::optional<Fitted> fitted;
};

// Held-out power chi^2 share a larger K must gain to be kept: the physical base's lobe rule
// (PhysicalOptions::min_lobe_gain).
inline constexpr double kMinScaleGain = 0.02;
// The largest K tried, over the default.
inline constexpr double kMaxRelativeScale = 256;

// The physical base's fits use `physical`: a fit's own options, so that the base fitted at the
// chosen K (ScaledScan::fitted) is the fit's.
ScaledScan scale_scan(const Dataset &dataset, int grid, Engine &engine, const SimOptions &simulation,
                      const std::function<void(const std::string &, double)> &progress = {}, const PhysicalOptions &physical = {});

// The choice again after a diagnosis, under its sensor and geometry corrections: an
// uncorrected offset or tilt can dominate the misfit at the nominal geometry, so that a larger
// K gained too little there. The physical base is fitted under `corrections` at `from`'s K;
// while it holds a tint at 1, K is raised fourfold again, the K kept where its held-out power
// chi^2 is kMinScaleGain below that at `from`'s. The result's scale lists `from`'s tries and
// these (corrected); its dataset and problem are null where K stays as it was. Nothing is tried
// for a calibrated scan or without corrections.
ScaledScan rescale_corrected(const Dataset &dataset, int grid, Engine &engine, const SimOptions &simulation, const Corrections &corrections,
                             const ScaledScan &from, const std::function<void(const std::string &, double)> &progress = {},
                             const PhysicalOptions &physical = {});

// The scan the Problem of `s` reads.
inline const Dataset &scan_of(const ScaledScan &s, const Dataset &recorded) { return s.dataset ? *s.dataset : recorded; }

} // namespace fitmat::diagnose
