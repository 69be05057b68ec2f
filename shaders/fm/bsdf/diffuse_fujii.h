// df::diffuse_reflection_bsdf, libbsdf SDK 2024.1 and later: Fujii's improved Oren-Nayar
// (../shared/MDL.md), in retro-reflection:
//   f = tint/pi (1 + s sin(theta) tan(theta)) / (1 + 0.28779 s),  s = clamp(roughness, 0, 1).
// | parameter | unit | range | meaning |
// | tint      | -    | 0..1  | value, clamped |
// | roughness | -    | 0..1  | sigma, clamped |
#ifndef FM_BSDF_DIFFUSE_FUJII_H
#define FM_BSDF_DIFFUSE_FUJII_H
FM_INLINE float retro_diffuse_fujii(float tint, float roughness, float c, float s2) {
    float s = clamp(roughness, 0.0f, 1.0f);
    float st = s2 / max(c, 1e-6f);
    return clamp(tint, 0.0f, 1.0f) / FM_PI * (1.0f + s * st) / (1.0f + 0.28779f * s);
}
#endif
