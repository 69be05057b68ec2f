// Compiled twice (lib/CMakeLists.txt): FITMAT_KERNEL_NS = simd with OpenMP and
// vectorisation, = scalar without either. The arithmetic is fm/*.h's, shared with
// the shaders.
#include "cpu_kernels.h"

#include <cmath>
#include <limits>
#include <vector>

#ifndef FITMAT_KERNEL_NS
#error "FITMAT_KERNEL_NS must be defined"
#endif

#if defined(_OPENMP) && defined(FITMAT_KERNEL_THREADS)
#define FM_PARALLEL_FOR _Pragma("omp parallel for schedule(dynamic)")
#define FM_SIMD _Pragma("omp simd")
#else
#define FM_PARALLEL_FOR
#define FM_SIMD
#endif

namespace fitmat::cpu::FITMAT_KERNEL_NS {

using namespace kernel;

namespace {

// BSDF value times geometry for n sub-rays of one family, in a loop the compiler can
// vectorise (the family is fixed for the loop).
template <uint Family>
void shade(float tint, float rough, const float *c, const float *s2, const float *g, float *out, int n) {
    FM_SIMD
    for (int i = 0; i < n; ++i) {
        float f;
        if constexpr (Family == FM_DIFFUSE_CLASSIC) f = retro_diffuse_classic(tint, rough, c[i], s2[i]);
        else if constexpr (Family == FM_DIFFUSE_FUJII) f = retro_diffuse_fujii(tint, rough, c[i], s2[i]);
        else if constexpr (Family == FM_SIMPLE_GLOSSY) f = retro_simple_glossy(tint, rough, c[i], s2[i]);
        else if constexpr (Family == FM_GGX_SMITH) f = retro_ggx_smith(tint, rough, c[i], s2[i]);
        else f = retro_beckmann_smith(tint, rough, c[i], s2[i]);
        out[i] += f * g[i];
    }
}

void shade(uint family, float tint, float rough, const float *c, const float *s2, const float *g, float *out, int n) {
    switch (family) {
    case FM_DIFFUSE_CLASSIC: shade<FM_DIFFUSE_CLASSIC>(tint, rough, c, s2, g, out, n); break;
    case FM_DIFFUSE_FUJII: shade<FM_DIFFUSE_FUJII>(tint, rough, c, s2, g, out, n); break;
    case FM_SIMPLE_GLOSSY: shade<FM_SIMPLE_GLOSSY>(tint, rough, c, s2, g, out, n); break;
    case FM_GGX_SMITH: shade<FM_GGX_SMITH>(tint, rough, c, s2, g, out, n); break;
    case FM_BECKMANN_SMITH: shade<FM_BECKMANN_SMITH>(tint, rough, c, s2, g, out, n); break;
    default: break;
    }
}

// Expected power before the receiver of the beams [b0, b1) into raw (indexed from b0).
void beam_raw(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, int b0, int b1,
              std::vector<float> &scratch, float *raw) {
    const int S = L.subrays, n = (b1 - b0) * S;
    scratch.assign(static_cast<size_t>(n), 0.0f);
    const size_t off = size_t(b0) * S;
    shade(p.family, p.value, p.roughness, &T.cos_theta[off], &T.sin2_theta[off], &T.geometry[off], scratch.data(), n);
    if (p.lobe_family != FM_NO_LOBE && p.lobe_weight > 0)
        shade(p.lobe_family, p.lobe_weight, p.lobe_roughness, &T.cos_theta[off], &T.sin2_theta[off], &T.geometry[off], scratch.data(), n);
    if (f) {
        const uint rows = static_cast<uint>(f->rows);
        for (int i = 0; i < n; ++i) {
            uint cell = T.cell[off + i];
            if (cell == FM_NO_CELL) continue;
            TexelPair tp = texel_pair(incidence_deg(T.cos_theta[off + i], T.sin2_theta[off + i]), rows);
            const float *col = &f->values[size_t(cell) * rows];
            scratch[i] *= col[tp.j0] * (1.0f - tp.t) + col[tp.j1] * tp.t;
        }
    }
    for (int b = 0; b < b1 - b0; ++b) {
        float sum = 0;
        for (int s = 0; s < S; ++s) sum += scratch[size_t(b) * S + s];
        raw[b] = sum * p.albedo_scale;
    }
}

// Expected returns of the beams [b0, b1) into ret_p/ret_q (indexed from b0).
void beam_returns(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, int b0, int b1,
                  std::vector<float> &scratch, float *ret_p, float *ret_q) {
    beam_raw(L, T, p, f, b0, b1, scratch, ret_p);
    const Limits lim = sensor_limits(p, L.law);
    for (int b = 0; b < b1 - b0; ++b) {
        Return r = sensor_response(p, L.law, lim, ret_p[b]);
        ret_p[b] = r.power;
        ret_q[b] = r.prob;
    }
}

// One grid row (eqs. 2-3) from its beams' returns, rp/rq indexed from beam b0.
void accumulate_row(const Layout &L, int row, const float *rp, const float *rq, int b0, float &power, float &hits, float &missing) {
    float sw = 0, swp = 0, h = 0;
    const uint e0 = L.row_begin[row], e1 = L.row_begin[row + 1];
    for (uint e = e0; e < e1; ++e) {
        const int b = static_cast<int>(L.row_beam[e]) - b0;
        sw += L.row_weight[e] * rq[b];
        swp += L.row_weight[e] * rp[b];
        h += rq[b];
    }
    const float nan = std::numeric_limits<float>::quiet_NaN();
    power = sw > 0 ? swp / sw : nan;
    hits = h / float(L.range_samples);  // each beam enters a row once per range sample
    missing = e1 > e0 ? 1.0f - h / float(e1 - e0) : nan;
}

// One step's grid rows from its beams' returns (indexed from the step's first beam).
void accumulate_step(const Layout &L, int st, const float *rp, const float *rq, float *power, float *hits, float *missing) {
    const int C = L.cells(), b0 = static_cast<int>(L.step_begin[st]);
    for (int c = 0; c < C; ++c) accumulate_row(L, st * C + c, rp, rq, b0, power[c], hits[c], missing[c]);
}

} // namespace

void beams(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, BeamReturns &out) {
    out.power.resize(L.beams());
    out.prob.resize(L.beams());
    std::vector<float> scratch;
    if (L.beams() > 0) beam_returns(L, T, p, f, 0, L.beams(), scratch, out.power.data(), out.prob.data());
}

void simulate(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out) {
    const int P = static_cast<int>(params.size()), St = L.steps, C = L.cells();
    out.params = P;
    out.steps = St;
    out.cells = C;
    out.power.assign(size_t(P) * St * C, 0.0f);
    out.hits.assign(out.power.size(), 0.0f);
    out.missing.assign(out.power.size(), 0.0f);
    FM_PARALLEL_FOR
    for (int job = 0; job < P * St; ++job) {
        const int p = job / St, st = job % St;
        const int b0 = static_cast<int>(L.step_begin[st]), b1 = static_cast<int>(L.step_begin[st + 1]);
        thread_local std::vector<float> scratch, rp, rq;
        rp.resize(size_t(b1 - b0));
        rq.resize(size_t(b1 - b0));
        if (b1 > b0) beam_returns(L, T, params[p], f, b0, b1, scratch, rp.data(), rq.data());
        const size_t at = out.at(p, st, 0);
        accumulate_step(L, st, rp.data(), rq.data(), &out.power[at], &out.hits[at], &out.missing[at]);
    }
}

void raw_power(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, std::vector<float> &out) {
    const int P = static_cast<int>(params.size()), B = L.beams();
    out.assign(size_t(P) * B, 0.0f);
    FM_PARALLEL_FOR
    for (int p = 0; p < P; ++p) {
        thread_local std::vector<float> scratch;
        if (B > 0) beam_raw(L, T, params[p], f, 0, B, scratch, &out[size_t(p) * B]);
    }
}

void scaled_grids(const Layout &L, std::span<const float> power, std::span<const float> scales, const ParamSet &sensor, SimGrids &out) {
    const int V = static_cast<int>(scales.size()), St = L.steps, C = L.cells(), R = St * C;
    out.params = V;
    out.steps = St;
    out.cells = C;
    out.power.resize(size_t(V) * R);  // every entry is written below; reused storage stays
    out.hits.resize(out.power.size());
    out.missing.resize(out.power.size());
    const Limits lim = sensor_limits(sensor, L.law);
    const bool noisy = sensor.threshold_sigma_digits > 0;
    // Per row, the weighted mean, count and range of its beams' powers at scale 1: where
    // every beam of a row is detected and none saturates (hard threshold), the row's
    // grid value at scale v is v times that mean, with no per-beam work.
    std::vector<float> mean(R), lo(R), hi(R);
    std::vector<int> count(R);
    for (int row = 0; row < R; ++row) {
        float sw = 0, swp = 0, mn = INFINITY, mx = 0;
        const uint e0 = L.row_begin[row], e1 = L.row_begin[row + 1];
        for (uint e = e0; e < e1; ++e) {
            float pb = power[L.row_beam[e]];
            sw += L.row_weight[e];
            swp += L.row_weight[e] * pb;
            mn = min(mn, pb);
            mx = max(mx, pb);
        }
        mean[row] = sw > 0 ? swp / sw : 0.0f;
        lo[row] = mn;
        hi[row] = mx;
        count[row] = static_cast<int>(e1 - e0);
    }
    const float nan = std::numeric_limits<float>::quiet_NaN();
    FM_PARALLEL_FOR
    for (int v = 0; v < V; ++v) {
        const float scale = scales[v];
        thread_local std::vector<float> rp, rq;
        rp.resize(size_t(L.beams()));
        rq.resize(size_t(L.beams()));
        bool have_returns = false;
        for (int row = 0; row < R; ++row) {
            const size_t at = size_t(v) * R + row;
            if (count[row] == 0) {
                out.power[at] = nan;
                out.hits[at] = 0;
                out.missing[at] = nan;
                continue;
            }
            if (!noisy && scale * lo[row] >= lim.threshold_power && scale * lo[row] > 0 && scale * hi[row] <= lim.ceiling_power) {
                out.power[at] = scale * mean[row];
                out.hits[at] = float(count[row]) / float(L.range_samples);
                out.missing[at] = 0;
                continue;
            }
            if (!noisy && !(scale * hi[row] >= lim.threshold_power && scale * hi[row] > 0)) {
                out.power[at] = nan;  // every beam of the row is lost
                out.hits[at] = 0;
                out.missing[at] = 1;
                continue;
            }
            if (!have_returns) {
                for (int b = 0; b < L.beams(); ++b) {
                    Return r = noisy ? sensor_noisy(sensor, L.law, lim, scale * power[b]) : sensor_hard(sensor, L.law, lim, scale * power[b]);
                    rp[b] = r.power;
                    rq[b] = r.prob;
                }
                have_returns = true;
            }
            accumulate_row(L, row, rp.data(), rq.data(), 0, out.power[at], out.hits[at], out.missing[at]);
        }
    }
}

} // namespace fitmat::cpu::FITMAT_KERNEL_NS
