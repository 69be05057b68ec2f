// Expected return of every active beam for every parameter set of a batch: one
// invocation per (beam, parameter set); a workgroup shares one parameter set, read once
// into shared memory.
#version 450
#extension GL_GOOGLE_include_directive : require
layout(local_size_x = 64) in;

#include "fm/common.h"
#include "fm/types.h"
#include "fm/bsdf/bsdf.h"
#include "fm/sensor.h"
#include "fm/trace.h"

layout(std430, binding = 0) readonly buffer Params { ParamSet params[]; };
layout(std430, binding = 1) readonly buffer Hits { SubrayHit hits[]; };
layout(std430, binding = 2) readonly buffer Factors { float factors[]; };
layout(std430, binding = 3) writeonly buffer Returns { vec2 returns[]; };  // (power x prob, prob)

layout(push_constant) uniform Push {
    uint beams;
    uint subrays;
    uint use_factors;
    uint rows;
    SensorLaw law;
} pc;

shared ParamSet sp;

void main() {
    uint p = gl_WorkGroupID.y;
    if (gl_LocalInvocationIndex == 0u) sp = params[p];
    barrier();
    uint b = gl_GlobalInvocationID.x;
    if (b >= pc.beams) return;
    float sum = 0.0f;
    bool lobe = sp.lobe_family != FM_NO_LOBE && sp.lobe_weight > 0.0f;
    for (uint s = 0u; s < pc.subrays; ++s) {
        SubrayHit h = hits[b * pc.subrays + s];
        if (h.cell == FM_NO_CELL) continue;
        float f = retro_bsdf(sp.family, sp.value, sp.roughness, h.cos_theta, h.sin2_theta);
        if (lobe) f += retro_bsdf(sp.lobe_family, sp.lobe_weight, sp.lobe_roughness, h.cos_theta, h.sin2_theta);
        f *= h.geometry;
        if (pc.use_factors != 0u) {
            TexelPair tp = texel_pair(incidence_deg(h.cos_theta, h.sin2_theta), pc.rows);
            uint base = h.cell * pc.rows;
            f *= factors[base + tp.j0] * (1.0f - tp.t) + factors[base + tp.j1] * tp.t;
        }
        sum += f;
    }
    Return r = sensor_response(sp, pc.law, sum * sp.albedo_scale);
    returns[p * pc.beams + b] = vec2(r.power, r.prob);
}
