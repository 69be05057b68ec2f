// df::microfacet_beckmann_smith_bsdf: Beckmann distribution, Smith masking with Walter's
// rational fit of G1 (libbsdf; ../shared/MDL.md; Walter et al. 2007 eq. 27), retro:
//   f = tint G1^2 D / (4 cos^2 theta),  D = exp(-tan^2/a^2) / (pi a^2 cos^4),
//   G1 = (3.535 b + 2.181 b^2) / (1 + 2.276 b + 2.577 b^2) for b = 1/(a tan) < 1.6, else 1.
// | parameter | unit | range    | meaning |
// | tint      | -    | 0..1     | value, clamped |
// | roughness | -    | 0.001..1 | alpha |
#ifndef FM_BSDF_BECKMANN_SMITH_H
#define FM_BSDF_BECKMANN_SMITH_H
FM_INLINE float retro_beckmann_smith(float tint, float roughness, float c, float s2) {
    float a = max(roughness, 1e-3f);
    float a2 = a * a;
    float c2 = max(c * c, 1e-12f);
    float t2 = s2 / c2;
    float D = exp(-t2 / a2) / (FM_PI * a2 * c2 * c2);
    float b = 1.0f / (a * sqrt(max(t2, 1e-12f)));
    float G1 = b < 1.6f ? (3.535f * b + 2.181f * b * b) / (1.0f + 2.276f * b + 2.577f * b * b) : 1.0f;
    return clamp(tint, 0.0f, 1.0f) * G1 * G1 * D / (4.0f * c2);
}
#endif
