// The forward model's BSDFs in two halves: per-parameter constants, computed
// once per parameter set, and an evaluation that reads per-sub-ray terms, which depend
// only on the geometry and so are computed once per layout (CPU) or per invocation
// (shaders). retro_<family>(tint, roughness, c, s2) composes the two halves and is the
// reference form each family's header documents.
#ifndef FM_BSDF_TERMS_H
#define FM_BSDF_TERMS_H

// What the families read of a sub-ray's incidence angle theta (all dimensionless).
struct SubrayTerms {
    float s2;    // sin^2(theta)
    float st;    // sin(theta) tan(theta) = s2 / max(c, 1e-6)
    float c2;    // max(cos^2(theta), 1e-12)
    float t2;    // tan^2(theta) = s2 / c2
    float rt;    // 1 / sqrt(max(t2, 1e-12)) = cot(theta)
    float gm;    // min(1, 2 cos^2(theta)): simple_glossy's V-cavity masking
    float l1m;   // ln cos^2(theta): ln(1 - s2) near normal, 2 ln c near grazing (no cancellation in either)
    float pad;
};

FM_INLINE SubrayTerms subray_terms(float c, float s2) {
    SubrayTerms t;
    t.s2 = s2;
    t.st = s2 / max(c, 1e-6f);
    t.c2 = max(c * c, 1e-12f);
    t.t2 = s2 / t.c2;
    t.rt = 1.0f / sqrt(max(t.t2, 1e-12f));
    t.gm = min(1.0f, 2.0f * c * c);
    // A steep lobe raises cos^2 to a power (n - 3)/2 in the hundreds, so its relative
    // error is amplified as much: 1 - s2 cancels near grazing, ln c near normal.
    t.l1m = s2 < 0.5f ? fm_log1m(s2) : 2.0f * fm_log(max(c, 1e-30f));
    t.pad = 0.0f;
    return t;
}

// A family's constants for one (tint, roughness); each header says what k0..k2 hold.
struct BsdfConsts {
    float k0;
    float k1;
    float k2;
};

#endif
