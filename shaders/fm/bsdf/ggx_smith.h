// df::microfacet_ggx_smith_bsdf: GGX distribution, separable Smith masking (libbsdf;
// ../shared/MDL.md), in retro-reflection:
//   f = tint G1^2 D / (4 cos^2 theta),  D = a^2 / (pi (a^2 cos^2 + sin^2)^2),
//   G1 = 2 / (1 + sqrt(1 + a^2 tan^2 theta)),  a = roughness.
// | parameter | unit | range    | meaning |
// | tint      | -    | 0..1     | value, clamped |
// | roughness | -    | 0.001..1 | alpha |
#ifndef FM_BSDF_GGX_SMITH_H
#define FM_BSDF_GGX_SMITH_H
FM_INLINE float retro_ggx_smith(float tint, float roughness, float c, float s2) {
    float a2 = max(roughness * roughness, 1e-6f);
    float c2 = max(c * c, 1e-12f);
    float den = a2 * c2 + s2;
    float D = a2 / (FM_PI * den * den);
    float G1 = 2.0f / (1.0f + sqrt(1.0f + a2 * s2 / c2));
    return clamp(tint, 0.0f, 1.0f) * G1 * G1 * D / (4.0f * c2);
}
#endif
