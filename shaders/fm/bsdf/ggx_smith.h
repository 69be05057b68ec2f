// df::microfacet_ggx_smith_bsdf: GGX distribution, separable Smith masking (libbsdf;
// ../shared/MDL.md), in retro-reflection:
//   f = tint G1^2 D / (4 cos^2 theta),  D = a^2 / (pi (a^2 cos^2 + sin^2)^2),
//   G1 = 2 / (1 + sqrt(1 + a^2 tan^2 theta)),  a = roughness.
// | parameter | unit | range    | meaning |
// | tint      | -    | 0..1     | value, clamped |
// | roughness | -    | 0.001..1 | alpha |
// Split form (fm/bsdf/terms.h): k0 = tint a^2/pi, k1 = a^2; with den = a^2 c2 + s2 and
// q = sqrt(1 + a^2 t2), f = k0 / ((1 + q)^2 den^2 c2), the same expression multiplied out.
#ifndef FM_BSDF_GGX_SMITH_H
#define FM_BSDF_GGX_SMITH_H
FM_INLINE BsdfConsts ggx_smith_consts(float tint, float roughness) {
    float a2 = max(roughness * roughness, 1e-6f);
    BsdfConsts c;
    c.k0 = clamp(tint, 0.0f, 1.0f) * a2 / FM_PI;
    c.k1 = a2;
    c.k2 = 0.0f;
    return c;
}
FM_INLINE float ggx_smith_eval(BsdfConsts k, SubrayTerms t) {
    float den = k.k1 * t.c2 + t.s2;
    float u = (1.0f + sqrt(1.0f + k.k1 * t.t2)) * den;
    return k.k0 / (u * u * t.c2);
}
FM_INLINE float retro_ggx_smith(float tint, float roughness, float c, float s2) {
    return ggx_smith_eval(ggx_smith_consts(tint, roughness), subray_terms(c, s2));
}
#endif
