// The real measured retro-reflection curves of data/measured_retro_curves.csv (MERL,
// RGL-EPFL and Nielsen measurements through Sztrajman et al.'s neural-BRDF fits;
// data/README.md), built into the library.
#pragma once

#include <string>
#include <string_view>
#include <vector>

namespace fitmat::synth {

inline const std::string kMeasuredPrefix = "measured:";

struct MeasuredCurve {
    std::string name;            // "measured:SOURCE/NAME"
    std::string source;          // "merl", "rgl-isotropic", "nielsen"
    std::vector<double> f_r;     // 1/sr at theta = 0, 1, ..., 89 deg, without cos theta
};

// Parses the CSV's text: `theta_deg` then one `SOURCE|material` column per curve, 90 rows
// for theta = 0..89. A value at or below 0 (the neural fits dip there near grazing) has no
// value and holds the last positive one. Throws fitmat::Error (bad_input) on any other
// shape, a value that is not a finite number, or a curve not positive at 0 deg.
std::vector<MeasuredCurve> parse_measured_curves(std::string_view csv);
// The bundled file's curves, parsed once.
const std::vector<MeasuredCurve> &measured_curves();

// f_r at theta (rad), 1/sr: linear in ln f_r between the whole degrees (the spike at 0
// falls by orders of magnitude within one degree, so a linear blend of f_r would put most
// of the spike's energy between 0 and 1 deg), held at the last value beyond 89 deg.
double measured_retro(const std::vector<double> &f_r, double theta);

} // namespace fitmat::synth
