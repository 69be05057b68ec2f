// NLopt's bounded Nelder-Mead (LN_NELDERMEAD) for the diagnosis's fits and the knife edge's
// ratio search: derivative-free, within box bounds, keeping the best point it evaluated.
#pragma once

#include <functional>
#include <vector>

namespace fitmat {

struct Minimum {
    std::vector<double> x;   // the best point evaluated (x0 clamped to the bounds if none)
    double f;                // its value (+inf if none was finite)
    int evaluations = 0;
};

// Minimises f from x0 within [lo, hi] with initial simplex steps `step`, stopping after
// `budget` evaluations or when a step changes every coordinate by less than `xtol` (absolute).
// NLopt's roundoff and generic failures (e.g. a flat objective) end the search; the best
// point seen stands, since NLopt leaves its own argument undefined when it throws. An
// exception thrown by `f` itself ends the search and reaches the caller unchanged.
Minimum nelder_mead(const std::function<double(const std::vector<double> &)> &f, std::vector<double> x0,
                    const std::vector<double> &lo, const std::vector<double> &hi, const std::vector<double> &step,
                    const std::vector<double> &xtol, int budget);

} // namespace fitmat
