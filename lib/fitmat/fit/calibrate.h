// The radiometric constant K of P = K f cos(theta) / R^2 (W m^2 sr, FORMAT.md) from a scan of
// a Lambertian calibration panel of known reflectance rho, for which f = rho / pi: the panel
// is simulated under its own experiment with K = 1 (the same footprints, windows and poses
// as any fit, paper eqs. 2-3) and K is the least-squares scale of those grids onto the
// measured ones. What makes a fitted reflectance absolute.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/scan/dataset.h>

#include <filesystem>

namespace fitmat {

struct Calibration {
    double radiometric_constant = 0;   // K, W m^2 sr
    // 1 sigma of K from a bootstrap over steps (whole steps resampled, so that the cells of
    // one step, which share its speckle and pose, stay together).
    double uncertainty = 0;
    int steps_used = 0, values_used = 0;
    double reference_reflectance = 0;
};

// Throws a bad-input Error naming the dataset when it is no panel scan (no
// sample.reference_reflectance) or has no usable value.
Calibration calibrate(const Dataset &panel, Engine &engine, int grid = 4, int resamples = 200, std::uint64_t seed = 1);

// Writes K into `dataset`'s experiment.json as sensor.radiometric_constant, every other key
// kept as it was, atomically (the file is replaced whole or not at all).
void write_radiometric_constant(const std::filesystem::path &dataset, double k);

} // namespace fitmat
