#include <fitmat/core/minimize.h>

#include <nlopt.hpp>

#include <algorithm>
#include <exception>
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
    // An exception of the objective's own (a device or memory error) is kept here and
    // rethrown after NLopt stops: NLopt turns it into a forced stop of its own.
    struct Ctx { const std::function<double(const std::vector<double> &)> &f; Minimum &best; std::exception_ptr error; };
    Ctx ctx{f, best, nullptr};
    nlopt::opt o(nlopt::LN_NELDERMEAD, unsigned(x0.size()));
    o.set_lower_bounds(lo);
    o.set_upper_bounds(hi);
    o.set_initial_step(step);
    o.set_maxeval(budget);
    o.set_xtol_abs(xtol);
    o.set_min_objective(
        [](const std::vector<double> &x, std::vector<double> &, void *d) {
            auto &c = *static_cast<Ctx *>(d);
            double v = 0;
            try {
                v = c.f(x);
            } catch (...) {
                c.error = std::current_exception();
                throw nlopt::forced_stop();
            }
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
    if (ctx.error) std::rethrow_exception(ctx.error);
    return best;
}

} // namespace fitmat
