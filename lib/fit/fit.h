// `fitmat fit`: the paper's pipeline end to end (sections 4.2-4.3). Grid search and
// NLopt choose the base parameters, measured factors make the base reproduce the scan,
// and the material is scored in the paper's terms after encoding.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/export/mdl_writer.h>
#include <fitmat/fit/corrections.h>
#include <fitmat/fit/factors.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/fit/optimize.h>
#include <fitmat/scan/dataset.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <string>

namespace fitmat {

struct FitOptions {
    int grid = 16;
    Encoding encoding = Encoding::floating;   // factors above 1 are allowed (MDL.md); fit.json reports u8 and u16 too
    std::string optimizer = "neldermead";
    std::string glossy = "simple_glossy";   // the glossy base family
    bool classic_diffuse = false;           // fit for MDL SDKs up to 2024.0
    int values = 64, roughnesses = 64;      // grid search resolution per family
    int starts = 3;                         // optimizer multi-start per family
    double optimizer_share = 0.05;          // optimizer budget as a share of the grid search's evaluations
    int folds = 5;                          // k-fold over steps for the held-out error (0: skip)
    bool compare_encodings = true;          // also fit for the other two encodings, to report their gain
    double smoothing_deg = 0;               // Gaussian smoothing of the factor curves, deg; < 0: the held-out best
    SimOptions simulation = default_simulation();
    // The scan's sensor and geometry as a diagnosis found them (`fitmat fit` without
    // --no-correct): the factors are computed under them and the material records them.
    Corrections corrections;

    // Range samples on: the factors must reproduce a noisy reader's grids.
    static SimOptions default_simulation() {
        SimOptions s;
        s.range_samples = 8;
        return s;
    }
};

struct FitResult {
    Material material;
    nlohmann::json report;   // fit.json
    GridSet reference;
    GridSearchResult search;
    SimGrids base_grids, material_grids;   // the chosen base alone, and the encoded material
};

// `progress(stage, share)` is called as the work goes on.
FitResult fit_dataset(const Dataset &dataset, const FitOptions &options, Engine &engine,
                      const std::function<void(const std::string &, double)> &progress = {});

// Simulated grids of a material under an experiment, as GridSet-compatible power.
// Corrections: those of the scan the layout describes (a fit's own), none for a new one.
SimGrids simulate_material(Engine &engine, const Layout &layout, const Material &material, const Corrections &corrections = {});

// Smoothing widths (deg) the held-out search tries.
inline const std::vector<double> kSmoothingCandidates = {0.0, 0.5, 1.0, 2.0, 4.0};

} // namespace fitmat
