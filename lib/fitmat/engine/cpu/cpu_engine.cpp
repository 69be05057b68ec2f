#include "cpu_kernels.h"

#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>
#include <fitmat/engine/ray_hits.h>

#include <omp.h>

#include <array>
#include <map>
#include <memory>
#include <mutex>
#include <thread>

namespace fitmat {

namespace cpu {

void trace(const Layout &L, TracedLayout &T) {
    using namespace kernel;
    const int S = L.subrays;
    const size_t n = size_t(L.beams()) * S;
    T.beams = size_t(L.beams());
    // Every entry is written below, in parallel: no serial fill first.
    for (auto *v : {&T.geometry, &T.cos_theta, &T.sin2_theta, &T.theta_deg, &T.st, &T.c2, &T.t2, &T.rt, &T.gm, &T.l1m}) v->resize(n);
    T.cell.resize(n);
    #pragma omp parallel
    {
        RayHits h;
        h.resize(S);
        #pragma omp for schedule(static)
        for (int b = 0; b < L.beams(); ++b) {
            const int st = L.step_of(b);
            const glm::mat4 &m = L.sensor_to_sample[st];
            const glm::vec3 origin(m[3]);
            const glm::vec3 beam(L.raster[L.beam_raster[b]]);
            const glm::mat3 rot(m);
            for (int s = 0; s < S; ++s) {
                const glm::vec3 d = rot * subray_direction(beam, L.pattern[s].x, L.pattern[s].y);
                h.dx[std::size_t(s)] = d.x, h.dy[std::size_t(s)] = d.y, h.dz[std::size_t(s)] = d.z;
            }
            hit_mesh(L.mesh.triangles, origin, S, h);
            for (int s = 0; s < S; ++s) {
                const std::size_t i = T.at(s, b), q = std::size_t(s);
                if (h.t[q] < 0 || h.surface[q] != 0) {  // no power; the terms of normal incidence
                    T.geometry[i] = 0;
                    T.cos_theta[i] = 1;
                    T.sin2_theta[i] = 0;
                    T.cell[i] = FM_NO_CELL;
                    continue;
                }
                // Received power per unit BSDF, W sr: K cos(theta) / R^2, shared by the sub-rays.
                T.geometry[i] = L.law.radiometric_k * h.cos_theta[q] / (h.t[q] * h.t[q]) / float(S);
                T.cos_theta[i] = h.cos_theta[q];
                T.sin2_theta[i] = h.sin2_theta[q];
                T.cell[i] = cell_of(h.u[q], h.v[q], static_cast<uint>(L.material_n));
            }
        }
    }
    // Vectorised: each lane computes the same IEEE operations as one scalar iteration.
    #pragma omp parallel for simd schedule(static)
    for (size_t i = 0; i < n; ++i) {
        const SubrayTerms t = subray_terms(T.cos_theta[i], T.sin2_theta[i]);
        T.theta_deg[i] = incidence_deg(T.cos_theta[i], T.sin2_theta[i]);
        T.st[i] = t.st;
        T.c2[i] = t.c2;
        T.t2[i] = t.t2;
        T.rt[i] = t.rt;
        T.gm[i] = t.gm;
        T.l1m[i] = t.l1m;
    }
}

} // namespace cpu

namespace {

// Traces a layout once and keeps the result for the batches that follow: the last
// kKept layouts, since a diagnosis comes back to layouts it has used (with one kept, the
// bench's diagnosis traced 450 times for 206 layouts; with 4, 360). The least recently
// used is dropped. A caller holds what it got while it uses it, so that another thread's
// layout may take its slot meanwhile; the trace runs outside the lock (two threads that
// need one new layout trace it twice, alike). A new trace is written into the storage of
// the least recently used one where no caller holds that (a layout's terms are 7 MB on the
// standard experiment, whose first touch cost as much as half the trace).
class TraceCache {
public:
    std::shared_ptr<const cpu::TracedLayout> get(const Layout &L) {
        std::shared_ptr<cpu::TracedLayout> traced;
        {
            std::lock_guard lock(mutex_);
            ++clock_;
            for (Slot &s : slots_)
                if (s.id == L.id && s.id != 0) {
                    s.used = clock_;
                    return s.traced;
                }
            Slot *oldest = &slots_[0];
            for (Slot &s : slots_)
                if (s.used < oldest->used) oldest = &s;
            if (oldest->traced && oldest->traced.use_count() == 1) {
                traced = std::const_pointer_cast<cpu::TracedLayout>(std::move(oldest->traced));
                *oldest = Slot{};
            }
        }
        if (!traced) traced = std::make_shared<cpu::TracedLayout>();
        cpu::trace(L, *traced);
        std::lock_guard lock(mutex_);
        ++clock_;
        Slot *oldest = &slots_[0];
        for (Slot &s : slots_) {
            if (s.id == L.id && s.id != 0) {
                s.used = clock_;
                return s.traced;
            }
            if (s.used < oldest->used) oldest = &s;
        }
        *oldest = {L.id, clock_, std::move(traced)};
        return oldest->traced;
    }

private:
    static constexpr int kKept = 4;
    struct Slot {
        std::uint64_t id = 0, used = 0;
        std::shared_ptr<const cpu::TracedLayout> traced;
    };
    std::mutex mutex_;
    std::uint64_t clock_ = 0;
    std::array<Slot, kKept> slots_;
};

void check_batch(const Layout &L, std::span<const ParamSet> params, const FactorTable *f) {
    check_batch_size(L, params.size());
    check_factor_table(L, f);
}

class CpuEngine final : public Engine {
public:
    explicit CpuEngine(bool scalar) : scalar_(scalar) {}
    std::string name() const override { return scalar_ ? "scalar" : "cpu"; }
    std::string device() const override {
        unsigned n = scalar_ ? 1u : static_cast<unsigned>(omp_get_max_threads());
        return std::to_string(n) + (n == 1 ? " thread" : " threads") +
               (scalar_ ? std::string(", scalar") : ", SIMD, " + std::to_string(cpu::simd::lanes()) + " sets a vector");
    }
    SimGrids simulate(const Layout &L, std::span<const ParamSet> params, const FactorTable *f) override {
        SimGrids out;
        simulate_into(L, params, f, out);
        return out;
    }
    void simulate_into(const Layout &L, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out) override {
        check_batch(L, params, f);
        const auto traced = cache_.get(L);
        if (scalar_) cpu::scalar::simulate(L, *traced, params, f, out);
        else cpu::simd::simulate(L, *traced, params, f, out);
    }
    BeamReturns beams(const Layout &L, const ParamSet &p, const FactorTable *f) override {
        check_batch(L, {&p, 1}, f);
        BeamReturns out;
        const auto traced = cache_.get(L);
        if (scalar_) cpu::scalar::beams(L, *traced, p, f, out);
        else cpu::simd::beams(L, *traced, p, f, out);
        return out;
    }

