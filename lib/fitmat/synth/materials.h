// The synthetic material library of `fitmat synth`: eleven samples shaped like the
// paper's (section 4.1, Fig. 1). Each is written from reflection physics, independently
// of the libbsdf forms the fitter uses:
//   rough diffuse body     Oren & Nayar (1994) V-cavity model, sigma = facet slope spread, rad
//   glossy interface       Trowbridge-Reitz (GGX) distribution, height-correlated Smith
//                          masking-shadowing (Heitz 2014), Fresnel F0 (retro: k.h = 1)
//   cellular walls         floor fraction lit and seen, 1 - aspect * tan(theta), for square
//                          cells of depth/width `aspect` (monostatic: lit = seen)
// and a spatial albedo texture at the scale of the grid cells. Beside them, the 37 real
// measured retro-reflection curves of data/measured_retro_curves.csv (MERL, RGL-EPFL,
// Nielsen; data/README.md), as `measured:SOURCE/NAME`: shapes that no model here shares.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace fitmat::synth {

enum class Pattern { noise, brushed, weave, cells, fingers };

struct Material {
    std::string name, description;
    double albedo = 0.5;          // diffuse reflectance of the body, 0..1
    double sigma = 0.3;           // Oren-Nayar facet slope spread, rad
    double f0 = 0;                // specular reflectance at normal incidence, 0..1
    double alpha = 0.2;           // GGX roughness of the specular interface
    double aspect = 0;            // cell depth / width for self-shadowing, 0 = flat
    Pattern pattern = Pattern::noise;
    double contrast = 0.03;       // relative albedo variation of the texture
    double scale_m = 0.008;       // texture correlation length or period, m
    bool mixture = false;         // true where a single BSDF family cannot describe it
    // A measured shape: f_r(theta) in 1/sr at theta = 0, 1, ..., 89 deg (data/README.md);
    // when set it replaces the analytic body and interface above.
    std::vector<double> curve;
    std::string source;           // where a measured curve comes from
    double curve_scale = 1;       // what the measured curve was multiplied by (measured.cpp)
    // A calibration panel (a flat Lambertian of this reflectance, FORMAT.md): its scans carry
    // sample.reference_reflectance. < 0: not a panel.
    double reference_reflectance = -1;

    // BSDF value in retro-reflection at incidence theta (rad), 1/sr, before texture.
    double retro_bsdf(double theta) const;
};

const std::vector<Material> &library();
// The measured shapes, named "measured:SOURCE/NAME" (data/measured_retro_curves.csv).
const std::vector<Material> &measured_library();
// A material of library(), or of measured_library() by its full name or by
// "measured:NAME" where NAME is unique. Throws fitmat::Error listing the names when
// `name` is unknown.
const Material &find_material(const std::string &name);

// Smooth seeded albedo multiplier (mean 1) of a material's pattern at (u, v) in m.
double texture(const Material &m, std::uint64_t seed, double u, double v);

} // namespace fitmat::synth
