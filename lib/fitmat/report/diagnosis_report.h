// report.html of a diagnosis: residuals against incidence angle, u, v and
// intensity level, before and after each finding, as PNG images beside the page.
#pragma once

#include <fitmat/diagnose/diagnose.h>

#include <filesystem>

namespace fitmat::report {

// Writes `folder` (replaced whole, atomically): report.html, report_*.png, diagnosis.json.
void write_diagnosis_report(const std::filesystem::path &folder, diagnose::Problem &problem, const diagnose::Diagnosis &d);

} // namespace fitmat::report
