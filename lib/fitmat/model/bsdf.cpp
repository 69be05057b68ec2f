#include <fitmat/model/bsdf.h>
#include <fitmat/core/named.h>
#include <fitmat/core/error.h>
#include <fitmat/engine/kernel.h>

namespace fitmat {

const std::vector<BsdfFamily> &bsdf_families() {
    using namespace kernel;
    static const std::vector<BsdfFamily> families = {
        {FM_DIFFUSE_CLASSIC, "diffuse_classic", "df::diffuse_reflection_bsdf", false, 0.0, 1.0},
        {FM_DIFFUSE_FUJII, "diffuse", "df::diffuse_reflection_bsdf", false, 0.0, 1.0},
        {FM_SIMPLE_GLOSSY, "simple_glossy", "df::simple_glossy_bsdf", true, 0.02, 1.0},
        {FM_GGX_SMITH, "ggx", "df::microfacet_ggx_smith_bsdf", true, 0.01, 1.0},
        {FM_BECKMANN_SMITH, "beckmann", "df::microfacet_beckmann_smith_bsdf", true, 0.01, 1.0},
    };
    return families;
}

const BsdfFamily &bsdf_family(const std::string &name) {
    return find_named(bsdf_families(), name, "BSDF family");
}

const BsdfFamily &bsdf_family(std::uint32_t id) {
    for (const auto &f : bsdf_families())
        if (f.id == id) return f;
    throw Error(ErrorKind::internal, "unknown BSDF family id " + std::to_string(id));
}

} // namespace fitmat
