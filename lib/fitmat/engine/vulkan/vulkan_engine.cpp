#include <fitmat/engine/engine.h>
#include <fitmat/engine/lanes.h>
#include <fitmat/engine/vulkan/context.h>
#include <fitmat/engine/vulkan/shaders.h>
#include <fitmat/core/error.h>
#include <fitmat/core/parallel.h>

#include <algorithm>
#include <array>
#include <bit>
#include <limits>
#include <map>
#include <tuple>
#include <numeric>
#include <cmath>
#include <memory>
#include <mutex>
#include <vector>

#include <omp.h>

namespace fitmat {

namespace {

using vk::Buffer;

struct TracePush { std::uint32_t total, subrays, triangles, material_n; float k; };
struct BeamsPush { std::uint32_t beams, subrays, param_offset, rows; kernel::SensorLaw law; std::uint32_t param_count, per_invocation; };

// The specialisation of beams.comp a parameter set needs (constant_id 0..8 and 10; the sub-ray
// count, raw and single are the call's, the beams per invocation the engine's).
struct Variant {
    std::uint32_t family, lobe, noisy, factors, subrays = 0, raw = 0, speckle = 0, single = 0, beams = 1, two = 0;
    auto operator<=>(const Variant &) const = default;
};

Variant variant_of(const ParamSet &p, bool factors) {
    bool lobe = p.lobe_family != kernel::FM_NO_LOBE && p.lobe_weight > 0;
    Variant v{p.family, lobe ? p.lobe_family : kernel::FM_NO_LOBE, p.threshold_sigma_digits > 0 ? 1u : 0u, factors ? 1u : 0u};
    v.speckle = p.speckle_shift_digits > 0 ? 1u : 0u;
    v.two = kernel::has_second_lobe(p) ? 1u : 0u;
    return v;
}
struct GridPush { std::uint32_t rows, beams, param_count, rows_per_invocation, row_stride; };
struct EvaluatePush { std::uint32_t count, grid, rows; float value, roughness, k, log_scale, log_base, max_digits, lobe_weight, lobe_roughness, lobe2_weight, lobe2_roughness; };

// Parameter sets per uniform-buffer binding (64 B each: 48 KiB, within the uniform range of
// every desktop device, 64 KiB; beams.comp declares the same size).
constexpr std::size_t kUniformParams = 768;

// Device memory a batch chunk may take for its per-beam and per-cell outputs.
constexpr std::size_t kChunkBytes = std::size_t(256) << 20;

// Rows (or beams) per piece of the host's copy of a chunk's results, and the blocks of 8
// sets from which the copy runs on all cores. Below that it stays on one: when it ran as an
// OpenMP loop, whose threads spin after it, a call at P = 1 went from 5 to 7 ms.
constexpr int kCopyTile = 1024;
constexpr int kParallelCopyBlocks = 16;

// Threads for the host's copy of `blocks` blocks of 8 sets: as many as OpenMP would use
// (OMP_NUM_THREADS, else the cores), or one for a small copy.
int copy_threads(int blocks) { return blocks >= kParallelCopyBlocks ? omp_get_max_threads() : 1; }

// Rows of the grid one grid.comp invocation walks.
constexpr std::uint32_t kGridRows = 64;

// Where beam b's return for parameter set q of a chunk is: blocks of 8 sets, each beam's
// 8 side by side (beams.comp, grid.comp), so that both passes touch neighbouring memory.
std::size_t returns_index(std::size_t b, std::size_t q, std::size_t beams) { return ((q / 8) * beams + b) * 8 + q % 8; }

// Sets per chunk for a batch of n when a chunk holds at most `most`: as few chunks, of
// sizes as equal as blocks of 8 allow (1024 sets were 581 + 443 on the bench's layout;
// now 512 + 512, whose variant runs of 256 fill beams.comp's invocations).
std::size_t balanced(std::size_t n, std::size_t most) {
    if (n <= most) return std::max<std::size_t>(n, 1);
    const std::size_t chunks = (n + most - 1) / most, even = (n + chunks - 1) / chunks;
    return std::min(most, (even + 7) / 8 * 8);
}

// A tile of m rows of grid.comp's hit counts, 8 sets side by side, as the grids' hits
// (expected returns: grid.comp counts each range sample, hence `scale`) and missing
// fractions (the share of a row's entries without a return; NaN where it has none).
void derive_hits(const float *counts, const float *entries, float scale, int m, float *hits, float *missing) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    for (int i = 0; i < m; ++i)
        for (int k = 0; k < 8; ++k) {
            const float c = counts[8 * i + k];
            hits[8 * i + k] = c * scale;
            missing[8 * i + k] = entries[i] > 0 ? 1.0f - c / entries[i] : nan;
        }
}

// A stride through n row groups that visits each once (coprime with n), near n / phi, so
// that any contiguous run of workgroups takes row groups from all over the grid (grid.comp).
std::uint32_t golden_stride(std::uint32_t n) {
    std::uint32_t s = std::max<std::uint32_t>(1, static_cast<std::uint32_t>(std::lround(0.6180339887 * n)));
    while (std::gcd(s, n) != 1) ++s;
    return s;
}

std::uint32_t groups(std::size_t n) { return static_cast<std::uint32_t>((n + 63) / 64); }

template <class T> std::unique_ptr<Buffer> upload(vk::Context &ctx, const std::vector<T> &v) {
    auto b = std::make_unique<Buffer>(ctx, v.size() * sizeof(T));
    b->write(v.data(), v.size() * sizeof(T));
    return b;
}

class VulkanEngine final : public Engine {
public:
    VulkanEngine(int device_index, bool validation, VulkanShape shape)
        : ctx_(device_index, validation),
          trace_(ctx_, vk::shader("trace"), 6, sizeof(TracePush)),
          cpu_shape_(shape == VulkanShape::cpu || (shape == VulkanShape::device && ctx_.info().type == VK_PHYSICAL_DEVICE_TYPE_CPU)),
          // A CPU driver is fastest when one invocation reuses its reads for many
          // parameter sets and beams; a GPU wants many invocations in flight.
          per_invocation_(cpu_shape_ ? 256u : 4u),
          beams_per_invocation_(cpu_shape_ ? 4u : 1u),
          // The workgroup sizes of beams.comp and grid.comp; their pipelines are made on
          // first use (beams_pipeline, grid_pipeline).
          group_width_(cpu_shape_ ? 8u : 64u),
          shape_note_(shape == VulkanShape::device ? "" : cpu_shape_ ? " (a CPU driver's dispatch shape)" : " (a GPU's dispatch shape)") {}

