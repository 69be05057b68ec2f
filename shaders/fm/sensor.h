// The receiver: from the expected power of a beam to what the grids see of it.
//   digits  d = (ln P - ln scale) / ln base            (paper eq. 1, inverted)
//   saturation: d > ceiling is recorded as the ceiling (detection sees the true d)
//   detection: with a hard threshold (sigma = 0) the return exists iff d >= threshold.
//     With noise (threshold noise and speckle, sigma digits in all) the return exists
//     with probability Phi((d - thr)/sigma), and the survivors' mean power is biased
//     high: E[P s 1{det}] = P Phi((d - thr + shift)/sigma), shift = lambda sigma_s^2
//     (a Gaussian tilt of the log-normal speckle, lambda = ln base).
// Returns (expected power x probability, probability); the grids divide the weighted
// sums of the two.
#ifndef FM_SENSOR_H
#define FM_SENSOR_H

struct Return {
    float power;   // W, times the detection probability
    float prob;    // detection probability (expected returns)
};

// The reading of a power, digits (paper eq. 1 inverted).
FM_INLINE float digits_of(SensorLaw law, float power) { return (fm_log(power) - law.log_scale) / law.log_base; }

// The receiver's limits of a parameter set as powers, W: the threshold and the ceiling
// (eq. 1 applied to their digits). Computed once per parameter set, they spare the
// hard-threshold path a log per beam.
struct Limits {
    float threshold_power;
    float ceiling_power;
};

FM_INLINE Limits sensor_limits(ParamSet ps, SensorLaw law) {
    Limits l;
    l.threshold_power = exp(law.log_scale + max(ps.threshold_digits, -80.0f / law.log_base) * law.log_base);
    l.ceiling_power = exp(law.log_scale + min(ps.ceiling_digits, 80.0f / law.log_base) * law.log_base);
    return l;
}

// The mean recorded power of returns of expected power P under the ceiling C: with
// log-normal speckle of log-sd s (mean 1), E[min(P s, C)] =
//   P Phi((ln(C/P) - s^2/2) / s) + C Phi(-(ln(C/P) + s^2/2) / s),
// so a mean near the ceiling is clipped in part. s^2 = speckle_shift_digits ln(base)
// (the shift is s^2 / ln base, see above); without speckle, min(P, C).
FM_INLINE float speckle_clipped_mean(float s2, Limits l, float power) {
    float s = sqrt(s2);
    float lr = fm_log(l.ceiling_power) - fm_log(power);
    return power * fm_phi((lr - 0.5f * s2) / s) + l.ceiling_power * fm_phi(-(lr + 0.5f * s2) / s);
}

// The detection probability of a reading d with a noisy threshold, and the survivors'
// mean power (see the top of this file), before the 1e-12 cut.
FM_INLINE Return noisy_return(ParamSet ps, float d, float mean) {
    Return r;
    r.prob = fm_phi((d - ps.threshold_digits) / ps.threshold_sigma_digits);
    r.power = mean * fm_phi((d - ps.threshold_digits + ps.speckle_shift_digits) / ps.threshold_sigma_digits);
    return r;
}

// The receiver, twice. A GPU skips work by branching (GLSL's ?: evaluates one side only).
// The C++ kernels run one set over many beams in a vector loop, which GCC vectorises only
// without branches: there every term is evaluated and the result selected (a zero power
// is evaluated at the threshold power and discarded); whether a block has speckle is a
// compile-time constant there, so the speckle terms cost nothing without it. `clips`
// false takes min(P, C) for the clipped mean even with speckle: the caller passes it for
// beams far enough below the ceiling (speckle_clip_floor) that the two agree in float.
#ifdef __cplusplus
FM_INLINE float clipped_mean(ParamSet ps, SensorLaw law, Limits l, float power, bool clips = true) {
    // s2 unconditionally, the choice last: with `clips && speckle > 0` inside the select's
    // argument GCC left the loop over beams scalar.
    float s2 = ps.speckle_shift_digits * law.log_base;
    float m = speckle_clipped_mean(s2 > 0.0f ? s2 : 1.0f, l, power);
    return clips && s2 > 0.0f ? m : min(power, l.ceiling_power);
}

