// Intensity grids of a batch (paper eqs. 2-3) from the beams' expected returns through
// the fixed sparse weight matrix. Lanes run over parameter sets, and one invocation walks
// `rows_per_invocation` consecutive rows, so a row, its matrix entries and its loop are the
// same in every lane.
//
// What is read comes from uniform texel buffers, not storage buffers: a CPU driver
// (lavapipe, Mesa 22) loads a storage buffer lane by lane behind a branch, and fetches a
// texel buffer without one.
#version 450
layout(local_size_x = 64) in;

layout(binding = 0) uniform samplerBuffer returns;     // (power x prob, prob) [param / 8][beam][param % 8], RG32F
layout(binding = 1) uniform usamplerBuffer row_begin;  // R32UI, rows + 1
layout(binding = 2) uniform usamplerBuffer entries;    // (beam, weight bits) RG32UI
layout(std430, binding = 3) writeonly buffer Grid { float grid[]; };  // [power, hits][param / 8][row][param % 8]

layout(push_constant) uniform Push {
    uint rows;
    uint beams;
    uint param_count;
    uint rows_per_invocation;
} pc;

void main() {
    uint p = gl_GlobalInvocationID.x;
    if (p >= pc.param_count) return;
    uint block = (p >> 3u) * pc.beams, lane = p & 7u;
    uint row0 = gl_WorkGroupID.y * pc.rows_per_invocation;
    uint row1 = min(row0 + pc.rows_per_invocation, pc.rows);
    uint e0 = texelFetch(row_begin, int(row0)).x;
    for (uint row = row0; row < row1; ++row) {
        uint e1 = texelFetch(row_begin, int(row + 1u)).x;
        float sw = 0.0f, swp = 0.0f, hits = 0.0f;
        for (uint e = e0; e < e1; ++e) {
            uvec2 entry = texelFetch(entries, int(e)).xy;
            vec2 r = texelFetch(returns, int((block + entry.x) * 8u + lane)).xy;
            float w = uintBitsToFloat(entry.y);
            sw += w * r.y;
            swp += w * r.x;
            hits += r.y;
        }
        // A row's missing fraction follows from its hits and entry count, so the host
        // derives it: a CPU driver stores lane by lane.
        uint at = ((p >> 3u) * pc.rows + row) * 8u + lane, plane = (pc.param_count + 7u) / 8u * 8u * pc.rows;
        grid[at] = sw > 0.0f ? swp / sw : uintBitsToFloat(0x7fc00000u);  // NaN: no return
        grid[plane + at] = hits;
        e0 = e1;
    }
}
