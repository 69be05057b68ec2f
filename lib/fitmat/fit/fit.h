// `fitmat fit`: the paper's pipeline end to end (sections 4.2-4.3). Grid search and
// NLopt choose the base parameters, measured factors make the base reproduce the scan,
// and the material is scored in the paper's terms after encoding.
#pragma once

#include <fitmat/diagnose/physical_base.h>
#include <fitmat/diagnose/relative_scale.h>
#include <fitmat/engine/engine.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/material.h>
#include <fitmat/model/corrections.h>
#include <fitmat/fit/factors.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/fit/optimize.h>
#include <fitmat/scan/dataset.h>

#include <functional>
#include <optional>
#include <nlohmann/json.hpp>
#include <string>

namespace fitmat {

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
    std::optional<diagnose::PhysicalFitReport> physical_report;   // how the physical base was chosen, for fit.json

    // Range samples on: the factors must reproduce a noisy reader's grids.
    static SimOptions default_simulation() {
        SimOptions s;
        s.range_samples = 8;
        return s;
    }
};

// What a fit found and how it chose, record by record; report/fit_json.h writes it as
// fit.json (docs/schemas/fit.schema.json).
struct OptimizerRecord {
    std::string algorithm;          // "grid" or the NLopt algorithm
    std::uint32_t family = 0;
    double value = 0, roughness = 0, reward = 0;   // reward 1/W (the paper's 1 / mean RMSE)
    long evaluations = 0;
    double seconds = 0;
};
struct FinalistRecord {
    std::uint32_t family = 0;
    double value = 0, roughness = 0;
    std::string from;               // the search that proposed it
    double material_reward = 0;     // 1/W, of the material it makes
};
struct HeldOutScore {
    int folds = 0;
    double mre = 0, rmse_w = 0;
};
// A base's material: in-sample, its base alone, its clipping, and unsmoothed held out.
struct BaseScore {
    Material base;
    GridMetrics in_sample, base_only;
    double clipped_share = 0;
    std::optional<HeldOutScore> held_out;
};
// The physical base against the paper's single one (both set where a physical model was
// fitted), and the choice.
struct BaseComparison {
    std::optional<BaseScore> physical, single;
    std::optional<diagnose::PhysicalFitReport> physical_fitted;
    std::optional<double> heldout_gain_of_physical;   // 1 - physical / single held-out MRE
    bool physical_chosen = false;
    std::string why;
};
struct SmoothingScore {
    double smoothing_deg = 0, mre = 0, rmse_w = 0;
};
struct HeldOutBySmoothing {
    int folds = 0;
    std::vector<SmoothingScore> by_smoothing;   // the first unsmoothed
    double best_smoothing_deg = 0, best_rmse_w = 0;
};
// The chosen base's factors stored under one encoding, and that encoding's own fit.
struct EncodingScore {
    Encoding encoding = Encoding::floating;
    double clipped_share = 0, max_quantization = 0;
    GridMetrics in_sample;
    struct OwnFit {
        Material base;
        GridMetrics in_sample;
        double gain_over_u8 = 0;   // 1 - RMSE / u8's own fit's RMSE
    };
    std::optional<OwnFit> own_fit;
};
struct Reproduction {
    bool reproduces = false;   // in-sample MRE within kReproduceMre
    double mre = 0;
    std::string why;           // when it does not
    double clipped_share = 0;
};
struct FitSummary {
    std::string chosen_by;                     // the search that found the base, or "physical fit"
    BaseComparison bases;
    std::vector<OptimizerRecord> optimizers;   // the grid search, then one per family
    std::vector<FinalistRecord> finalists;
    GridMetrics base_only, in_sample, in_sample_uncorrected;   // uncorrected: under the experiment as recorded
    Reproduction reproduction;
    std::vector<std::string> warnings;
    std::vector<EncodingScore> encodings;      // u8, u16, float
    double measured_texels = 0;                // share of texels measured rather than extended
    double smoothing_deg = 0;
    bool reflectance_absolute = false;         // the scan's radiometric constant was calibrated
    diagnose::RelativeScale radiometric;         // the K the reflectances are relative to (fit_scan.h)
    Corrections corrections;
    std::optional<HeldOutBySmoothing> held_out;
};

struct FitResult {
    Material material;
    FitSummary summary;      // fit.json: report/fit_json.h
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

// The physical base against the paper's single one, each one's material scored in-sample
// (with its clipping). The bases rank by their material's standing: within the paper's 2 %
// in-sample MRE with no texel clipped, within 2 % with some clipped, above 2 % with none
// clipped, above 2 % and clipped, no finite error at all. Between two of the same standing: the physical base where
// both reproduce cleanly, the smaller clipped share where both reproduce with clipping,
// otherwise the lower in-sample error. `why` gets the rule that decided, in words.
bool physical_preferred(const BaseScore &physical, const BaseScore &single, std::string &why);

// Smoothing widths (deg) the held-out search tries.
inline const std::vector<double> kSmoothingCandidates = {0.0, 0.5, 1.0, 2.0, 4.0};

} // namespace fitmat
