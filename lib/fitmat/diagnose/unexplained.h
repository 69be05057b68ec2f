// Unexplained structure: after selection, do the final model's residuals still
// depend on an observable covariate? One test per covariate, the family of them
// corrected for multiple testing, so that a scan the model explains reports nothing.
#pragma once

#include <fitmat/diagnose/problem.h>


#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace fitmat::diagnose {

struct UnexplainedOptions {
    int bins = 8;                     // quantile bins of each covariate
    int permutations = 1999;          // of the residuals, fixed seed
    std::uint64_t seed = 20261213;
    // Family-wise error rate over the covariates (Holm): a scan its model explains
    // reports something in at most 1% of scans, well inside a 5% false-alarm rate.
    double alpha = 0.01;
    // Practical significance: the binned means must explain this share of the residual
    // variance. Structure below it would lower the RMSE by under half of it (0.5%) if
    // modelled, which no one would act on; it also keeps the forward model's own small
    // approximations (sub-ray sampling, range samples) out of the report.
    double min_share = 0.01;
};

// One covariate's test.
struct CovariateTest {
    std::string covariate, unit;
    double statistic = 0;             // binned-means chi^2 of the residuals over the design effect
    double p_value = 1, p_adjusted = 1;
    double share = 0;                 // of the residual variance the bin means explain
    double design_effect = 1;         // variance inflation from neighbouring residuals' correlation
    double spearman = 0;              // rank correlation of residual and covariate
    struct Bin { double lo, hi, mean_z, mean_relative; long n; };
    std::vector<Bin> bins;
    bool unexplained = false;
    // Covariates that move with this one in the scan (|rank correlation| > 0.9): one group,
    // reported once, on its member with the largest share.
    std::vector<std::string> moves_with;
    std::string reported_with;        // the group's reported member, when it is not this one
    // The test of this covariate's bins on the residuals less the structure of the groups
    // kept before it (backfitted bin means), Holm-adjusted over the groups: NaN when not run.
    double p_conditional = std::nan("");
    std::string explained_by;         // the kept groups that explain it, when they do
    std::string description;
};

// The final model's residuals (measured - simulated, over the noise) on every power term
// before the step limit, tested against incidence angle, u, v, range, time_s, intensity
// level, missing fraction and the number of returns. The covariates flagged alone are then
// grouped where they move together, and the groups are kept in turn, largest share first,
// each only where its structure survives the removal of the groups kept before it: so one
// structure is reported once, and an interleaved sweep, where time and angle part, names
// the one that carries it.
std::vector<CovariateTest> unexplained(Problem &problem, const Model &model, const std::vector<float> &albedo,
                                       const UnexplainedOptions &options = {});

} // namespace fitmat::diagnose