// The power below which speckle's clipped mean is the power to float precision: with
// x = (ln(C/P) - s^2/2)/s >= 6, P Phi(x) falls short of P by Phi(-6) = 1e-9 of P, and the
// second term C Phi(-(ln(C/P) + s^2/2)/s) = P phi(x)/x' (the log-normal identity
// e^lr phi(x + s) = phi(x)) is below phi(6)/6 = 1e-9 of P; a float holds 6e-8.
FM_INLINE float speckle_clip_floor(ParamSet ps, SensorLaw law, Limits l) {
    float s2 = ps.speckle_shift_digits * law.log_base;
    return s2 > 0.0f ? l.ceiling_power * fm_exp(-(6.0f * sqrt(s2) + 0.5f * s2)) : l.ceiling_power;
}

FM_INLINE Return sensor_hard(ParamSet ps, SensorLaw law, Limits l, float power, bool clips = true) {
    bool seen = power > 0.0f && power >= l.threshold_power;
    float mean = clipped_mean(ps, law, l, power, clips);
    Return r;
    r.prob = seen ? 1.0f : 0.0f;
    r.power = seen ? mean : 0.0f;
    return r;
}

FM_INLINE Return sensor_noisy(ParamSet ps, SensorLaw law, Limits l, float power, bool clips = true) {
    bool positive = power > 0.0f;
    float p = positive ? power : l.threshold_power;
    Return r = noisy_return(ps, digits_of(law, p), clipped_mean(ps, law, l, p, clips));
    // Below 1e-12 a return is as good as lost; cutting there also keeps GPUs that
    // flush denormals and CPUs that do not in agreement.
    bool kept = positive && r.prob >= 1e-12f;
    r.prob = kept ? r.prob : 0.0f;
    r.power = kept ? r.power : 0.0f;
    return r;
}
#else
FM_INLINE float clipped_mean(ParamSet ps, SensorLaw law, Limits l, float power) {
    if (!(ps.speckle_shift_digits > 0.0f)) return min(power, l.ceiling_power);
    return speckle_clipped_mean(ps.speckle_shift_digits * law.log_base, l, power);
}

// A hard threshold: the return exists iff d >= threshold, i.e. power >= threshold power;
// what is recorded saturates at the ceiling (detection sees the true reading).
FM_INLINE Return sensor_hard(ParamSet ps, SensorLaw law, Limits l, float power) {
    Return r;
    bool seen = power > 0.0f && power >= l.threshold_power;
    r.prob = seen ? 1.0f : 0.0f;
    r.power = seen ? clipped_mean(ps, law, l, power) : 0.0f;
    return r;
}

// A noisy threshold (sigma > 0).
FM_INLINE Return sensor_noisy(ParamSet ps, SensorLaw law, Limits l, float power) {
    Return r;
    r.power = 0.0f;
    r.prob = 0.0f;
    if (!(power > 0.0f)) return r;
    r = noisy_return(ps, digits_of(law, power), clipped_mean(ps, law, l, power));
    // Below 1e-12 a return is as good as lost (see the C++ twin above).
    if (r.prob < 1e-12f) {
        r.prob = 0.0f;
        r.power = 0.0f;
    }
    return r;
}
#endif

FM_INLINE Return sensor_response(ParamSet ps, SensorLaw law, Limits l, float power) {
    if (ps.threshold_sigma_digits > 0.0f) return sensor_noisy(ps, law, l, power);
    return sensor_hard(ps, law, l, power);
}

// The measured-factor texel pair of an incidence angle (../shared/MDL.md): v = theta/90,
// texel centres at (j + 0.5)/H, bilinear between rows j0 and j1 with weight t on j1,
// clamped at the edges.
struct TexelPair {
    uint j0;
    uint j1;
    float t;
};

FM_INLINE TexelPair texel_pair(float theta_deg, uint rows) {
    float y = theta_deg / 90.0f * float(rows) - 0.5f;
    float f = floor(y);
    TexelPair p;
    p.t = y - f;
    int j = int(f);
    int last = int(rows) - 1;
    p.j0 = uint(clamp(j, 0, last));
    p.j1 = uint(clamp(j + 1, 0, last));
    if (j < 0) p.t = 0.0f;
    if (j >= last) p.t = 0.0f;
    return p;
}

#endif
