// Expected return of every active beam for every parameter set of a batch: one
// invocation per (BEAMS consecutive beams, group of `per_invocation` parameter sets). The
// beams' sub-ray hits are read once, turned into the BSDFs' per-sub-ray terms
// (fm/bsdf/terms.h) and reused for the whole group (per-lane storage reads are what a CPU
// driver is slowest at); each parameter set then costs its constants, read once for the
// BEAMS beams, and one eval per sub-ray and beam, and four sets' returns go out in one
// store per beam. The family, the lobe, the noise model, the factor lookup and the sub-ray
// count are specialisation constants: a CPU driver (lavapipe) runs every branch it cannot
// prove uniform.
#version 450
#extension GL_GOOGLE_include_directive : require
// Invocations per workgroup (constant_id 9): 64 on a GPU; on a CPU driver 8, one SIMD row.
layout(local_size_x_id = 9) in;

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
// Beams per invocation: 1 on a GPU, which wants many invocations; on a CPU driver 4, so
// that each parameter set's fields, which it gathers lane by lane (see Params), and its loop
// iteration serve them all (8 gains no more than 4 on lavapipe). The host
// asks for 1 where a set's code is long (a lobe, a noisy threshold): it is written out once
// per beam, and compiling it took lavapipe seconds.
layout(constant_id = 8) const uint BEAMS = 1u;
// A second lobe of LOBE_FAMILY beside the first (its constants lobe2_k*).
layout(constant_id = 10) const bool TWO_LOBES = false;

// A run of parameter sets of one variant, prepared on the host (their BSDF constants and
// receiver limits), in a uniform buffer. A set's index is the same in every lane, but a CPU
// driver (lavapipe, Mesa 22.3) reads a field once for all lanes only where its offset is
// built from constants and push constants alone and the read lies outside every loop and
// branch (emit_load_ubo in gallivm's lp_bld_nir_soa.c); here it gathers each field lane by
// lane, once a set for all of an invocation's BEAMS beams. 768 x 64 B, as the host packs it.
layout(std140, binding = 0) uniform Params { PreparedParams params[768]; };
layout(binding = 1) uniform usamplerBuffer hits;    // SubrayHit as RGBA32UI texels (a texel buffer: see grid.comp)
layout(binding = 2) uniform samplerBuffer factors;  // [cell * rows + row], R32F (a texel buffer: see grid.comp)
// [param / 8][beam][param % 8]: (power x prob, prob), or with SINGLE only power x prob. Two
// views of one binding: a pair goes out as one vec2 store (two float stores cost a CPU
// driver nearly twice as much).
layout(std430, binding = 3) writeonly buffer Returns2 { vec2 returns2[]; };
layout(std430, binding = 3) writeonly buffer Returns1 { float returns1[]; };
// And four floats a store: four sets' single returns, or two sets' pairs. A CPU driver
// stores lane by lane in a loop of its own, one loop a store whatever its width.
layout(std430, binding = 3) writeonly buffer Returns4 { vec4 returns4[]; };

layout(push_constant) uniform Push {
    uint beams;
    uint subrays;
    uint param_offset;     // first parameter set of this dispatch in the batch
    uint rows;
    SensorLaw law;
    uint param_count;      // parameter sets in this dispatch
    uint per_invocation;   // parameter sets one invocation evaluates
} pc;

// The invocation's beams: their sub-rays' weights and BSDF terms (globals, so that no call
// of set_returns copies them).
float geom[BEAMS][SUBRAYS];
SubrayTerms terms[BEAMS][SUBRAYS];

// A parameter set's return from beam k's sub-rays: (power x prob, prob), or with RAW the
// expected power and 1, or with SINGLE the power x prob alone in x.
vec2 beam_return(uint k, BsdfConsts base, BsdfConsts lobe, BsdfConsts lobe2, ParamSet sp, Limits lim) {
    float sum = 0.0f;
    for (uint s = 0u; s < SUBRAYS; ++s) {
        float f = bsdf_eval(FAMILY, base, terms[k][s]);
        if (LOBE_FAMILY != FM_NO_LOBE) f += bsdf_eval(LOBE_FAMILY, lobe, terms[k][s]);
        if (LOBE_FAMILY != FM_NO_LOBE && TWO_LOBES) f += bsdf_eval(LOBE_FAMILY, lobe2, terms[k][s]);
        sum += f * geom[k][s];
    }
    if (RAW) return vec2(sum * sp.albedo_scale, 1.0f);
    Return r = NOISY ? sensor_noisy(sp, pc.law, lim, sum * sp.albedo_scale) : sensor_hard(sp, pc.law, lim, sum * sp.albedo_scale);
    // A detected return's mean is min(P, C) > 0, or speckle's clipped mean; the floor
    // keeps "above 0 iff detected" exact should that ever underflow.
    if (SINGLE) return vec2(r.prob == 0.0f ? r.power : max(r.power, 1.17549435e-38f), 0.0f);
    return vec2(r.power, r.prob);
}

