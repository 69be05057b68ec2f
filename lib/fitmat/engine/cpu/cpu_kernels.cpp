// Compiled twice (lib/CMakeLists.txt): FITMAT_KERNEL_NS = simd with OpenMP and
// vectorisation, = scalar without either. The arithmetic is fm/*.h's, shared with
// the shaders.
//
// A batch is evaluated in blocks of FITMAT_KERNEL_LANES parameter sets of one variant
// (base family, lobe family, receiver model): for each sub-ray, its terms are read once
// and every lane's BSDF is evaluated from them, so the vector lanes hold parameter sets
// and nothing is gathered. The grid rows (eqs. 2-3) then sum each beam's lanes with one
// weight. The scalar baseline is the same code with one lane.
#include "cpu_kernels.h"

#include <fitmat/engine/lanes.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <map>
#include <tuple>
#include <type_traits>
#include <vector>

#ifndef FITMAT_KERNEL_NS
#error "FITMAT_KERNEL_NS must be defined"
#endif
// Parameter sets per block, one per vector lane: 16 where the machine has AVX-512 (its
// 512-bit vectors), 8 else (AVX2's 256), 1 in the scalar baseline.
#if defined(FITMAT_KERNEL_WIDE) && defined(__AVX512F__)
#define FITMAT_KERNEL_LANES 16
#elif defined(FITMAT_KERNEL_WIDE)
#define FITMAT_KERNEL_LANES 8
#else
#define FITMAT_KERNEL_LANES 1
#endif

#if defined(_OPENMP) && defined(FITMAT_KERNEL_THREADS)
#define FM_PARALLEL_FOR _Pragma("omp parallel for schedule(dynamic)")
#define FM_PARALLEL_FOR_SIMD_STATIC _Pragma("omp parallel for simd schedule(static)")
#define FM_SIMD _Pragma("omp simd")
#define FM_SIMD_SUM_ACC _Pragma("omp simd reduction(+ : acc)")
#else
#define FM_PARALLEL_FOR
#define FM_PARALLEL_FOR_SIMD_STATIC
#define FM_SIMD
#define FM_SIMD_SUM_ACC
#endif

namespace fitmat::cpu::FITMAT_KERNEL_NS {

using namespace kernel;

namespace {

constexpr int kLanes = FITMAT_KERNEL_LANES;
// A variant's last block with fewer sets than this runs set by set instead, vectorised
// over the beam's sub-rays: padding it to kLanes lanes would waste most of them.
constexpr int kMinWide = 3;
// Beams per job of raw_power().
constexpr int kBeamChunk = 512;
// Steps per job of simulate().
constexpr int kStepRun = 8;

// W parameter sets of one variant, by lane: their BSDF constants and receiver fields.
// Lanes from `count` on repeat the last set and are never written out.
template <int W>
struct Lanes {
    uint family = 0, lobe = FM_NO_LOBE;
    bool two = false;                      // a second lobe of the lobe's family (every lane)
    bool noisy = false, speckled = false;  // receiver: threshold noise; speckle's tilt (any lane)
    int count = 0;
    int index[W]{};  // position of each lane's set in the batch
    float base[3][W]{}, extra[3][W]{}, extra2[3][W]{};
    float albedo[W]{}, threshold[W]{}, sigma[W]{}, speckle[W]{}, threshold_power[W]{}, ceiling_power[W]{};
    float clip_floor[W]{};  // below it speckle's clipped mean is min(P, C) (fm/sensor.h)

