#include <fitmat/core/minimize.h>

#include <nlopt.hpp>

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace fitmat {

Minimum nelder_mead(const std::function<double(const std::vector<double> &)> &f, std::vector<double> x0,
                    const std::vector<double> &lo, const std::vector<double> &hi, const std::vector<double> &step,
                    const std::vector<double> &xtol, int budget) {
    for (std::size_t i = 0; i < x0.size(); ++i) x0[i] = std::clamp(x0[i], lo[i], hi[i]);
    Minimum best{x0, std::numeric_limits<double>::infinity(), 0};
    if (x0.empty() || budget <= 0) return best;
    struct Ctx { const std::function<double(const std::vector<double> &)> &f; Minimum &best; };
    Ctx ctx{f, best};
    nlopt::opt o(nlopt::LN_NELDERMEAD, unsigned(x0.size()));
    o.set_lower_bounds(lo);
    o.set_upper_bounds(hi);
    o.set_initial_step(step);
    o.set_maxeval(budget);
    o.set_xtol_abs(xtol);
    o.set_min_objective(
        [](const std::vector<double> &x, std::vector<double> &, void *d) {
            auto &c = *static_cast<Ctx *>(d);
            const double v = c.f(x);
            ++c.best.evaluations;
            if (v < c.best.f) c.best.f = v, c.best.x = x;
            return v;
        },
        &ctx);
    double fx = 0;
    try {
        o.optimize(x0, fx);
    } catch (const nlopt::roundoff_limited &) {
    } catch (const std::runtime_error &) {
    }
    return best;
}

} // namespace fitmat
