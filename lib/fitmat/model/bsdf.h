// The base BSDF families of ../shared/MDL.md, by name: what the CLI, fit.json and the
// MDL exporter call them. Formulas live in shaders/fm/bsdf/, one file per family.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace fitmat {

struct BsdfFamily {
    std::uint32_t id;         // kernel::FM_* id
    std::string name;         // fitmat's name
    std::string mdl;          // the MDL function
    bool glossy;
    double roughness_min, roughness_max;
};

const std::vector<BsdfFamily> &bsdf_families();
// Throws fitmat::Error listing the known names.
const BsdfFamily &bsdf_family(const std::string &name);
const BsdfFamily &bsdf_family(std::uint32_t id);

} // namespace fitmat
