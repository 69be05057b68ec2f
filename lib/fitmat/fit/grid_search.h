// Grid search over the base parameters (paper section 4.3): every (family, value,
// roughness) of a regular grid simulated and scored against the reference by the paper's
// reward, 1 / mean RMSE. The BSDF value is a pure factor of every family (tint, clamped
// to [0, 1]), so the rays are evaluated once per (family, roughness), as one engine batch
// per family, and the value sweep runs through the receiver and the grid weights alone.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/factors.h>
#include <fitmat/grid/intensity_grid.h>

#include <cstdint>
#include <functional>
#include <optional>
#include <vector>

namespace fitmat {

struct GridSearchSpec {
    std::vector<std::uint32_t> families;   // base families to try
    int values = 64, roughnesses = 64;     // grid points along each axis
    double value_min = 1.0 / 64, value_max = 1.0;
    double roughness_min = 0.0, roughness_max = 1.0;
    // Empty: the base's own reward. Set: the reward of the material this encoding makes
    // of the base (material_reward), which is what a fit must maximise.
    std::optional<Encoding> encoding;

};

struct GridSearchResult {
    // reward[f][i][j]: family f, value i, roughness j; 0 where nothing was simulated.
    std::vector<std::vector<double>> reward;
    std::vector<double> values, roughnesses;
    std::vector<std::uint32_t> families;   // of reward's first index
    std::uint32_t best_family = 0;
    double best_value = 0, best_roughness = 0, best_reward = 0;
    std::int64_t evaluations = 0;
    double seconds = 0;
};

// The simulated power [steps * cells] of parameter set p of a batch, as doubles.
std::vector<double> power_of(const SimGrids &grids, int p);
// Parameter set p of a batch as reference grids (power only, every step used): a
// reference with known parameters, for benchmarks and tests.
GridSet simulated_reference(const SimGrids &grids, int p, const Layout &layout);

// `base` carries the sensor settings; family, value and roughness are overwritten.
// `progress` (optional) gets the share done, 0..1.
GridSearchResult grid_search(Engine &engine, const Layout &layout, const GridSet &reference, const ParamSet &base,
                             const GridSearchSpec &spec, const std::function<void(double)> &progress = {});

} // namespace fitmat
