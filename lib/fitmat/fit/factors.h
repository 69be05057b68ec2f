// Measured factors (paper section 4.2): per grid position and degree, the reference
// power divided by the simulated power of the base material, resampled by incidence
// angle onto the texture rows that MDL's bilinear lookup reads (texel centres
// (j + 0.5) * 90 / rows degrees, ../shared/MDL.md), holes inpainted with OpenCV's
// Navier-Stokes method and the ends extrapolated linearly, as the paper does.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/model/material.h>

#include <string>

namespace fitmat {

struct Factors {
    FactorTable table;              // float factors, before encoding
    std::vector<char> from_data;    // per texel: 1 where the curve was measured there
};

// How a curve is continued beyond its first and last measured texel.
enum class Ends {
    linear,   // the paper's: a least-squares line through the nearest measured texels
    hold,     // the nearest measured value: for the ratios that refine factors (fit.cpp)
};

// `simulated` holds parameter set `p` of a batch simulated with all factors 1, or with
// the factors that the ratios are to refine (then `ends` is Ends::hold).
Factors compute_factors(const GridSet &reference, const SimGrids &simulated, int p = 0, int rows = 90, Ends ends = Ends::linear);

struct EncodingCost {
    double clipped_share = 0;       // texels whose factor exceeded what the encoding holds
    double max_quantization = 0;    // largest |encoded - factor|
};

// Largest float factor fitmat writes. MDL allows any factor >= 0, but a factor of 64
// means the base explains under 2% of what the sample returns there: a base that needs
// more is the wrong base, and the cap keeps the search from choosing one whose lobe
// vanishes where the sample still reflects (factors of 1e30 and overflow).
inline constexpr float kMaxFloatFactor = 64.0f;

// The factors as the encoding stores them, decoded back to float: u8 in 1/255 steps
// clipped to [0, 1] (the paper's), u16 in 1/65535 steps clipped to [0, 1], float
// clipped to [0, kMaxFloatFactor] (libbsdf clamps at 0 only, MDL.md).
FactorTable encode(const FactorTable &factors, Encoding encoding, EncodingCost *cost = nullptr);

// The paper's reward (1 / mean RMSE) of the material a base would become: at grid level,
// each (step, position) is reproduced as encode(reference / base) * base, so u8 and u16
// lose what clipping at 1 and quantisation lose, and the base that the encoding can
// correct best wins (section 4.2: "individually parametrized base materials yielded
// better results"). Float clips at kMaxFloatFactor; as it corrects most bases exactly
// below it, a thousandth of the base's own RMSE is added to the material's.
double material_reward(std::span<const double> reference, std::span<const float> base, int cells, int step_limit,
                       Encoding encoding);

} // namespace fitmat
