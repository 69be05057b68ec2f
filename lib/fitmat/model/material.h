// A fitted material: its base (a body of one family, an optional lobe, per-cell albedo
// scales) and its measured factors, as `fitmat fit` produces it, `fitmat simulate` and
// fm_material_evaluate evaluate it, and export/ writes and reads it as a folder.
#pragma once

#include <fitmat/engine/engine.h>

#include <nlohmann/json.hpp>

#include <cstdint>
#include <string>
#include <vector>

namespace fitmat {

// How the factor textures are stored (../shared/MDL.md): u8 and u16 PNG stop at 1.0,
// float EXR holds factors above 1.
enum class Encoding { u8, u16, floating };
Encoding parse_encoding(const std::string &name);   // "u8", "u16", "float"
std::string encoding_name(Encoding e);

// A base with the sample's physical shape (fitted by diagnose/physical_base.h): the body's family,
// tint and roughness, and a glossy lobe beside it (lobe_family FM_NO_LOBE: none).
struct PhysicalBase {
    std::uint32_t family = kernel::FM_DIFFUSE_FUJII;
    double value = 1, roughness = 0;
    std::uint32_t lobe_family = kernel::FM_NO_LOBE;
    double lobe_weight = 0, lobe_roughness = 0;
    // A second lobe of lobe_family beside the first (weight 0: none): a sharp spike beside
    // a broad sheen over a diffuse body.
    double lobe2_weight = 0, lobe2_roughness = 0;
    std::string from;
};

// f(theta) at cell c = factor_c(theta) (body(value, roughness) + lobe(lobe_weight,
// lobe_roughness) + lobe(lobe2_weight, lobe2_roughness)), each term its family's retro form
// (shaders/fm/bsdf, libbsdf). With a lobe
// or per-cell scales the module writes each cell's base as a df::normalized_mix of tint-1
// components weighted cell_scale_c * value and cell_scale_c * lobe_weight (a plain sum while
// the weights add up to at most 1, ../shared/MDL.md "A base of more than one lobe"), and the
// cell's texture holds factor_c / cell_scale_c: the residual, close to 1.
struct Material {
    std::string name;                 // the sample's free-text name
    int grid = 16;                    // N: the texture coordinates' N x N cells
    std::uint32_t family = kernel::FM_DIFFUSE_FUJII;
    float value = 1, roughness = 0;
    // A glossy lobe beside the body: FM_NO_LOBE for the paper's single base.
    std::uint32_t lobe_family = kernel::FM_NO_LOBE;
    float lobe_weight = 0, lobe_roughness = 0;
    // A second lobe of lobe_family beside the first (weight 0: none; only beside a first).
    float lobe2_weight = 0, lobe2_roughness = 0;
    // Per cell (row-major, v rows by u columns): the mix weights' scale, the cell's albedo
    // relative to `value`. Empty for the paper's single base (every cell 1, no mix).
    std::vector<float> cell_scale;
    Encoding encoding = Encoding::u8;
    FactorTable factors;              // the whole multiplier per cell: cell_scale x texture (decoded)
    nlohmann::json metadata = nlohmann::json::object();  // metrics, corrections, provenance

    bool has_lobe() const { return lobe_family != kernel::FM_NO_LOBE && lobe_weight > 0; }
    bool has_second_lobe() const { return has_lobe() && lobe2_weight > 0; }
    bool is_mix() const { return has_lobe() || !cell_scale.empty(); }
    float scale_of(int cell) const { return cell_scale.empty() ? 1.0f : cell_scale[std::size_t(cell)]; }
};

// The engine's parameter set of a material's base (body and lobes; no sensor limits).
ParamSet material_base(const Material &m);

} // namespace fitmat
