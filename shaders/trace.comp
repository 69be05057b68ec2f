// Traces every sub-ray of every active beam against the sample mesh once per layout:
// one invocation per (beam, sub-ray). The hits do not depend on the material.
#version 450
#extension GL_GOOGLE_include_directive : require
layout(local_size_x = 64) in;

#include "fm/common.h"
#include "fm/types.h"
#include "fm/trace.h"

layout(std430, binding = 0) readonly buffer Tris { Triangle tris[]; };
layout(std430, binding = 1) readonly buffer Poses { mat4 to_sample[]; };
layout(std430, binding = 2) readonly buffer Raster { vec4 raster[]; };
layout(std430, binding = 3) readonly buffer Pattern { vec4 pattern[]; };
layout(std430, binding = 4) readonly buffer BeamInfo { uvec2 beam_info[]; };  // (raster index, step)
layout(std430, binding = 5) writeonly buffer Hits { SubrayHit hits[]; };

layout(push_constant) uniform Push {
    uint total;       // beams * subrays
    uint subrays;
    uint triangles;
    uint material_n;
    float radiometric_k;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.total) return;
    uint b = i / pc.subrays, s = i % pc.subrays;
    uvec2 info = beam_info[b];
    mat4 m = to_sample[info.y];
    vec3 origin = vec3(m[3]);
    vec3 d = mat3(m) * subray_direction(vec3(raster[info.x]), pattern[s].x, pattern[s].y);
    MeshHit h = no_hit();
    for (uint t = 0u; t < pc.triangles; ++t) h = hit_triangle(tris[t], origin, d, h);
    SubrayHit o;
    o.geometry = 0.0f;
    o.cos_theta = 1.0f;
    o.sin2_theta = 0.0f;
    o.cell = FM_NO_CELL;
    if (h.t >= 0.0f && h.surface == 0u) {
        // Received power per unit BSDF, W sr: K cos(theta) / R^2, shared by the sub-rays.
        o.geometry = pc.radiometric_k * h.cos_theta / (h.t * h.t) / float(pc.subrays);
        o.cos_theta = h.cos_theta;
        o.sin2_theta = h.sin2_theta;
        o.cell = cell_of(h.u, h.v, pc.material_n);
    }
    hits[i] = o;
}
