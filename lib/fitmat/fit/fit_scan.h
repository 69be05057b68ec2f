// `fitmat fit` whole, as the CLI, the C API and batch/ run it: a diagnosis first, whose
// sensor and geometry findings correct the fit; with the physical base the sample's
// physical model (diagnose/physical_base.h) fitted under those corrections; then the fit
// (fit.h).
#pragma once

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/engine/engine.h>
#include <fitmat/fit/fit.h>
#include <fitmat/scan/dataset.h>

#include <functional>
#include <string>

namespace fitmat {

struct FittedScan {
    diagnose::ForFit diagnosis;   // empty problem when not diagnosed
    FitResult fit;
};

// With `diagnose` the diagnosis runs at the fit's grid, and with `correct` its findings
// (diagnose::corrections) replace options.corrections. Throws a bad-input Error before
// any work when the grid is finer than the beams (check_grid_against_beams).
FittedScan fit_scan(const Dataset &dataset, FitOptions options, bool diagnose, bool correct, Engine &engine,
                    const std::function<void(const std::string &, double)> &progress = {});

} // namespace fitmat
