// Intensity grids of a batch (paper eqs. 2-3) from the beams' expected returns through
// the fixed sparse weight matrix. Lanes run over parameter sets, eight to an invocation, and
// one invocation walks `rows_per_invocation` consecutive rows, so a row, its matrix entries
// and its loop are the same in every lane.
//
// What is read comes from uniform texel buffers, not storage buffers: a CPU driver
// (lavapipe, Mesa 22.3) loads a storage buffer lane by lane behind a branch, and fetches a
// texel buffer without one. Its fetch of any format but 8-bit RGBA is a call
// (lp_bld_sample_soa.c); 8-bit RGBA is fetched inline, by an AVX2 gather of 32 bits a
// lane, but the returns read as four such fetches a vec4 made calls slower.
#version 450
// Invocations per workgroup (constant_id 1): 64 on a GPU; on a CPU driver 8, one SIMD
// row, so that small batches fill their workgroups.
layout(local_size_x_id = 1) in;

layout(binding = 0) uniform samplerBuffer returns;     // RGBA32F: [param / 8][beam][param % 8] as (power x prob, prob) pairs, two sets a texel, or with `single` power x prob alone, four a texel
layout(binding = 1) uniform usamplerBuffer row_begin;  // R32UI, rows + 1
layout(binding = 2) uniform usamplerBuffer entries;    // (beam | (range samples - 1) << 28, weight bits) RG32UI
// 1: entries carry their range samples in the beam's top 4 bits (a layout with range
// samples); 0: each entry is one sample, and the beam is the whole word.
layout(constant_id = 0) const uint packed = 0u;
// 1: one float a return, and a return was detected iff it is above 0 (beams.comp's SINGLE).
layout(constant_id = 2) const uint single = 0u;
layout(std430, binding = 3) writeonly buffer Grid { vec4 grid[]; };  // [power, hits][param / 8][row][param % 8], sets by fours

layout(push_constant) uniform Push {
    uint rows;
    uint beams;
    uint param_count;
    uint rows_per_invocation;
    // Workgroup row y walks row group (y * row_stride) % row_groups: a stride coprime with
    // the groups, near 0.618 of them. A CPU driver (lavapipe) gives each of its threads a
    // contiguous range of a dispatch's workgroups; in step order the first half of the bench's
    // rows holds 70 % of the weight entries (grazing steps see fewer beams), so one of two
    // threads did most of the pass. Strided, every range samples every step.
    uint row_stride;
} pc;

// Each set's eq. 2 mean, NaN where no return has weight (the quotient there is discarded).
vec4 means(vec4 swp, vec4 sw) { return mix(vec4(uintBitsToFloat(0x7fc00000u)), swp / sw, greaterThan(sw, vec4(0.0f))); }

// An invocation takes a block of 8 parameter sets (p a multiple of 8): each matrix entry is
// fetched once for the 8, with two texel fetches of their returns (four with pairs).
void main() {
    uint p = 8u * gl_GlobalInvocationID.x;
    if (p >= pc.param_count) return;
    uint block = (p >> 3u) * pc.beams;
    uint row0 = (gl_WorkGroupID.y * pc.row_stride) % gl_NumWorkGroups.y * pc.rows_per_invocation;
    uint row1 = min(row0 + pc.rows_per_invocation, pc.rows);
    uint e0 = texelFetch(row_begin, int(row0)).x;
    for (uint row = row0; row < row1; ++row) {
        uint e1 = texelFetch(row_begin, int(row + 1u)).x;
        vec4 sw0 = vec4(0.0f), swp0 = vec4(0.0f), hits0 = vec4(0.0f);
        vec4 sw1 = vec4(0.0f), swp1 = vec4(0.0f), hits1 = vec4(0.0f);
        for (uint e = e0; e < e1; ++e) {
            uvec2 entry = texelFetch(entries, int(e)).xy;
            uint beam = block + (packed != 0u ? entry.x & 0x0fffffffu : entry.x);
            float w = uintBitsToFloat(entry.y), n = packed != 0u ? float((entry.x >> 28u) + 1u) : 1.0f;
            vec4 power0, power1, prob0, prob1;
            if (single != 0u) {
                power0 = texelFetch(returns, int(2u * beam));
                power1 = texelFetch(returns, int(2u * beam + 1u));
                prob0 = vec4(greaterThan(power0, vec4(0.0f)));
                prob1 = vec4(greaterThan(power1, vec4(0.0f)));
            } else {
                vec4 a = texelFetch(returns, int(4u * beam)), b = texelFetch(returns, int(4u * beam + 1u));
                vec4 c = texelFetch(returns, int(4u * beam + 2u)), d = texelFetch(returns, int(4u * beam + 3u));
                power0 = vec4(a.x, a.z, b.x, b.z);
                prob0 = vec4(a.y, a.w, b.y, b.w);
                power1 = vec4(c.x, c.z, d.x, d.z);
                prob1 = vec4(c.y, c.w, d.y, d.w);
            }
            sw0 += w * prob0;
            sw1 += w * prob1;
            swp0 += w * power0;
            swp1 += w * power1;
            hits0 += n * prob0;  // once per range sample in the window
            hits1 += n * prob1;
        }
        // A row's missing fraction follows from its hits and entry count, so the host
        // derives it: a CPU driver stores lane by lane. The padding sets of the last block
        // of 8 are written too, and never read.
        uint at = ((p >> 3u) * pc.rows + row) * 2u, plane = (pc.param_count + 7u) / 8u * 2u * pc.rows;
        grid[at] = means(swp0, sw0);
        grid[at + 1u] = means(swp1, sw1);
        grid[plane + at] = hits0;
        grid[plane + at + 1u] = hits1;
        e0 = e1;
    }
}
