#include <fitmat/grid/metrics.h>
#include <fitmat/core/error.h>

#include <cmath>

namespace fitmat {

namespace {
template <class T>
GridMetrics compare(std::span<const double> ref, std::span<const T> sim, int cells, int limit) {
    if (ref.size() != sim.size() || cells <= 0 || ref.size() % cells != 0)
        throw Error(ErrorKind::bad_input, "compared grids differ in shape");
    GridMetrics m;
    int steps = static_cast<int>(ref.size() / cells);
    m.step_limit = std::min(limit, steps);
    m.mae.assign(cells, kNoValue);
    m.mre = m.mae;
    m.rmse = m.mae;
    m.samples.assign(cells, 0);
    double sum_mae = 0, sum_mre = 0, sum_rmse = 0;
    int positions = 0;
    for (int k = 0; k < cells; ++k) {
        double a = 0, r = 0, q = 0;
        int n = 0;
        for (int s = 0; s < m.step_limit; ++s) {
            double x = ref[size_t(s) * cells + k];
            if (std::isnan(x)) continue;
            double y = sim[size_t(s) * cells + k];
            double e = (std::isnan(y) ? 0.0 : y) - x;
            a += std::abs(e);
            r += x != 0 ? std::abs(e) / std::abs(x) : 0.0;
            q += e * e;
            ++n;
        }
        m.samples[k] = n;
        if (n == 0) continue;
        m.mae[k] = a / n;
        m.mre[k] = r / n;
        m.rmse[k] = std::sqrt(q / n);
        sum_mae += m.mae[k];
        sum_mre += m.mre[k];
        sum_rmse += m.rmse[k];
        ++positions;
    }
    if (positions > 0) {
        m.mean_mae = sum_mae / positions;
        m.mean_mre = sum_mre / positions;
        m.mean_rmse = sum_rmse / positions;
        m.reward = m.mean_rmse > 0 ? 1.0 / m.mean_rmse : std::numeric_limits<double>::infinity();
    }
    return m;
}
} // namespace

GridMetrics compare_power(std::span<const double> ref, std::span<const double> sim, int cells, int limit) {
    return compare<double>(ref, sim, cells, limit);
}
GridMetrics compare_power(std::span<const double> ref, std::span<const float> sim, int cells, int limit) {
    return compare<float>(ref, sim, cells, limit);
}

GridMetrics compare_grids(const GridSet &ref, const GridSet &sim) {
    if (ref.spec.n != sim.spec.n || ref.steps() != sim.steps())
        throw Error(ErrorKind::bad_input, "compared grids differ in size or step count");
    return compare_power(ref.power, sim.power, ref.cells(), ref.step_limit);
}

} // namespace fitmat
