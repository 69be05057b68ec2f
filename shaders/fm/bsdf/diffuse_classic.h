// df::diffuse_reflection_bsdf, libbsdf up to SDK 2024.0: classic Oren-Nayar
// (libbsdf_utilities.h; ../shared/MDL.md), in retro-reflection:
//   f = tint/pi (A + B sin(theta) tan(theta)),  A = 1 - s^2/(2 s^2 + 0.66),
//   B = 0.45 s^2/(s^2 + 0.09),  s = roughness.
// | parameter | unit | range | meaning |
// | tint      | -    | 0..1  | value, clamped |
// | roughness | -    | 0..1  | sigma |
// f in 1/sr; c = cos(theta), s2 = sin^2(theta) (passed apart: 1 - c^2 cancels near 0).
#ifndef FM_BSDF_DIFFUSE_CLASSIC_H
#define FM_BSDF_DIFFUSE_CLASSIC_H
FM_INLINE float retro_diffuse_classic(float tint, float roughness, float c, float s2) {
    float r2 = roughness * roughness;
    float A = 1.0f - r2 / (2.0f * r2 + 0.66f);
    float B = 0.45f * r2 / (r2 + 0.09f);
    float st = s2 / max(c, 1e-6f);                  // sin(theta) tan(theta)
    return clamp(tint, 0.0f, 1.0f) / FM_PI * (A + B * st);
}
#endif
