// Intensity grids of a batch (paper eqs. 2-3) from the beams' expected returns through
// the fixed sparse weight matrix. Lanes run over parameter sets, four to an invocation, and
// one invocation walks `rows_per_invocation` consecutive rows, so a row, its matrix entries
// and its loop are the same in every lane.
//
// What is read comes from uniform texel buffers, not storage buffers: a CPU driver
// (lavapipe, Mesa 22) loads a storage buffer lane by lane behind a branch, and fetches a
// texel buffer without one.
#version 450
layout(local_size_x = 64) in;

layout(binding = 0) uniform samplerBuffer returns;     // (power x prob, prob) of two sets [param / 8][beam][param % 8 / 2], RGBA32F
layout(binding = 1) uniform usamplerBuffer row_begin;  // R32UI, rows + 1
layout(binding = 2) uniform usamplerBuffer entries;    // (beam | (range samples - 1) << 28, weight bits) RG32UI
// 1: entries carry their range samples in the beam's top 4 bits (a layout with range
// samples); 0: each entry is one sample, and the beam is the whole word.
layout(constant_id = 0) const uint packed = 0u;
layout(std430, binding = 3) writeonly buffer Grid { vec4 grid[]; };  // [power, hits][param / 8][row][param % 8], sets by fours

layout(push_constant) uniform Push {
    uint rows;
    uint beams;
    uint param_count;
    uint rows_per_invocation;
} pc;

// Each set's eq. 2 mean, NaN where no return has weight (the quotient there is discarded).
vec4 means(vec4 swp, vec4 sw) { return mix(vec4(uintBitsToFloat(0x7fc00000u)), swp / sw, greaterThan(sw, vec4(0.0f))); }

// An invocation takes four neighbouring parameter sets, p to p + 3 (p a multiple of 4):
// two texel fetches read their returns, and each matrix entry is fetched once for the four.
void main() {
    uint p = 4u * gl_GlobalInvocationID.x;
    if (p >= pc.param_count) return;
    uint block = (p >> 3u) * pc.beams, quad = (p & 7u) >> 2u;
    uint row0 = gl_WorkGroupID.y * pc.rows_per_invocation;
    uint row1 = min(row0 + pc.rows_per_invocation, pc.rows);
    uint e0 = texelFetch(row_begin, int(row0)).x;
    for (uint row = row0; row < row1; ++row) {
        uint e1 = texelFetch(row_begin, int(row + 1u)).x;
        vec4 sw = vec4(0.0f), swp = vec4(0.0f), hits = vec4(0.0f);
        for (uint e = e0; e < e1; ++e) {
            uvec2 entry = texelFetch(entries, int(e)).xy;
            int t = int((block + (packed != 0u ? entry.x & 0x0fffffffu : entry.x)) * 4u + 2u * quad);
            vec4 a = texelFetch(returns, t), b = texelFetch(returns, t + 1);
            float w = uintBitsToFloat(entry.y);
            vec4 prob = vec4(a.y, a.w, b.y, b.w);
            sw += w * prob;
            swp += w * vec4(a.x, a.z, b.x, b.z);
            hits += packed != 0u ? float((entry.x >> 28u) + 1u) * prob : prob;  // once per range sample in the window
        }
        // A row's missing fraction follows from its hits and entry count, so the host
        // derives it: a CPU driver stores lane by lane. The padding sets of the last block
        // of 8 are written too, and never read.
        uint at = ((p >> 3u) * pc.rows + row) * 2u + quad, plane = (pc.param_count + 7u) / 8u * 2u * pc.rows;
        grid[at] = means(swp, sw);
        grid[plane + at] = hits;
        e0 = e1;
    }
}