    std::string name() const override { return "vulkan"; }
    std::string device() const override { return ctx_.info().name + shape_note_; }
    std::vector<std::string> validation_messages() const { return ctx_.messages(); }

    SimGrids simulate(const Layout &L, std::span<const ParamSet> params, const FactorTable *f) override {
        SimGrids out;
        simulate_into(L, params, f, out);
        return out;
    }

    void simulate_into(const Layout &L, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out) override {
        check_batch_size(L, params.size());
        std::lock_guard lock(mutex_);
        prepare(L, f);
        const int P = static_cast<int>(params.size()), rows = L.steps * L.cells();
        out.params = P;
        out.steps = L.steps;
        out.cells = L.cells();
        out.power.resize(std::size_t(P) * rows);  // every entry is copied below; reused storage stays
        out.hits.resize(out.power.size());
        out.missing.resize(out.power.size());
        const int chunk = static_cast<int>(balanced(P, chunk_size(L)));
        for (int p0 = 0; p0 < P; p0 += chunk) {
            const int n = std::min(chunk, P - p0);
            std::vector<int> order = run_chunk(L, params.subspan(p0, n), f != nullptr);
            // grid.comp writes planes [power, hits][set / 8][row][set % 8]: each block of 8
            // sets is read in tiles of rows and transposed into the sets' 8 grids, on all
            // cores (a single-thread copy was a seventh of a call's time on lavapipe), by
            // threads that end with it (run_jobs: OpenMP's would spin in the driver's way).
            const float *g = static_cast<const float *>(grid_out_->data());
            const std::size_t plane = std::size_t(n + 7) / 8 * 8 * rows;
            const int blocks = (n + 7) / 8, tiles = (rows + kCopyTile - 1) / kCopyTile;
            const bool stream = lanes::stream_output(3 * out.power.size() * sizeof(float));
            run_jobs(blocks * tiles, copy_threads(blocks), [&](int job) {
                const int blk = job / tiles, i0 = job % tiles * kCopyTile, m = std::min(kCopyTile, rows - i0);
                const float *power = g + (std::size_t(blk) * rows + i0) * 8;
                thread_local std::vector<float> tile(2 * 8 * kCopyTile);
                float *hits = tile.data(), *missing = hits + 8 * kCopyTile;
                derive_hits(power + plane, L.row_entries.data() + i0, 1.0f / float(L.range_samples), m, hits, missing);
                float *to[3][8] = {};
                const int count = std::min(8, n - 8 * blk);
                for (int k = 0; k < count; ++k) {
                    const std::size_t at = std::size_t(p0 + order[8 * blk + k]) * rows + i0;
                    to[0][k] = &out.power[at];
                    to[1][k] = &out.hits[at];
                    to[2][k] = &out.missing[at];
                }
                lanes::scatter<8>(power, m, count, to[0], stream);
                lanes::scatter<8>(hits, m, count, to[1], stream);
                lanes::scatter<8>(missing, m, count, to[2], stream);
                if (stream) lanes::fence();
            });
        }
    }

