// Intensity grids of a scan (paper section 4.1): per step and grid position the
// distance-weighted mean power (eqs. 2-3), the incidence angle, the returns used and
// the missing fraction.
#pragma once

#include <fitmat/grid/grid_spec.h>
#include <fitmat/scan/dataset.h>

#include <cmath>
#include <cstdint>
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

GridSet compute_grids(const Dataset &dataset, int n);

} // namespace fitmat
