// The N x N intensity-grid layout over the ROI (paper section 4.1, FORMAT.md).
// Row i runs along +v (i = 0 at the lowest v), column j along +u (j = 0 at the lowest u);
// cell k = i * N + j.
#pragma once

#include <fitmat/core/limits.h>
#include <fitmat/scan/experiment.h>

#include <glm/vec2.hpp>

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
    // Returns how many were written to out[].
    static int window_indices(double x, double lo, double spacing, int n, int out[2]);
};

// The grid sizes every front end accepts, 1 <= n <= limits::max_grid, and that range in
// words ("1..64") for their messages: checked here once.
inline bool valid_grid_size(int n) { return n >= 1 && n <= limits::max_grid; }
std::string grid_size_range();

// Throws fitmat::Error (usage kind: bad_input) unless valid_grid_size(n).
GridSpec make_grid_spec(const Roi &roi, int n);

} // namespace fitmat