    BeamReturns beams(const Layout &L, const ParamSet &p, const FactorTable *f) override {
        std::lock_guard lock(mutex_);
        prepare(L, f);
        BeamReturns out;
        out.power.resize(L.beams());
        out.prob.resize(L.beams());
        if (L.beams() == 0) return out;
        run_chunk(L, {&p, 1}, f != nullptr);
        const float *r = static_cast<const float *>(returns_->data());
        for (int b = 0; b < L.beams(); ++b) {
            const std::size_t i = returns_index(b, 0, L.beams());
            out.power[b] = single_ ? r[i] : r[2 * i];
            out.prob[b] = single_ ? (r[i] > 0 ? 1.0f : 0.0f) : r[2 * i + 1];
        }
        return out;
    }

    std::vector<float> beam_power(const Layout &L, std::span<const ParamSet> params, const FactorTable *f) override {
        std::lock_guard lock(mutex_);
        prepare(L, f);
        const std::size_t B = L.beams(), P = params.size();
        std::vector<float> out(P * B, 0.0f);
        if (B == 0) return out;
        const std::size_t chunk = balanced(P, chunk_size(L));
        for (std::size_t p0 = 0; p0 < P; p0 += chunk) {
            const std::size_t n = std::min(chunk, P - p0);
            std::vector<int> order = run_chunk(L, params.subspan(p0, n), f != nullptr, true);
            const float *r = static_cast<const float *>(returns_->data());
            // Blocks of 8 sets in tiles of beams, as simulate_into copies its grids.
            const std::size_t blocks = (n + 7) / 8, tiles = (B + kCopyTile - 1) / kCopyTile;
            run_jobs(static_cast<int>(blocks * tiles), copy_threads(static_cast<int>(blocks)), [&](int job) {
                const std::size_t blk = job / tiles, b0 = job % tiles * kCopyTile, b1 = std::min<std::size_t>(b0 + kCopyTile, B);
                for (std::size_t k = 8 * blk; k < std::min(8 * blk + 8, n); ++k)
                    for (std::size_t b = b0; b < b1; ++b) out[(p0 + order[k]) * B + b] = r[2 * returns_index(b, k, B)];
            });
        }
        return out;
    }

