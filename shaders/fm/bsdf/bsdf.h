// Dispatch over the BSDF families by id (fm/types.h). Adding a family: one file in
// fm/bsdf/, one case here, one registration line in lib/model/bsdf.cpp.
#ifndef FM_BSDF_H
#define FM_BSDF_H
#include "diffuse_classic.h"
#include "diffuse_fujii.h"
#include "simple_glossy.h"
#include "ggx_smith.h"
#include "beckmann_smith.h"

FM_INLINE float retro_bsdf(uint family, float tint, float roughness, float c, float s2) {
    if (family == FM_DIFFUSE_CLASSIC) return retro_diffuse_classic(tint, roughness, c, s2);
    if (family == FM_DIFFUSE_FUJII) return retro_diffuse_fujii(tint, roughness, c, s2);
    if (family == FM_SIMPLE_GLOSSY) return retro_simple_glossy(tint, roughness, c, s2);
    if (family == FM_GGX_SMITH) return retro_ggx_smith(tint, roughness, c, s2);
    if (family == FM_BECKMANN_SMITH) return retro_beckmann_smith(tint, roughness, c, s2);
    return 0.0f;
}
#endif
