// df::diffuse_reflection_bsdf, libbsdf SDK 2024.1 and later: Fujii's improved Oren-Nayar
// (../shared/MDL.md), in retro-reflection:
//   f = tint/pi (1 + s sin(theta) tan(theta)) / (1 + 0.28779 s),  s = clamp(roughness, 0, 1).
// | parameter | unit | range | meaning |
// | tint      | -    | 0..1  | value, clamped |
// | roughness | -    | 0..1  | sigma, clamped |
// Split form (fm/bsdf/terms.h): k0 = tint/(pi (1 + 0.28779 s)), k1 = k0 s; f = k0 + k1 st.
#ifndef FM_BSDF_DIFFUSE_FUJII_H
#define FM_BSDF_DIFFUSE_FUJII_H
FM_INLINE BsdfConsts diffuse_fujii_consts(float tint, float roughness) {
    float s = clamp(roughness, 0.0f, 1.0f);
    BsdfConsts c;
    c.k0 = clamp(tint, 0.0f, 1.0f) / (FM_PI * (1.0f + 0.28779f * s));
    c.k1 = c.k0 * s;
    c.k2 = 0.0f;
    return c;
}
FM_INLINE float diffuse_fujii_eval(BsdfConsts k, SubrayTerms t) { return k.k0 + k.k1 * t.st; }
FM_INLINE float retro_diffuse_fujii(float tint, float roughness, float c, float s2) {
    return diffuse_fujii_eval(diffuse_fujii_consts(tint, roughness), subray_terms(c, s2));
}
#endif