    void evaluate(const HitMaterial &m, const float *u, const float *v, const float *theta_deg, const float *range_m, std::size_t count,
                  float *power, float *digits) {
        if (count == 0) return;
        std::lock_guard lock(mutex_);
        const bool factors = !m.factors.empty();
        if (m.factors.size() > ctx_.max_texel_elements())
            throw Error(ErrorKind::device, "Vulkan: the material's " + std::to_string(m.factors.size()) +
                                           " factor values exceed the device's texel-buffer size (" +
                                           std::to_string(ctx_.max_texel_elements()) + "); use the cpu backend");
        const std::uint32_t lobe = m.lobe_family != kernel::FM_NO_LOBE && m.lobe_weight > 0 ? m.lobe_family : kernel::FM_NO_LOBE;
        auto &pipeline = evaluate_[{m.family, factors ? 1u : 0u, lobe}];
        if (!pipeline) {
            std::uint32_t spec[] = {m.family, factors ? 1u : 0u, lobe};
            pipeline = std::make_unique<vk::Pipeline>(ctx_, vk::shader("evaluate"), 3, sizeof(EvaluatePush), spec, 0u, 0b011u /* texel buffers */);
        }
        // The factor table stays on the device while the same material is evaluated again,
        // as an embedding simulator does every frame.
        const Buffer *before = hit_factors_.get();
        ensure(hit_factors_, std::max<std::size_t>(m.factors.size_bytes(), 16));
        const bool same = m.factors_id != 0 && m.factors_id == hit_factors_id_ && hit_factors_.get() == before;
        if (factors && !same) hit_factors_->write(m.factors.data(), m.factors.size_bytes());
        hit_factors_id_ = factors ? m.factors_id : 0;
        // Dispatches of at most 2^20 hits: 16 MiB in, 8 MiB out, within any group count (and
        // within the device's texel-buffer size, which may be as small as 65,536).
        const std::size_t chunk = std::min({count, std::size_t(1) << 20, ctx_.max_texel_elements()});
        ensure(hit_in_, chunk * 16);
        ensure(hit_out_, chunk * 8);
        for (std::size_t i0 = 0; i0 < count; i0 += chunk) {
            const std::size_t n = std::min(chunk, count - i0);
            auto *in = static_cast<float *>(hit_in_->data());
            for (std::size_t i = 0; i < n; ++i) {
                in[4 * i] = u[i0 + i];
                in[4 * i + 1] = v[i0 + i];
                in[4 * i + 2] = theta_deg[i0 + i];
                in[4 * i + 3] = range_m[i0 + i];
            }
            EvaluatePush push{static_cast<std::uint32_t>(n), static_cast<std::uint32_t>(m.grid),
                              factors ? static_cast<std::uint32_t>(m.rows) : 0u, m.value, m.roughness, float(m.radiometric_constant),
                              float(std::log(m.power_scale)), float(std::log(m.power_base)), float(m.max_digits), m.lobe_weight,
                              m.lobe_roughness, lobe != kernel::FM_NO_LOBE ? m.lobe2_weight : 0.0f, m.lobe2_roughness};
            vk::BufferView b[] = {{hit_in_.get(), VK_FORMAT_R32G32B32A32_SFLOAT, n * 16},
                                  {hit_factors_.get(), VK_FORMAT_R32_SFLOAT, factors ? m.factors.size_bytes() : 16},
                                  hit_out_.get()};
            VkCommandBuffer cmd = ctx_.begin();
            pipeline->reset_sets();
            pipeline->record(cmd, b, &push, groups(n), 1);
            ctx_.submit_and_wait(cmd);
            const float *r = static_cast<const float *>(hit_out_->data());
            for (std::size_t i = 0; i < n; ++i) {
                if (power) power[i0 + i] = r[2 * i];
                if (digits) digits[i0 + i] = r[2 * i + 1];
            }
        }
    }

private:
    void prepare(const Layout &L, const FactorTable *f) {
        check_factor_table(L, f);
        const std::size_t values = f ? std::size_t(f->cells) * std::size_t(f->rows) : 0;
        if (values > ctx_.max_texel_elements())
            throw Error(ErrorKind::device, "Vulkan: the factor table's " + std::to_string(values) +
                                           " values exceed the device's texel-buffer size (" +
                                           std::to_string(ctx_.max_texel_elements()) + "); use the cpu backend");
        if (f) {
            factors_ = f->separable() ? upload(ctx_, expanded_values(*f)) : upload(ctx_, f->values);
            factor_rows_ = static_cast<std::uint32_t>(f->rows);
        } else if (!factors_) {
            factors_ = std::make_unique<Buffer>(ctx_, 16);
        }
        if (layout_id_ == L.id) return;
        const std::size_t beam_groups = (std::size_t(L.beams()) + group_width_ - 1) / group_width_;  // beams.comp's, at one beam each
        if (beam_groups > ctx_.max_groups_x())
            throw Error(ErrorKind::device, "Vulkan: the layout's " + std::to_string(L.beams()) + " beams need " + std::to_string(beam_groups) +
                                           " workgroups, past the device's " + std::to_string(ctx_.max_groups_x()) + "; use --backend cpu");
        layout_id_ = 0;
        tris_ = upload(ctx_, L.mesh.triangles);
        poses_ = upload(ctx_, L.sensor_to_sample);
        raster_ = upload(ctx_, L.raster);
        pattern_ = upload(ctx_, L.pattern);
        std::vector<std::uint32_t> info(std::size_t(L.beams()) * 2);
        for (int b = 0; b < L.beams(); ++b) {
            info[2 * b] = L.beam_raster[b];
            info[2 * b + 1] = static_cast<std::uint32_t>(L.step_of(b));
        }
        beam_info_ = upload(ctx_, info);
        row_begin_ = upload(ctx_, L.row_begin);
        // The matrix entries as (beam | (samples - 1) << 28, weight bits) pairs: one texel
        // fetch each in grid.comp. make_layout allows at most 16 range samples.
        if (L.beams() >= (1 << 28)) throw Error(ErrorKind::device, "Vulkan: more than 2^28 beams in a layout; use --backend cpu");
        std::vector<std::uint32_t> entries(2 * L.row_beam.size());
        for (std::size_t e = 0; e < L.row_beam.size(); ++e) {
            entries[2 * e] = L.row_beam[e] | (static_cast<std::uint32_t>(L.row_samples[e]) - 1u) << 28;
            entries[2 * e + 1] = std::bit_cast<std::uint32_t>(L.row_weight[e]);
        }
        entries_ = upload(ctx_, entries);
        const std::size_t total = std::size_t(L.beams()) * L.subrays;
        if (total > ctx_.max_texel_elements())  // beams.comp reads the sub-ray hits as texels
            throw Error(ErrorKind::device, "Vulkan: the layout's " + std::to_string(total) + " sub-rays exceed the device's texel-buffer size (" +
                                           std::to_string(ctx_.max_texel_elements()) + "); use fewer sub-rays or --backend cpu");
        hits_ = std::make_unique<Buffer>(ctx_, total * sizeof(kernel::SubrayHit));
        if (total > 0) {
            TracePush push{static_cast<std::uint32_t>(total), static_cast<std::uint32_t>(L.subrays),
                           static_cast<std::uint32_t>(L.mesh.triangles.size()), static_cast<std::uint32_t>(L.material_n), L.law.radiometric_k};
            vk::BufferView b[] = {tris_.get(), poses_.get(), raster_.get(), pattern_.get(), beam_info_.get(), hits_.get()};
            VkCommandBuffer cmd = ctx_.begin();
            trace_.reset_sets();
            trace_.record(cmd, b, &push, groups(total), 1);
            ctx_.submit_and_wait(cmd);
        }
        layout_id_ = L.id;
    }

