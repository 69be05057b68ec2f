#include <fitmat/grid/grid_spec.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>

#include <cmath>

namespace fitmat {

int GridSpec::window_indices(double x, double lo, double s, int n, int out[2]) {
    // Centres c_j = lo + (j + 0.5) s; |x - c_j| < s holds for j = floor(f - 0.5) and the
    // next one, where f = (x - lo) / s, minus those outside 0..n-1 or exactly at distance s.
    double f = (x - lo) / s;
    int j0 = static_cast<int>(std::floor(f - 0.5));
    int k = 0;
    for (int j = j0; j <= j0 + 1; ++j) {
        if (j < 0 || j >= n) continue;
        if (std::abs(x - (lo + (j + 0.5) * s)) < s) out[k++] = j;
    }
    return k;
}

std::string grid_size_range() { return "1.." + std::to_string(limits::max_grid); }

GridSpec make_grid_spec(const Roi &roi, int n) {
    if (!valid_grid_size(n)) throw Error(ErrorKind::bad_input, "grid size " + std::to_string(n) + " is outside " + grid_size_range());
    return GridSpec{n, roi};
}

} // namespace fitmat
