// df::diffuse_reflection_bsdf, libbsdf up to SDK 2024.0: classic Oren-Nayar
// (libbsdf_utilities.h; ../shared/MDL.md), in retro-reflection:
//   f = tint/pi (A + B sin(theta) tan(theta)),  A = 1 - s^2/(2 s^2 + 0.66),
//   B = 0.45 s^2/(s^2 + 0.09),  s = roughness.
// | parameter | unit | range | meaning |
// | tint      | -    | 0..1  | value, clamped |
// | roughness | -    | 0..1  | sigma |
// f in 1/sr; c = cos(theta), s2 = sin^2(theta) (passed apart: 1 - c^2 cancels near 0).
// Split form (fm/bsdf/terms.h): k0 = tint A/pi, k1 = tint B/pi; f = k0 + k1 st.
#ifndef FM_BSDF_DIFFUSE_CLASSIC_H
#define FM_BSDF_DIFFUSE_CLASSIC_H
FM_INLINE BsdfConsts diffuse_classic_consts(float tint, float roughness) {
    float r2 = roughness * roughness;
    float A = 1.0f - r2 / (2.0f * r2 + 0.66f);
    float B = 0.45f * r2 / (r2 + 0.09f);
    float k = clamp(tint, 0.0f, 1.0f) / FM_PI;
    BsdfConsts c;
    c.k0 = k * A;
    c.k1 = k * B;
    c.k2 = 0.0f;
    return c;
}
FM_INLINE float diffuse_classic_eval(BsdfConsts k, SubrayTerms t) { return k.k0 + k.k1 * t.st; }
FM_INLINE float retro_diffuse_classic(float tint, float roughness, float c, float s2) {
    return diffuse_classic_eval(diffuse_classic_consts(tint, roughness), subray_terms(c, s2));
}
#endif
