// Intensity grids of a batch (paper eqs. 2-3) from the beams' expected returns through
// the fixed sparse weight matrix: one invocation per (step * cells + cell, group of
// parameter sets); the row's matrix entries are read once for the group.
#version 450
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Returns { vec2 returns[]; };
layout(std430, binding = 1) readonly buffer RowBegin { uint row_begin[]; };
layout(std430, binding = 2) readonly buffer RowBeam { uint row_beam[]; };
layout(std430, binding = 3) readonly buffer RowWeight { float row_weight[]; };
layout(std430, binding = 4) writeonly buffer Grid { vec4 grid[]; };  // (power, hits, missing, -) [param][row]

layout(push_constant) uniform Push {
    uint rows;
    uint beams;
    uint param_count;
    uint per_invocation;   // parameter sets one invocation handles
} pc;

const uint MAX_ENTRIES = 32u;

void main() {
    uint row = gl_GlobalInvocationID.x;
    if (row >= pc.rows) return;
    uint e0 = row_begin[row], e1 = row_begin[row + 1u];
    // The row's first entries in registers, reused for every parameter set.
    uint beam[MAX_ENTRIES];
    float weight[MAX_ENTRIES];
    uint cached = min(e1 - e0, MAX_ENTRIES);
    for (uint k = 0u; k < cached; ++k) {
        beam[k] = row_beam[e0 + k];
        weight[k] = row_weight[e0 + k];
    }
    float nan = uintBitsToFloat(0x7fc00000u);
    uint first = gl_WorkGroupID.y * pc.per_invocation;
    uint last = min(first + pc.per_invocation, pc.param_count);
    for (uint p = first; p < last; ++p) {
        float sw = 0.0f, swp = 0.0f, hits = 0.0f;
        uint base = p * pc.beams;
        for (uint k = 0u; k < cached; ++k) {
            vec2 r = returns[base + beam[k]];
            sw += weight[k] * r.y;
            swp += weight[k] * r.x;
            hits += r.y;
        }
        for (uint e = e0 + cached; e < e1; ++e) {
            vec2 r = returns[base + row_beam[e]];
            float w = row_weight[e];
            sw += w * r.y;
            swp += w * r.x;
            hits += r.y;
        }
        grid[p * pc.rows + row] = vec4(sw > 0.0f ? swp / sw : nan, hits, e1 > e0 ? 1.0f - hits / float(e1 - e0) : nan, 0.0f);
    }
}