    // Parameter sets per chunk: within kChunkBytes of returns and grids, and within the
    // device's texel-buffer size for the returns (in blocks of 8 sets, two sets a texel, as
    // grid.comp reads them), and within the dispatch limit (four sets an invocation).
    std::size_t chunk_size(const Layout &L) const {
        const std::size_t B = std::max(L.beams(), 1), rows = std::size_t(L.steps) * L.cells();
        if (L.row_beam.size() > ctx_.max_texel_elements())
            throw Error(ErrorKind::device, "Vulkan: the grid's " + std::to_string(L.row_beam.size()) +
                                           " weight entries exceed the device's texel-buffer size (" +
                                           std::to_string(ctx_.max_texel_elements()) + "); use a smaller grid or --backend cpu");
        std::size_t by_texels = 2 * ctx_.max_texel_elements() / B / 8 * 8;
        if (by_texels == 0)
            throw Error(ErrorKind::device, "Vulkan: " + std::to_string(B) + " beams exceed the device's texel-buffer size (" +
                                           std::to_string(ctx_.max_texel_elements()) + "); use --backend cpu");
        std::size_t n = std::min({kChunkBytes / (B * 8 + rows * 12), by_texels, std::size_t(ctx_.max_groups_x()) * group_width_ * 8});
        return std::max<std::size_t>(n, 1);
    }

