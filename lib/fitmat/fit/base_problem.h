// The paper's choice of base parameters (section 4.3) as a function to be driven from
// outside, by an agent or an optimizer: one scan's reference grids, and the reward of any
// base (diffuse or glossy, value, roughness) exactly as the fit's grid search scores it,
// 1 / mean RMSE (1/W) of the material that base makes under the encoding
// (fit/factors.h, material_reward).
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/fit.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/scan/dataset.h>

#include <cstdint>
#include <optional>
#include <span>
#include <vector>

namespace fitmat {

// One base of the paper: `glossy` picks the fit's glossy family (FitOptions::glossy) over
// its diffuse one; value (tint) and roughness in [0, 1].
struct BaseChoice {
    bool glossy = false;
    double value = 1, roughness = 0;
};

class BaseProblem {
public:
    // The grids of `dataset` at options.grid; the families, encoding and simulation
    // settings of `options` (its corrections and physical base are not used). `engine`
    // must outlive the problem. Throws fitmat::Error as fit_dataset does for a grid
    // finer than the beams.
    BaseProblem(const Dataset &dataset, const FitOptions &options, Engine &engine);

    const GridSet &reference() const { return reference_; }
    std::uint32_t family(bool glossy) const { return glossy ? glossy_ : diffuse_; }

    // rewards[k] of bases[k], all in one engine batch. With `power`, also each base's
    // simulated grids before the factors: [k][steps][cells], W, NaN where no return is
    // expected. Throws fitmat::Error (bad_input) for a value or roughness outside [0, 1].
    void evaluate(std::span<const BaseChoice> bases, std::span<double> rewards, std::vector<float> *power = nullptr);

private:
    Engine &engine_;
    GridSet reference_;
    std::optional<Layout> layout_;
    ParamSet sensor_;
    Encoding encoding_;
    std::uint32_t diffuse_ = 0, glossy_ = 0;
    SimGrids scratch_;
};

} // namespace fitmat
