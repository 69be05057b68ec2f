#include <fitmat/grid/grid_spec.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>

#include <cmath>

namespace fitmat {

std::string grid_size_range() { return "1.." + std::to_string(limits::max_grid); }

GridSpec make_grid_spec(const Roi &roi, int n) {
    if (!valid_grid_size(n)) throw Error(ErrorKind::bad_input, "grid size " + std::to_string(n) + " is outside " + grid_size_range());
    return GridSpec{n, roi};
}

} // namespace fitmat
