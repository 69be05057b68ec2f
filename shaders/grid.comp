// Intensity grids of a batch (paper eqs. 2-3) from the beams' expected returns through
// the fixed sparse weight matrix: one invocation per (step * cells + cell, parameter set).
#version 450
layout(local_size_x = 64) in;

layout(std430, binding = 0) readonly buffer Returns { vec2 returns[]; };
layout(std430, binding = 1) readonly buffer RowBegin { uint row_begin[]; };
layout(std430, binding = 2) readonly buffer RowBeam { uint row_beam[]; };
layout(std430, binding = 3) readonly buffer RowWeight { float row_weight[]; };
layout(std430, binding = 4) writeonly buffer Grid { vec4 grid[]; };  // (power, hits, missing, -)

layout(push_constant) uniform Push {
    uint rows;
    uint beams;
} pc;

void main() {
    uint row = gl_GlobalInvocationID.x, p = gl_WorkGroupID.y;
    if (row >= pc.rows) return;
    float sw = 0.0f, swp = 0.0f, hits = 0.0f;
    uint e0 = row_begin[row], e1 = row_begin[row + 1u];
    for (uint e = e0; e < e1; ++e) {
        vec2 r = returns[p * pc.beams + row_beam[e]];
        float w = row_weight[e];
        sw += w * r.y;
        swp += w * r.x;
        hits += r.y;
    }
    float nan = uintBitsToFloat(0x7fc00000u);
    grid[p * pc.rows + row] = vec4(sw > 0.0f ? swp / sw : nan, hits, e1 > e0 ? 1.0f - hits / float(e1 - e0) : nan, 0.0f);
}