// Parameter set q's returns for each of the invocation's beams, its fields read once.
void set_returns(uint q, out vec2 r[BEAMS]) {
    PreparedParams pp = params[q];  // the same set in every lane
    BsdfConsts base, lobe, lobe2;
    base.k0 = pp.base_k0;
    base.k1 = pp.base_k1;
    base.k2 = pp.base_k2;
    lobe.k0 = pp.lobe_k0;
    lobe.k1 = pp.lobe_k1;
    lobe.k2 = pp.lobe_k2;
    lobe2.k0 = pp.lobe2_k0;
    lobe2.k1 = pp.lobe2_k1;
    lobe2.k2 = pp.lobe2_k2;
    Limits lim;
    lim.threshold_power = pp.threshold_power;
    lim.ceiling_power = pp.ceiling_power;
    ParamSet sp;  // the receiver's fields (fm/sensor.h reads no others)
    sp.threshold_digits = pp.threshold_digits;
    sp.threshold_sigma_digits = pp.threshold_sigma_digits;
    sp.speckle_shift_digits = SPECKLE ? pp.speckle_shift_digits : 0.0f;
    sp.albedo_scale = pp.albedo_scale;
    for (uint k = 0u; k < BEAMS; ++k) r[k] = beam_return(k, base, lobe, lobe2, sp, lim);
}

// Where set q's return for beam b goes, in returns (SINGLE) or pairs: blocks of 8 sets.
uint slot(uint q, uint b) {
    uint qb = q + pc.param_offset;
    return ((qb >> 3u) * pc.beams + b) * 8u + (qb & 7u);
}

void store1(uint q, uint b, vec2 r) {
    if (SINGLE) returns1[slot(q, b)] = r.x;
    else returns2[slot(q, b)] = r;
}

// Sets q..q+3's returns for beam b, q's place in the batch a multiple of 4.
void store4(uint q, uint b, vec2 r0, vec2 r1, vec2 r2, vec2 r3) {
    uint at = slot(q, b);
    if (SINGLE) {
        returns4[at >> 2u] = vec4(r0.x, r1.x, r2.x, r3.x);
    } else {
        returns4[at >> 1u] = vec4(r0, r1);
        returns4[(at >> 1u) + 1u] = vec4(r2, r3);
    }
}

// Beam b's sub-ray weights and terms into slot k. A sub-ray's weight, its received power
// per unit BSDF times its cell's measured factor at its angle, depends on no parameter
// set: looked up once for the group.
void load_beam(uint b, uint k) {
    for (uint s = 0u; s < SUBRAYS; ++s) {
        uvec4 t = texelFetch(hits, int(b * SUBRAYS + s));
        SubrayHit h;
        h.geometry = uintBitsToFloat(t.x);
        h.cos_theta = uintBitsToFloat(t.y);
        h.sin2_theta = uintBitsToFloat(t.z);
        h.cell = t.w;
        bool hit = h.cell != FM_NO_CELL;
        geom[k][s] = hit ? h.geometry : 0.0f;
        terms[k][s] = subray_terms(h.cos_theta, h.sin2_theta);
        if (FACTORS && hit) {
            TexelPair tp = texel_pair(incidence_deg(h.cos_theta, h.sin2_theta), pc.rows);
            uint col = h.cell * pc.rows;
            geom[k][s] *= texelFetch(factors, int(col + tp.j0)).x * (1.0f - tp.t) + texelFetch(factors, int(col + tp.j1)).x * tp.t;
        }
    }
}

void main() {
    uint b0 = gl_GlobalInvocationID.x * BEAMS;
    if (b0 >= pc.beams) return;
    // Past the last beam, slots repeat it and are never stored.
    for (uint k = 0u; k < BEAMS; ++k) load_beam(min(b0 + k, pc.beams - 1u), k);
    uint first = gl_WorkGroupID.y * pc.per_invocation;
    uint last = min(first + pc.per_invocation, pc.param_count);
    // Four sets an iteration, their returns in one or two vec4 stores a beam, from a set
    // whose place in the batch is a multiple of 4 (so are the four's slots): a CPU driver
    // pays for each loop iteration and each store about as much as for a set's arithmetic.
    vec2 r0[BEAMS], r1[BEAMS], r2[BEAMS], r3[BEAMS];
    uint q = first;
    for (; q < last && ((q + pc.param_offset) & 3u) != 0u; ++q) {
        set_returns(q, r0);
        for (uint k = 0u; k < BEAMS; ++k)
            if (b0 + k < pc.beams) store1(q, b0 + k, r0[k]);
    }
    for (; q + 4u <= last; q += 4u) {
        set_returns(q, r0);
        set_returns(q + 1u, r1);
        set_returns(q + 2u, r2);
        set_returns(q + 3u, r3);
        for (uint k = 0u; k < BEAMS; ++k)
            if (b0 + k < pc.beams) store4(q, b0 + k, r0[k], r1[k], r2[k], r3[k]);
    }
    for (; q < last; ++q) {
        set_returns(q, r0);
        for (uint k = 0u; k < BEAMS; ++k)
            if (b0 + k < pc.beams) store1(q, b0 + k, r0[k]);
    }
}
