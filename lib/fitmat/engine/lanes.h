// Lane-major results (one value per parameter set of a block, the block's sets side by
// side) written out as each set's own row: the cpu kernels' grids (cpu_kernels.cpp, blocks
// of 8 or 16) and the Vulkan engine's copy of grid.comp's output (blocks of 8) end this way.
#pragma once

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include <unistd.h>

#if defined(__AVX__)
#include <immintrin.h>
#endif

namespace fitmat::lanes {

// The size of this CPU's last-level cache in bytes, as the kernel reports it (sysfs: the
// highest cache level of cpu 0), else as the C library does, else 32 MiB. The C library's
// figure can be the host's, not the guest's: on the bench's virtual machine (2 cores of an
// AMD EPYC) sysfs gives 32 MiB and sysconf 384 MiB.
inline std::size_t last_level_cache() {
    std::size_t best = 0;
    int best_level = 0;
    for (int i = 0; i < 8; ++i) {
        const std::string dir = "/sys/devices/system/cpu/cpu0/cache/index" + std::to_string(i) + "/";
        std::ifstream level(dir + "level"), size(dir + "size");
        int l = 0;
        std::size_t kib = 0;
        if (!(level >> l) || !(size >> kib)) continue;  // "32768K"
        if (l > best_level) {
            best_level = l;
            best = kib << 10;
        }
    }
    if (best > 0) return best;
    const long l3 = sysconf(_SC_LEVEL3_CACHE_SIZE);
    return l3 > 0 ? std::size_t(l3) : std::size_t(32) << 20;
}

// Whether a call that writes `bytes` of grids should write them with non-temporal
// (streaming) stores: where they exceed half the last-level cache they would evict most of
// it anyway, and streaming stores skip reading each line before it is overwritten.
inline bool stream_output(std::size_t bytes) {
    static const std::size_t llc = last_level_cache();
    return bytes > llc / 2;
}

// Internal linkage: the translation units that include this are built with different
// instruction sets (the scalar baseline, the vectorised kernels, the Vulkan engine).
namespace {

#if defined(__AVX__)
// Lanes g .. g + 7 of buf[c * W + l] for c in [c0, c0 + 8), 8 x 8 transposed in AVX
// registers, to rows[l * C + c0 ..] for the first `count` of them.
inline void transpose8(const float *buf, int W, int C, int c0, int g, int count, float *rows) {
    __m256 r[8], t[8];
    for (int i = 0; i < 8; ++i) r[i] = _mm256_loadu_ps(buf + std::size_t(c0 + i) * W + g);
    for (int i = 0; i < 8; i += 2) {
        t[i] = _mm256_unpacklo_ps(r[i], r[i + 1]);
        t[i + 1] = _mm256_unpackhi_ps(r[i], r[i + 1]);
    }
    for (int i = 0; i < 8; i += 4) {
        r[i] = _mm256_shuffle_ps(t[i], t[i + 2], 0x44);
        r[i + 1] = _mm256_shuffle_ps(t[i], t[i + 2], 0xEE);
        r[i + 2] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0x44);
        r[i + 3] = _mm256_shuffle_ps(t[i + 1], t[i + 3], 0xEE);
    }
    for (int i = 0; i < 4; ++i) {
        t[i] = _mm256_permute2f128_ps(r[i], r[i + 4], 0x20);
        t[i + 4] = _mm256_permute2f128_ps(r[i], r[i + 4], 0x31);
    }
    for (int l = 0; l < count; ++l) _mm256_storeu_ps(rows + std::size_t(g + l) * C + c0, t[l]);
}

// n floats from `from` to `to`: streamed (non-temporal) where asked and `to` is 16-byte
// aligned, else a plain copy.
inline void copy_row(float *to, const float *from, int n, bool stream) {
    int i = 0;
    if (stream && (reinterpret_cast<std::uintptr_t>(to) & 15) == 0)
        for (; i + 4 <= n; i += 4) _mm_stream_ps(to + i, _mm_loadu_ps(from + i));
    std::memcpy(to + i, from + i, std::size_t(n - i) * sizeof(float));
}
#endif

// Copies buf[c * W + l] (c < C) to dst[l][c] for the first `count` lanes. Where W is a
// multiple of 8 (and AVX is there), groups of 8 lanes are 8 x 8 transposed in registers
// into a cache-resident buffer, and each lane's row then goes out whole: one output stream
// at a time, where writing all lanes' rows at once would keep 3 x 16 streams open, more
// than the store buffers follow. With `stream`, rows go out as
// non-temporal stores (see stream_output); the caller issues fence() before another thread
// reads them.
template <int W>
void scatter(const float *buf, int C, int count, float *const *dst, bool stream = false) {
#if defined(__AVX__)
    if constexpr (W % 8 == 0) {
        thread_local std::vector<float> rows;
        rows.resize(std::size_t(W) * C);
        const int C8 = C / 8 * 8;
        for (int c = 0; c < C8; c += 8)
            for (int g = 0; g < count; g += 8) transpose8(buf, W, C, c, g, count - g < 8 ? count - g : 8, rows.data());
        for (int l = 0; l < count; ++l) {
            for (int c = C8; c < C; ++c) rows[std::size_t(l) * C + c] = buf[std::size_t(c) * W + l];
            copy_row(dst[l], rows.data() + std::size_t(l) * C, C, stream);
        }
        return;
    }
#endif
    (void)stream;
    for (int c = 0; c < C; ++c)
        for (int l = 0; l < count; ++l) dst[l][c] = buf[std::size_t(c) * W + l];
}

// Orders this thread's streaming stores before what it writes next (an OpenMP barrier,
// a flag), so that another thread that then reads the grids sees them.
inline void fence() {
#if defined(__AVX__)
    _mm_sfence();
#endif
}

} // namespace

} // namespace fitmat::lanes