    std::vector<float> beam_power(const Layout &L, std::span<const ParamSet> params, const FactorTable *f) override {
        check_batch(L, params, f);
        std::vector<float> out;
        const auto traced = cache_.get(L);
        if (scalar_) cpu::scalar::raw_power(L, *traced, params, f, out);
        else cpu::simd::raw_power(L, *traced, params, f, out);
        return out;
    }
    bool concurrent() const override { return true; }

private:
    bool scalar_;
    TraceCache cache_;
};

} // namespace

void grids_from_beam_power(const Layout &L, std::span<const float> power, std::span<const float> scales, const ParamSet &sensor,
                           SimGrids &out) {
    if (power.size() != std::size_t(L.beams())) throw Error(ErrorKind::bad_input, "beam powers do not match the layout");
    cpu::simd::scaled_grids(L, power, scales, sensor, out);
}

SimGrids grids_from_beam_power(const Layout &L, std::span<const float> power, std::span<const float> scales, const ParamSet &sensor) {
    SimGrids out;
    grids_from_beam_power(L, power, scales, sensor, out);
    return out;
}

void check_batch_size(const Layout &L, std::size_t params) {
    const std::size_t bytes = params * std::size_t(L.steps) * L.cells() * 3 * sizeof(float);
    if (params > limits::max_batch || bytes > limits::max_output_bytes)
        throw Error(ErrorKind::limit, "a batch of " + std::to_string(params) + " parameter sets would return " +
                                      std::to_string(bytes >> 20) + " MiB of grids; the caps are " + std::to_string(limits::max_batch) +
                                      " sets and " + std::to_string(limits::max_output_bytes >> 20) + " MiB per call: split the batch");
}

void check_factor_table(const Layout &L, const FactorTable *f) {
    if (!f) return;
    if (f->cells != L.material_cells() || f->rows < 1)
        throw Error(ErrorKind::bad_input, "measured-factor table does not match the grid (" + std::to_string(f->cells) + " cells for " +
                                          std::to_string(L.material_cells()) + ", " + std::to_string(f->rows) + " rows)");
    if (f->separable()) {
        if (f->cell_scale.size() != std::size_t(f->cells) || f->row_scale.size() != std::size_t(f->rows))
            throw Error(ErrorKind::bad_input, "separable measured-factor table holds " + std::to_string(f->cell_scale.size()) + " cell and " +
                                              std::to_string(f->row_scale.size()) + " row scales for " + std::to_string(f->cells) +
                                              " cells by " + std::to_string(f->rows) + " rows");
        return;
    }
    if (f->values.size() != std::size_t(f->cells) * std::size_t(f->rows))
        throw Error(ErrorKind::bad_input, "measured-factor table holds " + std::to_string(f->values.size()) + " values for " +
                                          std::to_string(f->cells) + " cells by " + std::to_string(f->rows) + " rows");
}

std::vector<float> expanded_values(const FactorTable &f) {
    if (!f.separable()) return f.values;
    std::vector<float> v(std::size_t(f.cells) * std::size_t(f.rows));
    for (int c = 0; c < f.cells; ++c)
        for (int j = 0; j < f.rows; ++j) v[std::size_t(c) * std::size_t(f.rows) + std::size_t(j)] = f.at(c, j);
    return v;
}

std::unique_ptr<Engine> make_cpu_engine() { return std::make_unique<CpuEngine>(false); }
std::unique_ptr<Engine> make_scalar_engine() { return std::make_unique<CpuEngine>(true); }

ParamSet base_params(std::uint32_t family, float value, float roughness, const Experiment &e, float threshold) {
    ParamSet p{};
    p.family = family;
    p.value = value;
    p.roughness = roughness;
    p.lobe_family = kernel::FM_NO_LOBE;
    p.threshold_digits = threshold;
    p.threshold_sigma_digits = 0;
    p.ceiling_digits = float(e.sensor.engine_digits(e.sensor.max_digits));
    p.speckle_shift_digits = 0;
    p.albedo_scale = 1;
    return p;
}

Backend parse_backend(const std::string &name) {
    if (name == "auto") return Backend::automatic;
    if (name == "cpu") return Backend::cpu;
    if (name == "vulkan") return Backend::vulkan;
    if (name == "scalar") return Backend::scalar;
    throw Error(ErrorKind::bad_input, "unknown backend '" + name + "' (auto, cpu, vulkan, scalar)");
}

} // namespace fitmat
