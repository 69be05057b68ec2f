// `fitmat fit`: the paper's pipeline end to end (sections 4.2-4.3). Grid search and
// NLopt choose the base parameters, measured factors make the base reproduce the scan,
// and the material is scored in the paper's terms after encoding.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/model/material.h>
#include <fitmat/fit/corrections.h>
#include <fitmat/fit/factors.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/fit/optimize.h>
#include <fitmat/scan/dataset.h>

#include <functional>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>

namespace fitmat {

// A base with the sample's physical shape (diagnose/physical_base.h): the body's family,
// tint and roughness, and a glossy lobe beside it (lobe_family FM_NO_LOBE: none).
struct PhysicalBase {
    std::uint32_t family = kernel::FM_DIFFUSE_FUJII;
    double value = 1, roughness = 0;
    std::uint32_t lobe_family = kernel::FM_NO_LOBE;
    double lobe_weight = 0, lobe_roughness = 0;
    std::string from;
};

enum class BaseMode {
    physical,   // the sample's physical model with per-cell albedo; the factors hold the residual
    single,     // the paper's: one family's (value, roughness) by grid search and NLopt
};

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
    // The base: with `physical` set and mode physical, the physical model is the base, and
    // the paper's single-family search runs beside it for comparison (fit.json "bases").
    BaseMode base = BaseMode::physical;
    std::optional<PhysicalBase> physical;
    nlohmann::json physical_report;         // how the physical base was chosen, for fit.json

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

// Throws a bad-input Error naming `where` when the grid's cells are finer than the beams'
// spacing on the sample at step 0 (beam_spacing_m): then cells hold no return at all and
// eq. 3's windows share beams with their neighbours, which no factor table can undo.
void check_grid_against_beams(const Experiment &experiment, int grid, const std::filesystem::path &where);

// Simulated grids of a material under an experiment, as GridSet-compatible power.
// Corrections: those of the scan the layout describes (a fit's own), none for a new one.
SimGrids simulate_material(Engine &engine, const Layout &layout, const Material &material, const Corrections &corrections = {});

// The share of in-sample mean relative error above which a material does not reproduce
// its scan: the paper's 2 % (section 4.3).
inline constexpr double kReproduceMre = 0.02;

// Smoothing widths (deg) the held-out search tries.
inline const std::vector<double> kSmoothingCandidates = {0.0, 0.5, 1.0, 2.0, 4.0};

} // namespace fitmat
