// Shared by GLSL (shaders/*.comp) and C++ (lib/fitmat/engine/kernel.h): one source of the
// forward model's arithmetic, so the Vulkan and CPU backends evaluate the same physics.
// Written in the common subset of both languages: float literals carry 'f', functions
// are FM_INLINE, vectors are GLSL's or glm's (which mirrors GLSL), no references.
#ifndef FM_COMMON_H
#define FM_COMMON_H

#ifdef __cplusplus
#define FM_INLINE inline __attribute__((always_inline))
#define FM_FLOAT_AS_INT(x) std::bit_cast<int>(x)
#define FM_INT_AS_FLOAT(x) std::bit_cast<float>(x)
#else
#define FM_INLINE
#define FM_FLOAT_AS_INT(x) floatBitsToInt(x)
#define FM_INT_AS_FLOAT(x) intBitsToFloat(x)
#endif

const float FM_PI = 3.14159265358979f;
const uint FM_NO_CELL = 0xffffffffu;

// e^x, the same on every backend (GLSL's exp may err by 3 + 2|x| ulp, and a vector loop
// that calls a library exp spills its registers around each call): x = n ln2 + r,
// |r| <= ln2/2, ln2 in two parts (Cody & Waite; Cephes expf's constants), e^r by its
// Taylor series to r^7 (truncation < 6e-9), times 2^n built from the exponent bits.
// x is clamped to [-87, 88]: below -87 it returns e^-87 = 1.6e-38, never a denormal
// (which GPUs flush), and without a branch, so that vector loops stay vectorised.
FM_INLINE float fm_exp(float x) {
    float xc = clamp(x, -87.0f, 88.0f);
    float y = xc * 1.44269504f;
    float n = float(int(y + (y < 0.0f ? -0.5f : 0.5f)));  // round to nearest, without floor (a libm call in baseline x86-64)
    float r = xc - n * 0.693359375f;
    r = r + n * 2.12194440e-4f;
    float p = 1.0f + r * (1.0f + r * (0.5f + r * (0.166666667f + r * (0.0416666667f + r * (0.00833333333f + r * (0.00138888889f + r * 0.000198412698f))))));
    float scale = FM_INT_AS_FLOAT((int(n) + 127) << 23);
    return p * scale;
}

// cos x and sin x for 0 <= x <= pi/2 (incidence angles), the same on every backend
// (Vulkan allows GPUs an absolute error of 2^-11 for its own): Taylor series in x^2 to
// x^14 and x^15 (truncation < 7e-11).
FM_INLINE float fm_cos(float x) {
    float z = x * x;
    return 1.0f + z * (-0.5f + z * (4.16666667e-2f + z * (-1.38888889e-3f + z * (2.48015873e-5f + z * (-2.75573192e-7f + z * (2.08767570e-9f + z * -1.14707456e-11f))))));
}
FM_INLINE float fm_sin(float x) {
    float z = x * x;
    return x * (1.0f + z * (-0.166666667f + z * (8.33333333e-3f + z * (-1.98412698e-4f + z * (2.75573192e-6f + z * (-2.50521084e-8f + z * (1.60590438e-10f + z * -7.64716373e-13f)))))));
}

// cos and sin of an angle in degrees, 0..90, each to float precision relative to its own
// value: beyond 45 deg from the complement, whose 90 - deg is exact in float, so that
// cos near grazing (what GGX and 1/R^2 cos divide by) does not lose digits.
FM_INLINE float fm_cos_deg(float deg) {
    return deg <= 45.0f ? fm_cos(deg * (FM_PI / 180.0f)) : fm_sin((90.0f - deg) * (FM_PI / 180.0f));
}
FM_INLINE float fm_sin_deg(float deg) {
    return deg <= 45.0f ? fm_sin(deg * (FM_PI / 180.0f)) : fm_cos((90.0f - deg) * (FM_PI / 180.0f));
}

// Standard normal CDF. The tail is computed directly as 0.5 erfc(|x|/sqrt 2), with erfc
// by Abramowitz & Stegun 7.1.26 (|error| < 1.5e-7), so that small probabilities keep
// their relative precision; written out because GLSL has no erf.
FM_INLINE float fm_phi(float x) {
    float a = abs(x) * 0.70710678f;
    float t = 1.0f / (1.0f + 0.3275911f * a);
    float q = 0.5f * ((((1.061405429f * t - 1.453152027f) * t + 1.421413741f) * t - 0.284496736f) * t + 0.254829592f) * t * fm_exp(-a * a);
    return x < 0.0f ? q : 1.0f - q;
}

// atan(y / x) for y, x >= 0, in rad. Vulkan allows GPUs 4096 ulp for atan; this one is
// the same on every backend: reduce to |z| <= tan(15 deg) (z -> (z - 1/sqrt3)/(1 + z/sqrt3)
// adds 30 deg), then the Taylor series to z^11 (truncation < 3e-9).
FM_INLINE float fm_atan_pos(float y, float x) {
    bool swap = y > x;
    float z = swap ? x / max(y, 1e-30f) : y / max(x, 1e-30f);
    float offset = 0.0f;
    if (z > 0.26794919f) {
        z = (z - 0.57735027f) / (1.0f + 0.57735027f * z);
        offset = 0.52359878f;
    }
    float z2 = z * z;
    float a = offset + z * (1.0f + z2 * (-0.33333333f + z2 * (0.2f + z2 * (-0.14285714f + z2 * (0.11111111f - z2 * 0.09090909f)))));
    return swap ? 1.57079633f - a : a;
}

// Natural log of a positive normal float, the same on every backend (Vulkan allows GPUs
// 3 ulp; the digits law d = ln(P/scale)/ln(base) multiplies log's error by 237).
// x = m 2^e with m in [sqrt(1/2), sqrt 2); ln m = 2 atanh(s), s = (m - 1)/(m + 1),
// |s| < 0.172, series to s^9 (truncation < 4e-10).
FM_INLINE float fm_log(float x) {
    int bits = FM_FLOAT_AS_INT(x);
    int e = ((bits >> 23) & 255) - 127;
    float m = FM_INT_AS_FLOAT((bits & 8388607) | 1065353216);  // mantissa in [1, 2)
    if (m > 1.41421356f) {
        m *= 0.5f;
        e += 1;
    }
    float s = (m - 1.0f) / (m + 1.0f);
    float s2 = s * s;
    float lm = 2.0f * s * (1.0f + s2 * (0.33333333f + s2 * (0.2f + s2 * (0.14285714f + s2 * 0.11111111f))));
    return lm + float(e) * 0.69314718f;
}

// ln(1 - x) for 0 <= x < 1, accurate for small x (series below 0.01: 5 terms, error < 2e-11).
FM_INLINE float fm_log1m(float x) {
    if (x < 0.01f) return -x * (1.0f + x * (0.5f + x * (0.33333333f + x * (0.25f + x * 0.2f))));
    return fm_log(1.0f - x);
}


#endif