    void set(int l, int at, const ParamSet &p, SensorLaw law) {
        index[l] = at;
        const PreparedParams q = prepare_params(p, law, lobe);
        base[0][l] = q.base_k0;
        base[1][l] = q.base_k1;
        base[2][l] = q.base_k2;
        extra[0][l] = q.lobe_k0;
        extra[1][l] = q.lobe_k1;
        extra[2][l] = q.lobe_k2;
        extra2[0][l] = q.lobe2_k0;
        extra2[1][l] = q.lobe2_k1;
        extra2[2][l] = q.lobe2_k2;
        albedo[l] = q.albedo_scale;
        threshold[l] = q.threshold_digits;
        sigma[l] = q.threshold_sigma_digits;
        speckle[l] = q.speckle_shift_digits;
        threshold_power[l] = q.threshold_power;
        ceiling_power[l] = q.ceiling_power;
        clip_floor[l] = speckle_clip_floor(p, law, limits(l));
    }
    // The receiver's view of lane l: the fields fm/sensor.h reads. Without speckle the
    // shift is a constant 0, so the compiler drops the clipped-mean branch that a
    // vector loop would otherwise evaluate for every lane.
    template <bool Speckled>
    ParamSet receiver(int l) const {
        ParamSet p{};
        p.threshold_digits = threshold[l];
        p.threshold_sigma_digits = sigma[l];
        p.speckle_shift_digits = Speckled ? speckle[l] : 0.0f;
        return p;
    }
    Limits limits(int l) const { return Limits{threshold_power[l], ceiling_power[l]}; }
};

struct Blocks {
    std::vector<Lanes<kLanes>> wide;
    std::vector<Lanes<1>> narrow;
    int size() const { return static_cast<int>(wide.size() + narrow.size()); }
};

uint lobe_of(const ParamSet &p) { return p.lobe_family != FM_NO_LOBE && p.lobe_weight > 0 ? p.lobe_family : FM_NO_LOBE; }

template <int W>
Lanes<W> lanes_of(std::span<const ParamSet> params, const std::vector<int> &at, size_t first, int count, SensorLaw law) {
    Lanes<W> k;
    const ParamSet &p0 = params[at[first]];
    k.family = p0.family;
    k.lobe = lobe_of(p0);
    k.two = has_second_lobe(p0);
    k.noisy = p0.threshold_sigma_digits > 0;
    k.speckled = p0.speckle_shift_digits > 0;
    k.count = count;
    for (int l = 0; l < W; ++l) {
        const int i = at[first + size_t(std::min(l, count - 1))];
        k.set(l, i, params[i], law);
    }
    return k;
}

Blocks make_blocks(std::span<const ParamSet> params, SensorLaw law) {
    std::map<std::tuple<uint, uint, bool, bool, bool>, std::vector<int>> groups;
    for (int i = 0; i < static_cast<int>(params.size()); ++i) {
        const ParamSet &p = params[i];
        groups[{p.family, lobe_of(p), has_second_lobe(p), p.threshold_sigma_digits > 0, p.speckle_shift_digits > 0}].push_back(i);
    }
    Blocks b;
    for (const auto &[variant, at] : groups)
        for (size_t first = 0; first < at.size(); first += kLanes) {
            const int count = static_cast<int>(std::min<size_t>(kLanes, at.size() - first));
            if (kLanes > 1 && count >= kMinWide) {
                b.wide.push_back(lanes_of<kLanes>(params, at, first, count, law));
            } else {
                for (int l = 0; l < count; ++l) b.narrow.push_back(lanes_of<1>(params, at, first + size_t(l), 1, law));
            }
        }
    return b;
}

SubrayTerms terms_at(const TracedLayout &T, size_t i) {
    SubrayTerms t;
    t.s2 = T.sin2_theta[i];
    t.st = T.st[i];
    t.c2 = T.c2[i];
    t.t2 = T.t2[i];
    t.rt = T.rt[i];
    t.gm = T.gm[i];
    t.l1m = T.l1m[i];
    t.pad = 0.0f;
    return t;
}

// Each sub-ray's received power per unit BSDF, W sr, times its cell's measured factor at
// its angle (bilinear at texel centres, ../shared/MDL.md): neither depends on the
// parameter sets, so a call computes them once, into `out`, and every block's sets reuse
// them. Without factors they are the traced geometry terms themselves.
const float *compute_subray_weights(const TracedLayout &T, const FactorTable *f, std::vector<float> &out) {
    if (!f) return T.geometry.data();
    const std::int64_t n = static_cast<std::int64_t>(T.geometry.size());
    const uint rows = static_cast<uint>(f->rows);
    out.resize(T.geometry.size());
    // Restrict-qualified: with the vectors' members read through `out`'s stores, every
    // iteration reloaded them and waited on its own lookup.
    const float *__restrict geometry = T.geometry.data(), *__restrict theta = T.theta_deg.data(), *__restrict values = f->values.data();
    const uint *__restrict cells = T.cell.data();
    float *__restrict w = out.data();
    if (f->separable()) {   // float(cell_scale x row_scale) at each texel, as FactorTable::at
        const double *__restrict cs = f->cell_scale.data(), *__restrict rs = f->row_scale.data();
        FM_PARALLEL_FOR_SIMD_STATIC
        for (std::int64_t i = 0; i < n; ++i) {
            const uint cell = cells[i];
            const bool hit = cell != FM_NO_CELL;
            const TexelPair tp = texel_pair(theta[i], rows);
            const double c = cs[hit ? cell : 0u];
            const float factor = float(c * rs[tp.j0]) * (1.0f - tp.t) + float(c * rs[tp.j1]) * tp.t;
            w[i] = hit ? geometry[i] * factor : geometry[i];
        }
        return out.data();
    }
    FM_PARALLEL_FOR_SIMD_STATIC
    for (std::int64_t i = 0; i < n; ++i) {
        const uint cell = cells[i];
        const bool hit = cell != FM_NO_CELL;
        const TexelPair tp = texel_pair(theta[i], rows);
        const size_t col = size_t(hit ? cell : 0u) * rows;
        const float factor = values[col + tp.j0] * (1.0f - tp.t) + values[col + tp.j1] * tp.t;
        w[i] = hit ? geometry[i] * factor : geometry[i];
    }
    return out.data();
}

// The same, kept for the last kKeptWeights (layout, table) pairs each calling thread used: a
// fit's Nelder-Mead calls the engine again and again with one layout and one albedo's table.
// A layout's id names its rays for good (make_layout), and the table is compared whole,
// which costs a fraction of its lookups.
const float *subray_weights(const Layout &L, const TracedLayout &T, const FactorTable *f) {
    if (!f) return T.geometry.data();
    constexpr int kKeptWeights = 2;
    struct Kept {
        std::uint64_t layout = 0, used = 0;
        FactorTable table;
        std::vector<float> weights;
    };
    thread_local std::array<Kept, kKeptWeights> kept;
    thread_local std::uint64_t clock = 0;
    ++clock;
    Kept *slot = &kept[0];
    for (Kept &k : kept) {
        if (k.layout == L.id && L.id != 0 && k.weights.size() == T.geometry.size() && k.table == *f) {
            k.used = clock;
            return k.weights.data();
        }
        if (k.used < slot->used) slot = &k;
    }
    slot->layout = 0;   // until its weights are whole
    compute_subray_weights(T, f, slot->weights);
    slot->table = *f;
    slot->layout = L.id;
    slot->used = clock;
    return slot->weights.data();
}

template <uint F>
float eval(BsdfConsts k, SubrayTerms t) {
    if constexpr (F == FM_DIFFUSE_CLASSIC) return diffuse_classic_eval(k, t);
    else if constexpr (F == FM_DIFFUSE_FUJII) return diffuse_fujii_eval(k, t);
    else if constexpr (F == FM_SIMPLE_GLOSSY) return simple_glossy_eval(k, t);
    else if constexpr (F == FM_GGX_SMITH) return ggx_smith_eval(k, t);
    else return beckmann_smith_eval(k, t);
}

// A set's BSDF at a sub-ray: its base plus its lobe (and with Two its second lobe, of the
// same family), from their constants.
template <uint F, uint Lobe, bool Two>
float bsdf_of(BsdfConsts base, BsdfConsts lobe, BsdfConsts lobe2, SubrayTerms t) {
    float v = eval<F>(base, t);
    if constexpr (Lobe != FM_NO_LOBE) v += eval<Lobe>(lobe, t);
    if constexpr (Lobe != FM_NO_LOBE && Two) v += eval<Lobe>(lobe2, t);
    return v;
}

// Expected power of beam b before the receiver, W, for every lane: the sum over its
// sub-rays of BSDF x weight, times the albedo scale.
template <uint F, uint Lobe, bool Two, int W>
void shade_beam(const TracedLayout &T, const float *weight, int S, int b, const Lanes<W> &k, float *raw) {
    // The lanes' constants in local arrays: the vectoriser then sees plain unit-stride
    // accesses it can keep in registers across the sub-rays.
    float acc[W] = {}, b0[W], b1[W], b2[W], e0[W], e1[W], e2[W], f0[W], f1[W], f2[W];
    for (int l = 0; l < W; ++l) {
        b0[l] = k.base[0][l];
        b1[l] = k.base[1][l];
        b2[l] = k.base[2][l];
        e0[l] = k.extra[0][l];
        e1[l] = k.extra[1][l];
        e2[l] = k.extra[2][l];
        f0[l] = k.extra2[0][l];
        f1[l] = k.extra2[1][l];
        f2[l] = k.extra2[2][l];
    }
    for (int s = 0; s < S; ++s) {
        const size_t i = T.at(s, b);
        const SubrayTerms t = terms_at(T, i);
        const float g = weight[i];
        FM_SIMD
        for (int l = 0; l < W; ++l) acc[l] += bsdf_of<F, Lobe, Two>(BsdfConsts{b0[l], b1[l], b2[l]}, BsdfConsts{e0[l], e1[l], e2[l]}, BsdfConsts{f0[l], f1[l], f2[l]}, t) * g;
    }
    FM_SIMD
    for (int l = 0; l < W; ++l) raw[l] = acc[l] * k.albedo[l];
}

// The same for one set on beams [b0, b1) into raw[b - b0], vectorised across the beams:
// the traced layout is sub-ray-major, so each sub-ray's terms of consecutive beams are
// consecutive.
template <uint F, uint Lobe, bool Two>
void shade_beams(const TracedLayout &T, const float *weight, int S, int b0, int b1, const Lanes<1> &k, float *raw) {
    const BsdfConsts base{k.base[0][0], k.base[1][0], k.base[2][0]}, lobe{k.extra[0][0], k.extra[1][0], k.extra[2][0]},
        lobe2{k.extra2[0][0], k.extra2[1][0], k.extra2[2][0]};
    const int n = b1 - b0;
    for (int j = 0; j < n; ++j) raw[j] = 0.0f;
    for (int s = 0; s < S; ++s) {
        const size_t i0 = T.at(s, b0);
        FM_SIMD
        for (int j = 0; j < n; ++j) raw[j] += bsdf_of<F, Lobe, Two>(base, lobe, lobe2, terms_at(T, i0 + j)) * weight[i0 + j];
    }
    const float a = k.albedo[0];
    FM_SIMD
    for (int j = 0; j < n; ++j) raw[j] *= a;
}

// Beams [b0, b1) before the receiver into raw[(b - b0) * W + lane].
template <uint F, uint Lobe, bool Two, int W>
void shade(const TracedLayout &T, const float *weight, int S, int b0, int b1, const Lanes<W> &k, float *raw) {
    if constexpr (W == 1) shade_beams<F, Lobe, Two>(T, weight, S, b0, b1, k, raw);
    else
        for (int b = b0; b < b1; ++b) shade_beam<F, Lobe, Two>(T, weight, S, b, k, raw + size_t(b - b0) * W);
}

// Shades beams [b0, b1) with the block's variant (family, lobe, second lobe) as
// compile-time constants. A second lobe is compiled for the glossy lobes only (the
// families a lobe may be, lib/fitmat/model/bsdf.h).
template <int W>
void shade_variant(const Layout &L, const TracedLayout &T, const float *weight, const Lanes<W> &k, int b0, int b1, float *raw) {
    with_family(k.family, [&](auto family) {
        constexpr uint F = decltype(family)::value;
        auto with_lobe = [&](auto lobe) {
            constexpr uint Lb = decltype(lobe)::value;
            if constexpr (Lb == FM_SIMPLE_GLOSSY || Lb == FM_GGX_SMITH || Lb == FM_BECKMANN_SMITH) {
                if (k.two) {
                    shade<F, Lb, true>(T, weight, L.subrays, b0, b1, k, raw);
                    return;
                }
            }
            shade<F, Lb, false>(T, weight, L.subrays, b0, b1, k, raw);
        };
        if (k.lobe == FM_NO_LOBE) with_lobe(std::integral_constant<uint, FM_NO_LOBE>{});
        else with_family(k.lobe, with_lobe);
    });
}

// The receiver (fm/sensor.h) into rp/rq: with W lanes on one beam's lanes, raw[l]; with
// one lane on n beams, raw[i], the loop vectorised across them. Clips: speckle's clipped
// mean is evaluated (else min(P, C), for values below every lane's clip floor).
template <bool Noisy, bool Speckled, bool Clips, int W>
void receive_as(const Lanes<W> &k, SensorLaw law, const float *raw, float *rp, float *rq, int n) {
    if constexpr (W == 1) {
        const ParamSet p = k.template receiver<Speckled>(0);
        const Limits lim = k.limits(0);
        FM_SIMD
        for (int i = 0; i < n; ++i) {
            const Return r = Noisy ? sensor_noisy(p, law, lim, raw[i], Clips) : sensor_hard(p, law, lim, raw[i], Clips);
            rp[i] = r.power;
            rq[i] = r.prob;
        }
    } else {
        FM_SIMD
        for (int l = 0; l < W; ++l) {
            const ParamSet p = k.template receiver<Speckled>(l);
            const Return r = Noisy ? sensor_noisy(p, law, k.limits(l), raw[l], Clips) : sensor_hard(p, law, k.limits(l), raw[l], Clips);
            rp[l] = r.power;
            rq[l] = r.prob;
        }
    }
}

// Whether any of n values (lane i % W's) reaches its set's clip floor.
template <int W>
bool near_ceiling(const Lanes<W> &k, const float *raw, int n) {
    bool any = false;
    for (int i = 0; i < n; ++i) any |= raw[i] >= k.clip_floor[W == 1 ? 0 : i % W];
    return any;
}

// Beams per decision of the one-lane receiver whether speckle's clipped mean is needed.
constexpr int kClipBlock = 64;

template <bool Noisy, int W>
void receive_noise(const Lanes<W> &k, SensorLaw law, const float *raw, float *rp, float *rq, int n) {
    if (!k.speckled) return receive_as<Noisy, false, false>(k, law, raw, rp, rq, n);
    // With speckle, the clipped mean (two logs and two normal CDFs a value) only where a
    // value comes near the ceiling.
    for (int i = 0; i < n; i += kClipBlock) {
        const int m = std::min(kClipBlock, n - i);
        if (near_ceiling(k, raw + i, m)) receive_as<Noisy, true, true>(k, law, raw + i, rp + i, rq + i, m);
        else receive_as<Noisy, true, false>(k, law, raw + i, rp + i, rq + i, m);
    }
}

template <int W>
void receive(const Lanes<W> &k, SensorLaw law, const float *raw, float *rp, float *rq, int n = W) {
    if (k.noisy) receive_noise<true>(k, law, raw, rp, rq, n);
    else receive_noise<false>(k, law, raw, rp, rq, n);
}

// Expected returns of beams [b0, b1) into rp/rq, [beam - b0][lane]: every beam shaded
// (into rq), then the receiver on each beam's lanes, or with one lane across the beams.
template <int W>
void returns_of(const Layout &L, const TracedLayout &T, const float *weight, const Lanes<W> &k, int b0, int b1, float *rp, float *rq) {
    shade_variant(L, T, weight, k, b0, b1, rq);
    if constexpr (W == 1) receive(k, L.law, rq, rp, rq, b1 - b0);
    else
        for (int b = b0; b < b1; ++b) receive(k, L.law, rq + size_t(b - b0) * W, rp + size_t(b - b0) * W, rq + size_t(b - b0) * W);
}

// Grid row `row` (eqs. 2-3) for every lane from its beams' returns, rp/rq [beam - b0][lane]:
// the weighted sums of power and probability, and the expected returns.
template <int W>
void row_sums(const Layout &L, int row, const float *rp, const float *rq, int b0, float *sw, float *swp, float *h) {
    float a[W] = {}, ap[W] = {}, n[W] = {};  // local, so that they stay in registers
    const uint e0 = L.row_begin[row], e1 = L.row_begin[row + 1];
    for (uint e = e0; e < e1; ++e) {
        const float w = L.row_weight[e], m = L.row_samples[e];
        const size_t b = size_t(static_cast<int>(L.row_beam[e]) - b0) * W;
        FM_SIMD
        for (int l = 0; l < W; ++l) {
            a[l] += w * rq[b + l];
            ap[l] += w * rp[b + l];
            n[l] += m * rq[b + l];
        }
    }
    for (int l = 0; l < W; ++l) {
        sw[l] = a[l];
        swp[l] = ap[l];
        h[l] = n[l];
    }
}

// A grid value from a row's sums: power = weighted mean, hits = expected returns (a beam
// counts once per range sample in the row), missing = share of the row's samples lost.
template <int W>
void finish_row(const Layout &L, int row, const float *sw, const float *swp, const float *h, float *power, float *hits, float *missing) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float entries = L.row_entries[row];
    FM_SIMD
    for (int l = 0; l < W; ++l) {
        power[l] = sw[l] > 0 ? swp[l] / sw[l] : nan;
        hits[l] = h[l] / float(L.range_samples);
        missing[l] = entries > 0 ? 1.0f - h[l] / entries : nan;
    }
}

// One step of one block: its beams' returns, then its grid rows, by lane, then each
// lane's rows into its own grids.
template <int W>
void simulate_step(const Layout &L, const TracedLayout &T, const float *weight, const Lanes<W> &k, int st, bool stream, SimGrids &out) {
    const int b0 = static_cast<int>(L.step_begin[st]), b1 = static_cast<int>(L.step_begin[st + 1]), C = L.cells();
    thread_local std::vector<float> rp, rq, grid;
    rp.resize(size_t(b1 - b0) * W);
    rq.resize(rp.size());
    grid.resize(size_t(3) * C * W);
    float *power = grid.data(), *hits = power + size_t(C) * W, *missing = hits + size_t(C) * W;
    returns_of(L, T, weight, k, b0, b1, rp.data(), rq.data());
    for (int c = 0; c < C; ++c) {
        float sw[W], swp[W], h[W];
        row_sums<W>(L, st * C + c, rp.data(), rq.data(), b0, sw, swp, h);
        finish_row<W>(L, st * C + c, sw, swp, h, power + size_t(c) * W, hits + size_t(c) * W, missing + size_t(c) * W);
    }
    float *dst[3][W] = {};
    for (int l = 0; l < k.count; ++l) {
        const size_t at = out.at(k.index[l], st, 0);
        dst[0][l] = &out.power[at];
        dst[1][l] = &out.hits[at];
        dst[2][l] = &out.missing[at];
    }
    lanes::scatter<W>(power, C, k.count, dst[0], stream);
    lanes::scatter<W>(hits, C, k.count, dst[1], stream);
    lanes::scatter<W>(missing, C, k.count, dst[2], stream);
}

// Beams [b0, b1) of one block before the receiver into out[set * beams + beam].
template <int W>
void raw_chunk(const Layout &L, const TracedLayout &T, const float *weight, const Lanes<W> &k, int b0, int b1, std::vector<float> &out) {
    const size_t B = size_t(L.beams());
    thread_local std::vector<float> raw;
    raw.resize(size_t(b1 - b0) * W);
    shade_variant(L, T, weight, k, b0, b1, raw.data());
    for (int b = b0; b < b1; ++b)
        for (int l = 0; l < k.count; ++l) out[size_t(k.index[l]) * B + b] = raw[size_t(b - b0) * W + l];
}

} // namespace

