// Expected return of every active beam for every parameter set of a batch: one
// invocation per (beam, group of `per_invocation` parameter sets). The beam's sub-ray
// hits are read once, turned into the BSDFs' per-sub-ray terms (fm/bsdf/terms.h) and
// reused for the whole group (per-lane storage reads are what a CPU driver is slowest
// at); each parameter set then costs its constants and one eval per sub-ray. The family, the lobe, the noise model, the factor lookup
// and the sub-ray count are specialisation constants: a CPU driver (lavapipe) runs every
// branch it cannot prove uniform.
#version 450
#extension GL_GOOGLE_include_directive : require
layout(local_size_x = 64) in;

#include "fm/common.h"
#include "fm/types.h"
#include "fm/bsdf/bsdf.h"
#include "fm/sensor.h"
#include "fm/trace.h"

layout(constant_id = 0) const uint FAMILY = 0u;
layout(constant_id = 1) const uint LOBE_FAMILY = 0xffffffffu;
layout(constant_id = 2) const bool NOISY = false;
layout(constant_id = 3) const bool FACTORS = false;
layout(constant_id = 4) const uint SUBRAYS = 8u;   // sub-rays per beam (the layout's)
layout(constant_id = 5) const bool RAW = false;    // true: the expected power before the receiver
// Whether the sets have speckle: without it the receiver's clipped mean is min(P, C), and
// the constant lets the compiler drop speckle's terms, which a CPU driver would otherwise
// evaluate for every set (a branch on a uniform-buffer value is not known to be uniform).
layout(constant_id = 6) const bool SPECKLE = true;
// One float a return (constant_id 7), when no set of the batch has a noisy threshold: a
// hard threshold's probability is 1 exactly where the power is above 0, so grid.comp
// derives it, and a CPU driver, which stores lane by lane, stores half as much.
layout(constant_id = 7) const bool SINGLE = false;

// A run of parameter sets of one variant, prepared on the host (their BSDF constants and
// receiver limits), in a uniform buffer: a CPU driver then reads them once per workgroup
// rather than once per lane. 1024 x 48 B, as the host packs it.
layout(std140, binding = 0) uniform Params { PreparedParams params[1024]; };
layout(std430, binding = 1) readonly buffer Hits { SubrayHit hits[]; };
layout(binding = 2) uniform samplerBuffer factors;  // [cell * rows + row], R32F (a texel buffer: see grid.comp)
// [param / 8][beam][param % 8]: (power x prob, prob), or with SINGLE only power x prob. Two
// views of one binding: a pair goes out as one vec2 store (two float stores cost a CPU
// driver nearly twice as much).
layout(std430, binding = 3) writeonly buffer Returns2 { vec2 returns2[]; };
layout(std430, binding = 3) writeonly buffer Returns1 { float returns1[]; };

layout(push_constant) uniform Push {
    uint beams;
    uint subrays;
    uint param_offset;     // first parameter set of this dispatch in the batch
    uint rows;
    SensorLaw law;
    uint param_count;      // parameter sets in this dispatch
    uint per_invocation;   // parameter sets one invocation evaluates
} pc;

void main() {
    uint b = gl_GlobalInvocationID.x;
    if (b >= pc.beams) return;
    // A sub-ray's weight, its received power per unit BSDF times its cell's measured
    // factor at its angle, depends on no parameter set: looked up once for the group.
    float geom[SUBRAYS];
    SubrayTerms terms[SUBRAYS];
    for (uint s = 0u; s < SUBRAYS; ++s) {
        SubrayHit h = hits[b * SUBRAYS + s];
        bool hit = h.cell != FM_NO_CELL;
        geom[s] = hit ? h.geometry : 0.0f;
        terms[s] = subray_terms(h.cos_theta, h.sin2_theta);
        if (FACTORS && hit) {
            TexelPair tp = texel_pair(incidence_deg(h.cos_theta, h.sin2_theta), pc.rows);
            uint col = h.cell * pc.rows;
            geom[s] *= texelFetch(factors, int(col + tp.j0)).x * (1.0f - tp.t) + texelFetch(factors, int(col + tp.j1)).x * tp.t;
        }
    }
    uint first = gl_WorkGroupID.y * pc.per_invocation;
    uint last = min(first + pc.per_invocation, pc.param_count);
    for (uint q = first; q < last; ++q) {
        PreparedParams pp = params[q];  // uniform across the workgroup
        BsdfConsts base, lobe;
        base.k0 = pp.base_k0;
        base.k1 = pp.base_k1;
        base.k2 = pp.base_k2;
        lobe.k0 = pp.lobe_k0;
        lobe.k1 = pp.lobe_k1;
        lobe.k2 = pp.lobe_k2;
        Limits lim;
        lim.threshold_power = pp.threshold_power;
        lim.ceiling_power = pp.ceiling_power;
        ParamSet sp;  // the receiver's fields (fm/sensor.h reads no others)
        sp.threshold_digits = pp.threshold_digits;
        sp.threshold_sigma_digits = pp.threshold_sigma_digits;
        sp.speckle_shift_digits = SPECKLE ? pp.speckle_shift_digits : 0.0f;
        sp.albedo_scale = pp.albedo_scale;
        float sum = 0.0f;
        for (uint s = 0u; s < SUBRAYS; ++s) {
            float f = bsdf_eval(FAMILY, base, terms[s]);
            if (LOBE_FAMILY != FM_NO_LOBE) f += bsdf_eval(LOBE_FAMILY, lobe, terms[s]);
            sum += f * geom[s];
        }
        uint qb = q + pc.param_offset;
        uint at = ((qb >> 3u) * pc.beams + b) * 8u + (qb & 7u);  // blocks of 8 sets: see Returns
        if (RAW) {
            returns2[at] = vec2(sum * sp.albedo_scale, 1.0f);
        } else {
            Return r = NOISY ? sensor_noisy(sp, pc.law, lim, sum * sp.albedo_scale) : sensor_hard(sp, pc.law, lim, sum * sp.albedo_scale);
            // A detected return's mean is min(P, C) > 0, or speckle's clipped mean; the floor
            // keeps "above 0 iff detected" exact should that ever underflow.
            if (SINGLE) returns1[at] = r.prob == 0.0f ? r.power : max(r.power, 1.17549435e-38f);
            else returns2[at] = vec2(r.power, r.prob);
        }
    }
}
