// The JSON of `fitmat calibrate` (fitmat-calibration/1) and `fitmat compare`
// (fitmat-comparison/1), docs/capi.md and docs/schemas/.
#pragma once

#include <fitmat/fit/calibrate.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/material.h>

#include <nlohmann/json.hpp>

namespace fitmat::report {

nlohmann::json calibration_json(const Calibration &calibration);
// A material's simulated scan against the measured one (compare_scans), with the
// material's corrections.
nlohmann::json comparison_json(const Material &material, const GridMetrics &metrics);

} // namespace fitmat::report
