// df::microfacet_beckmann_smith_bsdf: Beckmann distribution, Smith masking with Walter's
// rational fit of G1 (libbsdf; ../shared/MDL.md; Walter et al. 2007 eq. 27), retro:
//   f = tint G1^2 D / (4 cos^2 theta),  D = exp(-tan^2/a^2) / (pi a^2 cos^4),
//   G1 = (3.535 b + 2.181 b^2) / (1 + 2.276 b + 2.577 b^2) for b = 1/(a tan) < 1.6, else 1.
// | parameter | unit | range    | meaning |
// | tint      | -    | 0..1     | value, clamped |
// | roughness | -    | 0.001..1 | alpha |
// Split form (fm/bsdf/terms.h): k0 = tint/(4 pi a^2), k1 = -1/a^2, k2 = 1/a;
// b = k2 rt, f = k0 G1^2 exp(k1 t2) / c2^3.
#ifndef FM_BSDF_BECKMANN_SMITH_H
#define FM_BSDF_BECKMANN_SMITH_H
FM_INLINE BsdfConsts beckmann_smith_consts(float tint, float roughness) {
    float a = max(roughness, 1e-3f);
    BsdfConsts c;
    c.k0 = clamp(tint, 0.0f, 1.0f) / (4.0f * FM_PI * a * a);
    c.k1 = -1.0f / (a * a);
    c.k2 = 1.0f / a;
    return c;
}
FM_INLINE float beckmann_smith_eval(BsdfConsts k, SubrayTerms t) {
    float b = k.k2 * t.rt;
    float G1 = b < 1.6f ? (3.535f * b + 2.181f * b * b) / (1.0f + 2.276f * b + 2.577f * b * b) : 1.0f;
    return k.k0 * G1 * G1 * fm_exp(k.k1 * t.t2) / (t.c2 * t.c2 * t.c2);
}
FM_INLINE float retro_beckmann_smith(float tint, float roughness, float c, float s2) {
    return beckmann_smith_eval(beckmann_smith_consts(tint, roughness), subray_terms(c, s2));
}
#endif
