// A fitted material as a folder: the MDL module of the paper's Listing 1 (a base BSDF,
// then per-cell df::measured_factor components mixed by df::normalized_mix with weights
// from state::texture_coordinate(0)), one factor texture per cell, and material.json
// with everything needed to simulate it again without the original scan.
#pragma once

#include <fitmat/model/material.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <functional>
#include <string>

namespace fitmat {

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
