// The per-frame call of an embedding simulator (fm_material_evaluate): a
// material's expected return for a batch of ray hits, one invocation per hit. The same
// arithmetic as lib/fitmat/simulate/evaluate_hits.cpp's CPU path:
//   power  = K f cos(theta) / R^2 (W), f = base BSDF (body plus lobe) in retro-reflection (fm/bsdf) times
//            the cell's measured factor at theta (bilinear at texel centres, MDL.md);
//   digits = (ln power - ln scale) / ln base (paper eq. 1 inverted), clipped to 0..max.
// A hit outside 0 <= theta < 90 deg, with range <= 0 or a non-finite u, v returns 0, 0.
// The family and whether there are factors are specialisation constants, and the inputs
// uniform texel buffers: a CPU driver (lavapipe) runs every branch it cannot prove uniform
// and loads a storage buffer lane by lane.
#version 450
#extension GL_GOOGLE_include_directive : require
layout(local_size_x = 64) in;

#include "fm/common.h"
#include "fm/types.h"
#include "fm/bsdf/bsdf.h"
#include "fm/sensor.h"

layout(constant_id = 0) const uint FAMILY = 0u;
layout(constant_id = 1) const bool FACTORS = false;
layout(constant_id = 2) const uint LOBE_FAMILY = 0xffffffffu;   // FM_NO_LOBE, or the glossy lobe beside the body

layout(binding = 0) uniform samplerBuffer hits;     // (u, v, theta deg, range m), RGBA32F
layout(binding = 1) uniform samplerBuffer factors;  // [cell * rows + row], R32F
layout(std430, binding = 2) writeonly buffer Out { vec2 results[]; }; // (power W, digits)

layout(push_constant) uniform Push {
    uint count;
    uint grid;
    uint rows;          // factor rows per cell
    float value;
    float roughness;
    float k;            // radiometric constant K, W m^2 sr
    float log_scale;    // ln(scale in W), eq. 1
    float log_base;
    float max_digits;
    float lobe_weight;  // the lobe's tint (MDL.md "A base of more than one lobe": the mix is the plain sum)
    float lobe_roughness;
    float lobe2_weight;     // a second lobe of LOBE_FAMILY beside the first (0: none)
    float lobe2_roughness;
} pc;

bool finite(float x) { return !isnan(x) && !isinf(x); }

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    vec4 h = texelFetch(hits, int(i));
    float p = 0.0f;
    if (h.z >= 0.0f && h.z < 90.0f && h.w > 0.0f && finite(h.x) && finite(h.y)) {
        float c = fm_cos_deg(h.z), s = fm_sin_deg(h.z);
        float f = retro_bsdf(FAMILY, pc.value, pc.roughness, c, s * s);
        if (LOBE_FAMILY != FM_NO_LOBE) {
            f += retro_bsdf(LOBE_FAMILY, pc.lobe_weight, pc.lobe_roughness, c, s * s);
            if (pc.lobe2_weight > 0.0f) f += retro_bsdf(LOBE_FAMILY, pc.lobe2_weight, pc.lobe2_roughness, c, s * s);
        }
        if (FACTORS) {
            int n = int(pc.grid);
            int ju = clamp(int(floor(h.x * float(n))), 0, n - 1), iv = clamp(int(floor(h.y * float(n))), 0, n - 1);
            uint col = uint(iv * n + ju) * pc.rows;
            TexelPair tp = texel_pair(h.z, pc.rows);
            f *= texelFetch(factors, int(col + tp.j0)).x * (1.0f - tp.t) + texelFetch(factors, int(col + tp.j1)).x * tp.t;
        }
        p = pc.k * f * c / (h.w * h.w);
    }
    float d = p > 0.0f ? clamp((fm_log(p) - pc.log_scale) / pc.log_base, 0.0f, pc.max_digits) : 0.0f;
    results[i] = vec2(p, d);
}
