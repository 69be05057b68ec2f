// experiment.json of a fitmat-scan/1 dataset (../shared/FORMAT.md): the sensor's
// datasheet, the region of interest and the poses of every scan step.
#pragma once

#include <glm/mat4x4.hpp>
#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include <filesystem>
#include <string>
#include <vector>

namespace fitmat {

// An inclusive raster axis min..max by step, degrees.
struct RasterAxis {
    double min_deg = 0, max_deg = 0, step_deg = 1;
    int count() const;                       // number of beams along the axis
    double value(int i) const { return min_deg + i * step_deg; }
};

// Defaults used where experiment.json leaves a datasheet value out.
inline constexpr double kDefaultBeamDivergenceMrad = 1.0;
inline constexpr double kDefaultRangeNoiseM = 0.002;
inline constexpr double kDefaultMaxDigits = 4095;
// Received power of a Lambertian target of unit BSDF value at 1 m, normal incidence:
// P = K f cos(theta) / R^2 with K in W m^2 sr (the range equation for a target that fills the beam, ../shared/FORMAT.md). The value puts a
// white paint (rho ~ 0.85) near 3.5 mW, where the paper's sensor reads ~1900 digits.
inline constexpr double kDefaultRadiometricConstant = 0.0129;

// The manufacturer's law from a raw reading d to received power P (FORMAT.md,
// sensor.power_from_digits): exponential P = scale base^d (paper eq. 1), linear P = scale d,
// or a table of (digits, power) pairs, strictly increasing, interpolated linearly in ln P.
enum class DigitsLaw { exponential, linear, table };

struct Sensor {
    double wavelength_nm = 1064;
    DigitsLaw law = DigitsLaw::exponential;
    double power_scale = 1.0042e-6;  // W, paper eq. 1 (exponential), W per digit (linear)
    double power_base = 1.00422;     // per digit, paper eq. 1 (exponential only)
    std::vector<double> table_digits, table_power_w;   // table only
    RasterAxis azimuth, elevation;
    double beam_divergence_mrad = kDefaultBeamDivergenceMrad; // full angle
    double range_noise_m = kDefaultRangeNoiseM;               // 1 sigma
    double max_digits = kDefaultMaxDigits;
    double radiometric_constant = kDefaultRadiometricConstant;   // optional key, W m^2 sr
    bool radiometric_calibrated = false;   // experiment.json gives radiometric_constant

    // Received power in W for a raw reading d (the law above; a table's ends hold beyond it).
    double power(double digits) const;
    // The inverse of power(): the (continuous) reading for a power in W.
    double digits(double power_w) const;
    // Whether the law covers reading d (a table: within its first and last entries).
    bool reads(double digits) const;
    // The engine's receiver (fm/sensor.h) works in the digits of an exponential law: the
    // sensor's own where it is exponential, and otherwise the one through P(d0) and
    // P(max_digits) (d0: the table's first entry, or 1 digit for a linear law). Its digits,
    // e = (ln P(d) - log_scale) / log_base, are what thresholds and ceilings are given in
    // there; for an exponential law they are the readings themselves.
    double engine_log_scale() const;
    double engine_log_base() const;
    double engine_digits(double digits) const;
    double digits_from_engine(double engine_digits) const;
    // This sensor with the engine's exponential law in place of its own, and max_digits in
    // engine digits: what the diagnosis models (lib/fitmat/diagnose/problem.h).
    Sensor engine_sensor() const;
    // A 1-sigma noise in engine digits at reading d, in readings (the local slope).
    double digits_noise_from_engine(double engine_sigma, double at_digits) const;
    // Unit direction of a beam in the sensor frame S (FORMAT.md).
    glm::dvec3 beam_direction(double azimuth_deg, double elevation_deg) const;
};

struct Roi {
    glm::dvec2 center{0, 0};
    glm::dvec2 size{0, 0};
    glm::dvec2 lo() const { return center - 0.5 * size; }
    glm::dvec2 hi() const { return center + 0.5 * size; }
    bool contains(glm::dvec2 uv) const;
};

struct Step {
    double angle_deg = 0;
    double time_s = 0;
    std::string cloud;               // relative to the dataset folder
    glm::dmat4 sample_to_sensor{1};  // M -> S, rigid (glm is column-major)
};

struct Experiment {
    std::string material;
    Sensor sensor;
    Roi roi;
    // A calibration panel's known Lambertian reflectance (sample.reference_reflectance); < 0:
    // not a panel.
    double reference_reflectance = -1;
    std::vector<Step> steps;
};

// The spacing of neighbouring beams on the sample at step 0, m: the raster's finer step
// times the range to the sample centre at that step's pose.
double beam_spacing_m(const Experiment &e);

// Reads and validates experiment.json. Throws fitmat::Error naming `file` on any problem.
Experiment read_experiment(const std::filesystem::path &file);
// Parses JSON text; `file` only names the source in messages.
Experiment parse_experiment(const std::string &text, const std::filesystem::path &file);
// Serialises to JSON text (the layout of FORMAT.md).
std::string format_experiment(const Experiment &experiment);

// Throws unless `m` is a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1).
void check_rigid(const glm::dmat4 &m, const std::filesystem::path &file, const std::string &where);

} // namespace fitmat
