// report.html of a fit: a page a person reads, with the paper's figures (6 and 9) as PNG
// images written beside it: reference against simulated curves, error maps, the step
// limit, reward maps and the optimizer table.
#pragma once

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/fit/fit.h>

#include <filesystem>
#include <functional>

namespace fitmat::report {

// Writes report.html and its images (report_*.png) into `folder`.
void write_fit_report(const std::filesystem::path &folder, const FitResult &fit);
// report_curves.png scaled to 240 x 150, for an index of materials.
void write_fit_thumbnail(const std::filesystem::path &file, const FitResult &fit);

// The folder `fitmat fit` writes, atomically: the material (write_material), fit.json and
// report.html, and with a diagnosis (diagnosis->problem set) diagnosis.json and
// diagnosis/report.html. `also` writes further files into it before it is committed.
void write_fit_folder(const std::filesystem::path &dir, const FitResult &fit, const diagnose::ForFit *diagnosis,
                      const std::function<void(const std::filesystem::path &)> &also = {});

} // namespace fitmat::report