int lanes() { return kLanes; }

void beams(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, BeamReturns &out) {
    out.power.resize(L.beams());
    out.prob.resize(L.beams());
    const std::vector<int> at{0};
    const Lanes<1> k = lanes_of<1>({&p, 1}, at, 0, 1, L.law);
    if (L.beams() > 0) returns_of(L, T, subray_weights(L, T, f), k, 0, L.beams(), out.power.data(), out.prob.data());
}

void simulate(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out) {
    const int P = static_cast<int>(params.size()), St = L.steps, C = L.cells();
    out.params = P;
    out.steps = St;
    out.cells = C;
    out.power.resize(size_t(P) * St * C);  // every entry is written below; reused storage stays
    out.hits.resize(out.power.size());
    out.missing.resize(out.power.size());
    const Blocks blocks = make_blocks(params, L.law);
    const int wide = static_cast<int>(blocks.wide.size()), nb = blocks.size();
    // A job is one block over kStepRun consecutive steps, and jobs run step-run-major.
    // Consecutive jobs share their steps, so a core finds those steps' sub-ray terms
    // (about 80 KB a step on the standard experiment) still in its cache for the next
    // block; within a job each lane's grids are written as one contiguous run of steps.
    // With fewer blocks than that (a fit's or a diagnosis's single set), a job is one step,
    // so that the threads share steps of unequal cost evenly.
    const int len = nb >= kStepRun ? kStepRun : 1, runs = (St + len - 1) / len, jobs = nb * runs;
    const float *weight = subray_weights(L, T, f);
    const bool stream = lanes::stream_output(3 * out.power.size() * sizeof(float));
    FM_PARALLEL_FOR
    for (int job = 0; job < jobs; ++job) {
        const int run = job / nb, blk = job % nb;
        for (int st = run * len; st < std::min(St, (run + 1) * len); ++st) {
            if (blk < wide) simulate_step(L, T, weight, blocks.wide[blk], st, stream, out);
            else simulate_step(L, T, weight, blocks.narrow[blk - wide], st, stream, out);
        }
        if (stream) lanes::fence();
    }
}