    void ensure(std::unique_ptr<Buffer> &b, std::size_t bytes) {
        if (!b || b->size() < bytes) {
            b.reset();
            b = std::make_unique<Buffer>(ctx_, bytes);
        }
    }

    vk::Pipeline &grid_pipeline(std::uint32_t packed, std::uint32_t single) {
        auto &p = grid_[{packed, single}];
        if (!p) {
            std::uint32_t spec[] = {packed, group_width_, single};
            p = std::make_unique<vk::Pipeline>(ctx_, vk::shader("grid"), 4, sizeof(GridPush), spec, 0u, 0b0111u /* texel buffers */);
        }
        return *p;
    }

    vk::Pipeline &beams_pipeline(const Variant &v) {
        auto &p = beams_[v];
        if (!p) {
            std::uint32_t spec[] = {v.family, v.lobe, v.noisy, v.factors, v.subrays, v.raw, v.speckle, v.single, v.beams, group_width_, v.two};
            p = std::make_unique<vk::Pipeline>(ctx_, vk::shader("beams"), 4, sizeof(BeamsPush), spec, 1u /* params: uniform */,
                                               0b0110u /* hits, factors: texel buffers */);
        }
        return *p;
    }

    // Runs one chunk with its parameter sets grouped by shader variant; returns, for each
    // position of the grouped order, the index of the parameter set in `params`.
    std::vector<int> run_chunk(const Layout &L, std::span<const ParamSet> params, bool use_factors, bool raw = false) {
        const std::size_t n = params.size(), B = std::size_t(L.beams()), rows = std::size_t(L.steps) * L.cells();
        std::vector<int> order(n);
        std::iota(order.begin(), order.end(), 0);
        std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
            return variant_of(params[a], use_factors) < variant_of(params[b], use_factors);
        });
        std::vector<ParamSet> sorted(n);
        std::vector<kernel::PreparedParams> prepared(n);
        for (std::size_t k = 0; k < n; ++k) {
            sorted[k] = params[order[k]];
            prepared[k] = kernel::prepare_params(sorted[k], L.law, variant_of(sorted[k], use_factors).lobe);
        }
        // Parameter sets reach the shader as uniform buffers (read without a storage
        // buffer's per-lane loop, beams.comp says how): runs of one variant, at most
        // kUniformParams each, packed at the device's uniform-offset alignment.
        struct Run { std::size_t k0, count, offset; Variant v; };
        std::vector<Run> runs;
        std::size_t bytes = 0;
        for (std::size_t k0 = 0; k0 < n;) {
            Variant v = variant_of(sorted[k0], use_factors);
            std::size_t k1 = k0 + 1;
            while (k1 < n && k1 - k0 < kUniformParams && variant_of(sorted[k1], use_factors) == v) ++k1;
            runs.push_back({k0, k1 - k0, bytes, v});
            bytes += ((k1 - k0) * sizeof(kernel::PreparedParams) + ctx_.uniform_alignment() - 1) / ctx_.uniform_alignment() * ctx_.uniform_alignment();
            k0 = k1;
        }
        ensure(params_, bytes + kUniformParams * sizeof(kernel::PreparedParams));  // every binding sees a full range
        for (const Run &r : runs) params_->write(&prepared[r.k0], r.count * sizeof(kernel::PreparedParams), r.offset);
        const std::size_t slots = std::max<std::size_t>((n + 7) / 8 * 8 * B, 1);
        ensure(returns_, slots * 8);
        ensure(grid_out_, (n + 7) / 8 * 8 * rows * 8);
        // One float a return when no set has a noisy threshold (beams.comp's SINGLE).
        single_ = !raw && std::none_of(runs.begin(), runs.end(), [](const Run &r) { return r.v.noisy != 0; });
        VkCommandBuffer cmd = ctx_.begin();
        for (auto &[v, p] : beams_) p->reset_sets();
        for (auto &[k, p] : grid_) p->reset_sets();
        vk::Pipeline &grid = grid_pipeline(L.range_samples > 1 ? 1u : 0u, single_ ? 1u : 0u);
        if (B > 0) {
            for (const Run &r : runs) {
                const auto count = static_cast<std::uint32_t>(r.count);
                // The run's sets split evenly over its rows of workgroups: lavapipe gives
                // each thread a contiguous range of a dispatch's workgroups, so 256 + 35
                // sets left one of two threads with nearly all the work.
                // Each row takes a multiple of 4 sets, as beams.comp stores them: sets stored
                // one at a time then occur only at a run's start and end.
                std::uint32_t rows_y = (count + per_invocation_ - 1) / per_invocation_;
                const std::uint32_t per = ((count + rows_y - 1) / rows_y + 3) / 4 * 4;
                rows_y = (count + per - 1) / per;
                vk::BufferView bb[] = {{params_.get(), r.offset, kUniformParams * sizeof(kernel::PreparedParams)},
                                       {hits_.get(), VK_FORMAT_R32G32B32A32_UINT, B * L.subrays * sizeof(kernel::SubrayHit)},
                                       {factors_.get(), VK_FORMAT_R32_SFLOAT, factors_->size() / 4 * 4}, returns_.get()};
                BeamsPush bp{static_cast<std::uint32_t>(B), static_cast<std::uint32_t>(L.subrays), static_cast<std::uint32_t>(r.k0),
                             factor_rows_, L.law, count, per};
                Variant v = r.v;
                v.subrays = static_cast<std::uint32_t>(L.subrays);
                v.raw = raw ? 1u : 0u;
                v.single = single_ ? 1u : 0u;
                // Several beams an invocation only without a lobe or a noisy threshold: the
                // sets' code is written out once per beam, and with either the compile time of a
                // pipeline grew from 0.6 to 6.7 s at 8 beams (lavapipe, ggx with a lobe).
                v.beams = v.lobe == kernel::FM_NO_LOBE && v.noisy == 0 ? beams_per_invocation_ : 1u;
                const std::size_t per_group = std::size_t(v.beams) * group_width_;  // within the groups (prepare)
                beams_pipeline(v).record(cmd, bb, &bp, static_cast<std::uint32_t>((B + per_group - 1) / per_group), rows_y);
            }
            ctx_.barrier(cmd);
        }
        // Lanes over parameter sets, kGridRows rows an invocation: few workgroups (a CPU
        // driver pays for each), and each invocation reads a row's entries once for its 8 sets.
        const std::size_t per = std::max<std::size_t>(kGridRows, (rows + ctx_.max_groups_y() - 1) / ctx_.max_groups_y());
        const auto row_groups = static_cast<std::uint32_t>((rows + per - 1) / per);
        GridPush gp{static_cast<std::uint32_t>(rows), static_cast<std::uint32_t>(B), static_cast<std::uint32_t>(n), static_cast<std::uint32_t>(per),
                    golden_stride(row_groups)};
        const std::size_t entries = L.row_beam.size();
        vk::BufferView gb[] = {{returns_.get(), VK_FORMAT_R32G32B32A32_SFLOAT, slots * (single_ ? 4 : 8)},
                               {row_begin_.get(), VK_FORMAT_R32_UINT, (rows + 1) * 4},
                               {entries_.get(), VK_FORMAT_R32G32_UINT, std::max<std::size_t>(entries, 1) * 8},
                               grid_out_.get()};
        if (!raw)  // eight sets an invocation (grid.comp)
            grid.record(cmd, gb, &gp, static_cast<std::uint32_t>(((n + 7) / 8 + group_width_ - 1) / group_width_), row_groups);
        ctx_.submit_and_wait(cmd);
        return order;
    }

    std::mutex mutex_;
    vk::Context ctx_;
    vk::Pipeline trace_;
    bool cpu_shape_;                     // a CPU driver's dispatch shape (VulkanShape)
    std::uint32_t per_invocation_;       // parameter sets a beams.comp invocation evaluates
    std::uint32_t beams_per_invocation_; // beams.comp's BEAMS (constant_id 8) where a variant allows it
    std::uint32_t group_width_;          // beams.comp's and grid.comp's workgroup size (constant_id 9 and 1)
    std::string shape_note_;             // what device() adds where the shape was forced
    std::map<std::pair<std::uint32_t, std::uint32_t>, std::unique_ptr<vk::Pipeline>> grid_;  // by (packed, single)
    std::map<Variant, std::unique_ptr<vk::Pipeline>> beams_;
    bool single_ = false;  // the last chunk's returns are one float each (beams.comp's SINGLE)
    std::uint64_t layout_id_ = 0;
    std::uint32_t factor_rows_ = 90;
    std::unique_ptr<Buffer> tris_, poses_, raster_, pattern_, beam_info_, hits_, row_begin_, entries_;
    std::unique_ptr<Buffer> factors_, params_, returns_, grid_out_;
    std::map<std::tuple<std::uint32_t, std::uint32_t, std::uint32_t>, std::unique_ptr<vk::Pipeline>> evaluate_;  // by (family, factors, lobe)
    std::unique_ptr<Buffer> hit_in_, hit_out_, hit_factors_;
    std::uint64_t hit_factors_id_ = 0;   // HitMaterial::factors_id of what hit_factors_ holds
};

} // namespace

std::unique_ptr<Engine> make_vulkan_engine(int device_index, bool validation, VulkanShape shape) {
    return std::make_unique<VulkanEngine>(device_index, validation, shape);
}

bool vulkan_evaluate_hits(Engine &engine, const HitMaterial &material, const float *u, const float *v, const float *theta_deg,
                          const float *range_m, std::size_t count, float *power, float *digits) {
    auto *vulkan = dynamic_cast<VulkanEngine *>(&engine);
    if (!vulkan) return false;
    vulkan->evaluate(material, u, v, theta_deg, range_m, count, power, digits);
    return true;
}

std::vector<std::string> vulkan_validation_messages(const Engine &engine) {
    if (auto *v = dynamic_cast<const VulkanEngine *>(&engine)) return v->validation_messages();
    return {};
}

} // namespace fitmat
