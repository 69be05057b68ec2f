// Derivative-free refinement of the base parameters with NLopt (paper section 5 names
// Nelder-Mead): for one base family, maximise the reward over (value, roughness).
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/factors.h>
#include <fitmat/grid/intensity_grid.h>

#include <cstdint>
#include <string>
#include <vector>

namespace fitmat {

struct OptimizerRun {
    std::string algorithm;        // "neldermead", "sbplx", "bobyqa", "cobyla", "direct", "crs2"
    std::uint32_t family = 0;
    double value = 0, roughness = 0, reward = 0;
    int evaluations = 0;
    double seconds = 0;
};

// Throws fitmat::Error listing the known names.
int nlopt_algorithm(const std::string &name);
std::vector<std::string> optimizer_names();

// `starts` seeded multi-start from spread initial points; at most `max_evaluations`
// simulations in all (each one engine call with one parameter set).
OptimizerRun optimize_base(Engine &engine, const Layout &layout, const GridSet &reference, const ParamSet &base,
                           std::uint32_t family, const std::string &algorithm, int starts, int max_evaluations,
                           Encoding encoding = Encoding::floating, std::uint64_t seed = 1);

} // namespace fitmat
