// The rules on option values that the CLI, the C API and the library's entry points share.
// Each returns what is wrong in words that follow the option's name ("must be ..."), or an
// empty string; the caller names the option its own way (--folds, options.folds).
#pragma once

#include <fitmat/core/limits.h>

#include <string>

namespace fitmat::rules {

// k of a k-fold over steps. `zero_skips`: 0 is allowed and means no held-out error.
inline std::string folds(int k, bool zero_skips) {
    if ((zero_skips && k == 0) || (k >= 2 && k <= limits::max_folds)) return {};
    return std::string("must be ") + (zero_skips ? "0 (skip) or " : "") + "2.." + std::to_string(limits::max_folds);
}

// The Gaussian smoothing of the factor curves, deg; < 0: the held-out best, which needs folds.
inline std::string smoothing_deg(double deg, int folds) {
    if (!(deg <= limits::max_smoothing_deg))
        return "must be at most " + std::to_string(int(limits::max_smoothing_deg)) + " degrees";
    if (deg < 0 && folds < 2) return "auto (the held-out best) needs folds of 2 or more";
    return {};
}

// The diagnosis's minimum held-out gain, a share of the model before it.
inline std::string min_gain(double g) { return g >= 0 && g < 1 ? std::string() : std::string("must be in [0, 1)"); }

} // namespace fitmat::rules
