// `fitmat grids --json` layout: {"grid": N, "step_limit": k, "steps": [{"angle_deg",
// "time_s", "power", "theta_deg", "hits", "missing_fraction", "roi_missing_fraction"}]},
// each array N rows (along +v) by N columns (along +u), null for no value.
#pragma once

#include <fitmat/grid/intensity_grid.h>

#include <string>

namespace fitmat {

std::string format_grids_json(const GridSet &grids);

} // namespace fitmat
