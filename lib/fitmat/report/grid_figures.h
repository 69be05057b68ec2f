// Figures of one set of intensity grids, as `fitmat grids --png` writes them.
#pragma once

#include <fitmat/grid/intensity_grid.h>

#include <filesystem>
#include <string>

namespace fitmat::report {

// Writes into `folder`: power.png (contact sheet of all steps, log colour scale),
// missing.png (missing fraction per step) and curves.png (power of every position
// against its incidence angle, with the step limit).
void write_grid_figures(const std::filesystem::path &folder, const GridSet &grids, const std::string &material);

} // namespace fitmat::report
