// Intensity grids of a scan (paper section 4.1): per step and grid position the
// distance-weighted mean power (eqs. 2-3), the incidence angle, the returns used and
// the missing fraction.
#pragma once

#include <fitmat/grid/grid_spec.h>
#include <fitmat/scan/dataset.h>

#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <vector>

namespace fitmat {

inline constexpr double kNoValue = std::numeric_limits<double>::quiet_NaN();
// A point this close to a grid position (m) stands for that position alone (FORMAT.md).
inline constexpr double kCoincidentDistance = 1e-6;
// Steps from the first whose ROI misses more than this share of its beams are ignored
// by every metric (the paper's "step limit", section 4.3).
inline constexpr double kStepLimitMissingFraction = 0.4;

// Grids of all steps, flat: value of step s, cell k at [s * cells + k].
struct GridSet {
    GridSpec spec;
    std::vector<double> angle_deg, time_s;        // per step
    std::vector<double> power;                    // W, NaN where no return is within reach
    std::vector<double> theta_deg;                // incidence angle, degrees
    std::vector<std::int32_t> hits;               // returns within the window
    std::vector<double> missing_fraction;         // NaN where no beam's central ray hits the window
    std::vector<double> roi_missing_fraction;     // per step, over the whole ROI
    // The noise the diagnosis weighs residuals by, NaN where undefined:
    std::vector<double> power_se;                 // standard error of the eq. 2 mean, W (2+ returns)
    std::vector<double> power_spread;             // returns' relative sample SD in the window (2+ returns)
    std::vector<double> effective_returns;        // (sum w)^2 / sum w^2 of eq. 3's weights
    std::vector<std::int32_t> window_beams;       // beams whose central ray hits the window
    int step_limit = 0;                           // steps [step_limit, steps) are ignored

    int steps() const { return static_cast<int>(angle_deg.size()); }
    int cells() const { return spec.cells(); }
    std::size_t at(int step, int cell) const { return static_cast<std::size_t>(step) * cells() + cell; }
};

// The first step whose ROI missing fraction passes 40%, or the number of steps.
int step_limit(const std::vector<double> &roi_missing_fraction);

// The optical centre in M at a step, m.
glm::dvec3 optical_centre_in_sample(const Step &step);
// Incidence angle, degrees, at a point of the surface plane: the angle between the
// normal +n and the line to the optical centre, both in M (FORMAT.md, paper Fig. 4).
double incidence_angle_deg(glm::dvec3 optical_centre_m, glm::dvec2 uv);

// With `left_out` (per step, per raster beam, elevation-major; a step's vector may be
// empty), the returns of the beams it flags are left out of every power statistic (power,
// hits, spread, standard error, effective returns) but not of the missing fractions or the
// step limit: the diagnosis's mixed returns (diagnose/problem.h).
GridSet compute_grids(const Dataset &dataset, int n, const std::vector<std::vector<char>> &left_out = {});

// The beams the missing fraction counts (FORMAT.md): every raster beam whose central ray,
// under the step's nominal pose, meets the surface plane inside the ROI, with the grid
// windows that hit falls into: visit(beam raster index, windows, count).
void for_each_window_beam(const GridSpec &g, const Experiment &e, const Step &step,
                          const std::function<void(int, const int *, int)> &visit);

// Per raster beam of a step (elevation-major), whether the missing fraction counts it as
// returned: it has a kept vertex within the ROI grown by a grid spacing.
std::vector<char> returned_beams(const GridSpec &g, const Sensor &sensor, const StepPoints &points);

} // namespace fitmat
