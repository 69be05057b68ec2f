// The N x N intensity-grid layout over the ROI (paper section 4.1, FORMAT.md).
// Row i runs along +v (i = 0 at the lowest v), column j along +u (j = 0 at the lowest u);
// cell k = i * N + j.
#pragma once

#include <fitmat/core/limits.h>
#include <fitmat/scan/experiment.h>

#include <glm/vec2.hpp>

#include <cmath>

namespace fitmat {

struct GridSpec {
    int n = 16;
    Roi roi;

    int cells() const { return n * n; }
    // Grid spacing per axis, m; it is also the window half-width t of eq. 3.
    glm::dvec2 spacing() const { return roi.size / double(n); }
    // Centre of cell (i, j) in M's (u, v) plane, m.
    glm::dvec2 position(int i, int j) const {
        glm::dvec2 s = spacing();
        return roi.lo() + glm::dvec2((j + 0.5) * s.x, (i + 0.5) * s.y);
    }
    // The (at most two) indices along one axis whose window |x - c| < t holds x.
    // Returns how many were written to out[]. Inline: a layout calls it for every range
    // sample of every beam.
    static int window_indices(double x, double lo, double spacing, int n, int out[2]) {
        // Centres c_j = lo + (j + 0.5) s; |x - c_j| < s holds for j = floor(f - 0.5) and the
        // next one, where f = (x - lo) / s, minus those outside 0..n-1 or exactly at distance s.
        const double f = (x - lo) / spacing;
        const int j0 = static_cast<int>(std::floor(f - 0.5));
        int k = 0;
        for (int j = j0; j <= j0 + 1; ++j) {
            if (j < 0 || j >= n) continue;
            if (std::abs(x - (lo + (j + 0.5) * spacing)) < spacing) out[k++] = j;
        }
        return k;
    }
};

// The grid sizes every front end accepts, 1 <= n <= limits::max_grid, and that range in
// words ("1..64") for their messages: checked here once.
inline bool valid_grid_size(int n) { return n >= 1 && n <= limits::max_grid; }
std::string grid_size_range();

// Throws fitmat::Error (usage kind: bad_input) unless valid_grid_size(n).
GridSpec make_grid_spec(const Roi &roi, int n);

} // namespace fitmat
