// The per-frame call of an embedding simulator: a material's expected return for
// a batch of ray hits, each given by its texture coordinate, incidence angle and range.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/model/material.h>
#include <fitmat/scan/experiment.h>

#include <cstddef>
#include <cstdint>

namespace fitmat {

// The sensor law a material carries (fit records the scan's; defaults otherwise).
struct HitSensor {
    double radiometric_constant, power_scale, power_base, max_digits;
    // A law other than the paper's exponential one (FORMAT.md): the digits are then the
    // law's inverse of the power, on the host.
    DigitsLaw law = DigitsLaw::exponential;
    std::vector<double> table_digits, table_power_w;
};
HitSensor hit_sensor(const Material &m);

// For hit i: u, v in [0, 1] (the material's cells over its ROI), theta in degrees, range
// in m. power[i] = K f cos(theta) / R^2 (W), with f the base BSDF in retro-reflection
// (shaders/fm/bsdf, libbsdf's forms) times the cell's measured factor at theta (MDL.md's
// bilinear lookup at texel centres); digits[i] = the sensor's law inverted (eq. 1 for the
// paper's), clipped to 0..max_digits.
// A hit outside 0 <= theta < 90 or with range <= 0 returns nothing (0 W, 0 digits).
// Either output may be null. Runs on the CPU threads (OpenMP), vectorised over hits, in
// the float arithmetic of shaders/evaluate.comp.
void evaluate_hits(const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m,
                   std::size_t count, float *power, float *digits);
// The same on `engine`'s device when it is a Vulkan engine (shaders/evaluate.comp: power
// within 1e-5 relative of the CPU path's), else on the CPU threads.
// `factors_id` (HitMaterial::factors_id): nonzero and the same for calls with the same
// factor table keeps it on the device between calls.
void evaluate_hits(Engine &engine, const Material &m, const float *u, const float *v, const float *theta_deg, const float *range_m,
                   std::size_t count, float *power, float *digits, std::uint64_t factors_id = 0);

} // namespace fitmat
