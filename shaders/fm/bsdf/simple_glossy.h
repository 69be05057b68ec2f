// df::simple_glossy_bsdf: Ashikhmin-Shirley Phong half-vector lobe with V-cavity masking
// (libbsdf; ../shared/MDL.md), in retro-reflection (h = k, k.h = 1):
//   f = tint min(1, 2 cos^2 theta) (n + 1) cos^(n - 3) theta / (8 pi),  n = 2 / r^2.
// | parameter | unit | range     | meaning |
// | tint      | -    | 0..1      | value, clamped |
// | roughness | -    | 0.01..1   | r; exponent n = 2/r^2 |
#ifndef FM_BSDF_SIMPLE_GLOSSY_H
#define FM_BSDF_SIMPLE_GLOSSY_H
FM_INLINE float retro_simple_glossy(float tint, float roughness, float c, float s2) {
    float r = max(roughness, 1e-3f);
    float n = 2.0f / (r * r);
    float lobe = exp((n - 3.0f) * 0.5f * fm_log1m(s2));  // cos^(n-3), from sin^2 without cancellation
    return clamp(tint, 0.0f, 1.0f) * min(1.0f, 2.0f * c * c) * (n + 1.0f) * lobe / (8.0f * FM_PI);
}
#endif
