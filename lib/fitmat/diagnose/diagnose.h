// `fitmat diagnose`: what the simulation gets wrong, named. A constrained
// physical model (model.h) is fitted to the scan; greedy forward selection then adds the
// candidate extension (effects/) whose held-out gain is largest and significant, until
// none is. Each finding carries its parameters, their uncertainty and the measured gain.
#pragma once

#include <fitmat/diagnose/findings.h>
#include <fitmat/diagnose/problem.h>
#include <fitmat/diagnose/relative_scale.h>
#include <fitmat/diagnose/unexplained.h>
#include <fitmat/engine/engine.h>
#include <fitmat/model/corrections.h>
#include <fitmat/scan/dataset.h>


#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace fitmat::diagnose {

// The stage name of a revised base (family, roughness) that a lobe trial found without a
// lobe: adopted, reported in "base_revisions", never named as a finding or corrected for.
inline constexpr const char *kBaseRevision = "base_revision";

struct Options {
    int grid = 16;
    int folds = 5;                            // k-fold over steps, interleaved (step k in fold k mod folds)
    std::vector<std::string> candidates;      // effects to try; empty: all
    std::vector<std::uint32_t> families;      // base families the baseline tries; empty: all five
    // Significance (docs/method.md): a candidate is kept when it predicts the
    // held-out steps better than the model before it by a paired test (z > min_z: one-sided
    // p < 0.0013, under 1% over the six candidates of a stage), its held-out gain is at
    // least min_gain, and its quasi-BIC falls by more than min_bic_drop ("very strong"
    // evidence on Kass and Raftery's scale), and its held-out gain is at most
    // max_gain_ratio times its in-sample gain. For nested models the held-out gain falls
    // short of the in-sample one (the extra parameters fit some noise); one well above it
    // comes from how the per-cell albedo, profiled on the training steps, generalises: the
    // candidate regularises the albedo rather than describing the data.
    double min_z = 3;
    double min_gain = 0;
    // A sensor or geometric effect must also predict the held-out steps better under a
    // free angular shape of the sample (Problem::free_shape_heldout), by the paired test
    // (z > min_z) and by at least this relative gain in held-out RMS.
    double min_shape_gain = 0;
    // An offset or a tilt searched under the free shape passes where its paired z > min_z
    // and the base family's quasi-BIC at its value falls by more than min_bic_drop or its
    // free-shape gain in the likelihood's weights reaches shape_gain_without_family; or on
    // its free-shape gain alone where that reaches shape_gain_alone. A gain concentrated on
    // the few steps near normal incidence (the fold of a negative offset) has heavy-tailed
    // paired differences, and z stays below 3 at held-out gains of 50 %. shape_gain_alone
    // lies above the largest free-shape gain of any offset or tilt candidate whose interval
    // left out 0 on the null scans of the 37 measured shapes (seed 1). A null offset with
    // z > 3 whose family's quasi-BIC did not fall gained 0.19 % of the likelihood (black
    // paint, seed 32), a true one missed without this rule 1.7 % to 6 % (docs/method.md
    // gives the false-alarm and detection rates at this value).
    double shape_gain_alone = 0.15;
    double shape_gain_without_family = 0.01;
    // And one that passes on the family's quasi-BIC must still gain this share of the
    // likelihood under the free shape: where the family misfits the shape by far more than
    // a pose moves it, the quasi-BIC falls for any small pose that reshuffles the misfit (a
    // MERL green metallic paint under a 3 mrad beam and a 2200-digit ceiling, grid 16: a
    // 0.03 deg offset, z 3.4, the family's quasi-BIC down 1060, 0.09 % of the likelihood).
    // On the seed-1 rate studies (docs/method.md) 6 of the 11 pose candidates with z > 3 on
    // scans that did not hide them gained less; every hidden pose found gained 0.34 % or more.
    double shape_gain_with_family = 0.002;
    double min_bic_drop = 10;
    double max_gain_ratio = 2;
    SimOptions simulation = default_simulation();
    UnexplainedOptions unexplained;          // the covariate tests after selection (unexplained.h)

    static SimOptions default_simulation() {
        SimOptions s;
        s.range_samples = 8;   // the expected grids of a noisy reader, as the fit's
        return s;
    }
};

