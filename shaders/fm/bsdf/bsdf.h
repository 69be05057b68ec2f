// Dispatch over the BSDF families by id (fm/types.h). Adding a family: one file in
// fm/bsdf/ (its consts, eval and retro_ forms), one case in each function here, one
// registration line in lib/fitmat/model/bsdf.cpp.
#ifndef FM_BSDF_H
#define FM_BSDF_H
#include "terms.h"
#include "diffuse_classic.h"
#include "diffuse_fujii.h"
#include "simple_glossy.h"
#include "ggx_smith.h"
#include "beckmann_smith.h"

FM_INLINE BsdfConsts bsdf_consts(uint family, float tint, float roughness) {
    if (family == FM_DIFFUSE_CLASSIC) return diffuse_classic_consts(tint, roughness);
    if (family == FM_DIFFUSE_FUJII) return diffuse_fujii_consts(tint, roughness);
    if (family == FM_SIMPLE_GLOSSY) return simple_glossy_consts(tint, roughness);
    if (family == FM_GGX_SMITH) return ggx_smith_consts(tint, roughness);
    if (family == FM_BECKMANN_SMITH) return beckmann_smith_consts(tint, roughness);
    BsdfConsts none;
    none.k0 = 0.0f;
    none.k1 = 0.0f;
    none.k2 = 0.0f;
    return none;
}

FM_INLINE float bsdf_eval(uint family, BsdfConsts k, SubrayTerms t) {
    if (family == FM_DIFFUSE_CLASSIC) return diffuse_classic_eval(k, t);
    if (family == FM_DIFFUSE_FUJII) return diffuse_fujii_eval(k, t);
    if (family == FM_SIMPLE_GLOSSY) return simple_glossy_eval(k, t);
    if (family == FM_GGX_SMITH) return ggx_smith_eval(k, t);
    if (family == FM_BECKMANN_SMITH) return beckmann_smith_eval(k, t);
    return 0.0f;
}

FM_INLINE float retro_bsdf(uint family, float tint, float roughness, float c, float s2) {
    return bsdf_eval(family, bsdf_consts(family, tint, roughness), subray_terms(c, s2));
}
#endif
