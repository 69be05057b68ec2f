// report.html of a fit: a page a person reads, with the paper's figures (6 and 9) as PNG
// images written beside it: reference against simulated curves, error maps, the step
// limit, reward maps and the optimizer table.
#pragma once

#include <fitmat/fit/fit.h>

#include <filesystem>

namespace fitmat::report {

// Writes report.html and its images (report_*.png) into `folder`.
void write_fit_report(const std::filesystem::path &folder, const FitResult &fit);
// report_curves.png scaled to 240 x 150, for an index of materials.
void write_fit_thumbnail(const std::filesystem::path &file, const FitResult &fit);

} // namespace fitmat::report