// One stage of the selection: the model after it, and its scores.
struct Stage {
    std::string effect;                       // empty for the baseline
    Model model;
    std::vector<float> albedo;
    Score in_sample;
    double heldout_rms = 0, heldout_rel_rmse = 0;
    std::vector<double> fold_rms;
    std::vector<float> heldout_terms;
    std::vector<std::vector<double>> fold_params;   // per fold, the effect's parameters
    double seconds = 0;
};

// The records of a selection, beside its stages (report/diagnosis_json.h writes them as
// diagnosis.json, docs/schemas/diagnosis.schema.json).
struct FamilyTried {
    std::uint32_t family = 0;
    double roughness = 0, rms = 0;
};
// One candidate of one stage: its fit beside the model before it, and whether it was kept.
struct CandidateRecord {
    int stage = 0;
    std::string effect;
    NamedValues parameters;
    double base_roughness = 0, gain = 0, delta_bic = 0, z = 0, seconds = 0, rmse = 0, rmse_before = 0, in_sample_gain = 0,
           heldout_rmse_after = 0;
    std::vector<double> fold_rmse;
    bool kept = false;
    std::optional<FreeShape> free_shape;
    std::string why_not;   // what ruled it out for the rest of the selection
};
// A revised base (kBaseRevision): family and roughness before and after, and why.
struct Revision {
    int stage = 0;
    Model from, to;
    double heldout_rmse_before = 0, heldout_rmse_after = 0, gain = 0, delta_bic = 0;
    std::optional<double> z;
    bool whole_model = false;   // the revised model is reported whole (a family refitted under new geometry)
    std::string why;
};
struct StageTime {
    std::string stage;
    double seconds = 0;
};

struct Diagnosis {
    std::vector<Stage> stages;                // baseline, then one per finding
    std::string material;
    int grid = 0;
    Options options;
    std::vector<FamilyTried> families_tried;
    std::vector<std::uint32_t> families_kept; // those the baseline could not tell apart
    std::vector<Finding> findings;
    std::vector<Revision> revisions;
    std::optional<KnifeEdge> beam_width;      // where beam_divergence was a candidate
    std::vector<CovariateTest> covariate_tests;
    std::vector<CandidateRecord> candidates;
    double return_spread = 0, step_scale = 0, range_sigma_m = 0;   // the noise model (problem.h)
    std::vector<StageTime> timing;
    long simulations = 0;
    std::string backend;
    double seconds = 0;
    std::optional<double> seconds_with_grids; // with the grids' computation, where diagnose() made them
    RelativeScale radiometric;                // the K the model's reflectances are relative to
};

using Progress = std::function<void(const std::string &stage, double share)>;

Diagnosis diagnose(Problem &problem, const Options &options, const Progress &progress = {});
// A diagnosis of a scan made by scale_scan (relative_scale.h): `scale` into its record, and
// the fits it took as its first timing stage, "radiometric scale".
Diagnosis diagnose(ScaledScan &scan, const Options &options, const Progress &progress = {});
// The diagnosis `fitmat fit` runs before it fits (unless --no-correct), at the fit's grid,
// with the scan at the K it ran at and the problem it was made on (for its report), which
// reads the recorded dataset or `scaled.dataset`: keep the dataset alive.
struct ForFit {
    ScaledScan scaled;
    Diagnosis diagnosis;
    bool diagnosed() const { return scaled.problem != nullptr; }
};
ForFit diagnose_for_fit(const Dataset &dataset, int grid, Engine &engine, const Progress &progress = {});

// The baseline's sensor and geometry: the datasheet's ceiling (max_digits), the
// survivors' speckle bias from the returns' spread (fm/sensor.h), no threshold, the
// nominal poses.
Model datasheet_model(const Problem &problem);

// The corrections of a diagnosis's findings about the sensor and the geometry, from its
// final model, for the fit. Empty when it found none.
Corrections corrections(const Diagnosis &diagnosis);
Diagnosis diagnose(const Dataset &dataset, const Options &options, Engine &engine, const Progress &progress = {});

} // namespace fitmat::diagnose
