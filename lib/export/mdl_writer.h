// A fitted material as a folder: the MDL module of the paper's Listing 1 (a base BSDF,
// then per-cell df::measured_factor components mixed by df::normalized_mix with weights
// from state::texture_coordinate(0)), one factor texture per cell, and material.json
// with everything needed to simulate it again without the original scan.
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/factors.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <string>

namespace fitmat {

// f(theta) at cell c = factor_c(theta) (body(value, roughness) + lobe(lobe_weight,
// lobe_roughness)), each term its family's retro form (shaders/fm/bsdf, libbsdf). With a lobe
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
    // Per cell (row-major, v rows by u columns): the mix weights' scale, the cell's albedo
    // relative to `value`. Empty for the paper's single base (every cell 1, no mix).
    std::vector<float> cell_scale;
    Encoding encoding = Encoding::u8;
    FactorTable factors;              // the whole multiplier per cell: cell_scale x texture (decoded)
    nlohmann::json metadata = nlohmann::json::object();  // metrics, corrections, provenance

    bool has_lobe() const { return lobe_family != kernel::FM_NO_LOBE && lobe_weight > 0; }
    bool is_mix() const { return has_lobe() || !cell_scale.empty(); }
    float scale_of(int cell) const { return cell_scale.empty() ? 1.0f : cell_scale[std::size_t(cell)]; }
};

// The engine's parameter set of a material's base (body and lobe; no sensor limits).
ParamSet material_base(const Material &m);

// The MDL module text. Texture files are named by texture_name().
std::string mdl_module(const Material &m);
std::string texture_name(const Material &m, int i, int j);  // "textures/cell_<i>_<j>.png|exr"

// Writes <dir>/<identifier>.mdl, <dir>/textures/*, <dir>/material.json and any `extra`
// (file name, content) pairs, all atomically.
// `also`, when given, writes further files into the folder before it is committed.
void write_material(const std::filesystem::path &dir, const Material &m,
                    const std::vector<std::pair<std::string, std::string>> &extra = {},
                    const std::function<void(const std::filesystem::path &)> &also = {});
// Reads a folder written by write_material. Throws fitmat::Error naming the file at fault.
Material read_material(const std::filesystem::path &dir);

} // namespace fitmat
