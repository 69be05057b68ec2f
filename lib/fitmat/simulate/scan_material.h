// `fitmat simulate`: a fitted material scanned under any experiment description, as a
// fitmat-scan/1 dataset. How a user checks a material under conditions it was not fitted
// on, or against a second, independent scan.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/material.h>
#include <fitmat/scan/dataset.h>
#include <fitmat/scan/ply.h>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <optional>
#include <vector>

namespace fitmat {

struct ScanOptions {
    bool noise = false;                  // off: each return carries its expected value
    std::uint64_t seed = 1;
    double speckle = 0.05;               // relative 1 sigma of multiplicative speckle (noise on)
    std::optional<double> threshold_digits;  // detection threshold; none: every hit returns
    int subrays = 8;
};

// Per step, the returns of the material's sample in the sensor frame: one per beam that
// hits the sample and is detected, at the beam's range (plus range noise when asked),
// with its reading in digits (eq. 1 inverted, rounded, within 0..max_digits). Under an
// experiment without a calibrated K, at the K the material's reflectances are relative to.
std::vector<std::vector<PlyVertex>> scan_material(Engine &engine, const Material &material, const Experiment &experiment,
                                                  const ScanOptions &options);

// How well `simulated` (a scan of the material) predicts `measured` (a scan of the same
// experiment): both gridded alike at the material's grid (eqs. 2-3), the paper's metrics
// over the measured scan's step limit (report/comparison_json.h writes it as JSON
// fitmat-comparison/1, docs/capi.md). Throws a bad-input Error when the two have different
// numbers of steps.
GridMetrics compare_scans(const Material &material, const Dataset &measured, const Dataset &simulated);

} // namespace fitmat