void raw_power(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, std::vector<float> &out) {
    const int P = static_cast<int>(params.size()), B = L.beams();
    out.assign(size_t(P) * B, 0.0f);
    const Blocks blocks = make_blocks(params, L.law);
    const int wide = static_cast<int>(blocks.wide.size()), chunks = (B + kBeamChunk - 1) / kBeamChunk, jobs = blocks.size() * chunks;
    const float *weight = subray_weights(L, T, f);
    FM_PARALLEL_FOR
    for (int job = 0; job < jobs; ++job) {
        const int blk = job / chunks, b0 = (job % chunks) * kBeamChunk, b1 = std::min(B, b0 + kBeamChunk);
        if (blk < wide) raw_chunk(L, T, weight, blocks.wide[blk], b0, b1, out);
        else raw_chunk(L, T, weight, blocks.narrow[blk - wide], b0, b1, out);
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
    const std::vector<int> first{0};
    const Lanes<1> receiver = lanes_of<1>({&sensor, 1}, first, 0, 1, L.law);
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
        count[row] = static_cast<int>(L.row_entries[row]);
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
            if (!have_returns) {  // every beam through the receiver, vectorised across them
                for (int b = 0; b < L.beams(); ++b) rq[b] = scale * power[b];
                receive(receiver, L.law, rq.data(), rp.data(), rq.data(), L.beams());
                have_returns = true;
            }
            float sw, swp, h;
            row_sums<1>(L, row, rp.data(), rq.data(), 0, &sw, &swp, &h);
            finish_row<1>(L, row, &sw, &swp, &h, &out.power[at], &out.hits[at], &out.missing[at]);
        }
    }
}

} // namespace fitmat::cpu::FITMAT_KERNEL_NS
