// df::simple_glossy_bsdf: Ashikhmin-Shirley Phong half-vector lobe with V-cavity masking
// (libbsdf; ../shared/MDL.md), in retro-reflection (h = k, k.h = 1):
//   f = tint min(1, 2 cos^2 theta) (n + 1) cos^(n - 3) theta / (8 pi),  n = 2 / r^2.
// | parameter | unit | range     | meaning |
// | tint      | -    | 0..1      | value, clamped |
// | roughness | -    | 0.01..1   | r; exponent n = 2/r^2 |
// Split form (fm/bsdf/terms.h): k0 = tint (n + 1)/(8 pi), k1 = (n - 3)/2;
// f = k0 gm exp(k1 l1m), cos^(n-3) taken as exp((n-3)/2 ln cos^2) from sin^2 without
// cancellation.
#ifndef FM_BSDF_SIMPLE_GLOSSY_H
#define FM_BSDF_SIMPLE_GLOSSY_H
FM_INLINE BsdfConsts simple_glossy_consts(float tint, float roughness) {
    float r = max(roughness, 1e-3f);
    float n = 2.0f / (r * r);
    BsdfConsts c;
    c.k0 = clamp(tint, 0.0f, 1.0f) * (n + 1.0f) / (8.0f * FM_PI);
    c.k1 = (n - 3.0f) * 0.5f;
    c.k2 = 0.0f;
    return c;
}
FM_INLINE float simple_glossy_eval(BsdfConsts k, SubrayTerms t) { return k.k0 * t.gm * fm_exp(k.k1 * t.l1m); }
FM_INLINE float retro_simple_glossy(float tint, float roughness, float c, float s2) {
    return simple_glossy_eval(simple_glossy_consts(tint, roughness), subray_terms(c, s2));
}
#endif
