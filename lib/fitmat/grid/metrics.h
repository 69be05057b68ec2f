// The paper's comparison of two sets of intensity grids (section 4.3, Fig. 6): per grid
// position and overall MAE (W), MRE (unitless) and RMSE (W), and the reward 1 / mean RMSE.
#pragma once

#include <fitmat/grid/intensity_grid.h>

#include <span>
#include <vector>

namespace fitmat {

struct GridMetrics {
    int step_limit = 0;                 // steps used: [0, step_limit)
    std::vector<double> mae, mre, rmse; // per grid position; NaN where the reference never has a value
    std::vector<int> samples;           // (step, position) pairs used per position
    double mean_mae = kNoValue, mean_mre = kNoValue, mean_rmse = kNoValue; // over positions with samples
    double reward = 0;                  // 1 / mean RMSE, 1/W
};

// Compares simulated power with the reference, both [steps * cells] in W. Only steps
// before `step_limit` and (step, position) pairs where the reference has a value count;
// a simulated grid without a value there counts as zero power, as the paper's zero-valued
// missing returns do.
GridMetrics compare_power(std::span<const double> reference, std::span<const double> simulated, int cells, int step_limit);
GridMetrics compare_power(std::span<const double> reference, std::span<const float> simulated, int cells, int step_limit);
GridMetrics compare_grids(const GridSet &reference, const GridSet &simulated);

} // namespace fitmat
