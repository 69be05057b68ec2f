// The forward model's backends: given a layout and a batch of parameter sets,
// simulated intensity grids for all of them in one call.
#pragma once

#include <fitmat/engine/layout.h>

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

namespace fitmat {

using kernel::ParamSet;

// Measured factors, already encoded (u8/u16/float) and decoded back to float:
// values[cell * rows + row], row j standing for theta = (j + 0.5) * 90 / rows degrees.
// Or separable (values empty, cell_scale of `cells` and row_scale of `rows` entries): the
// factor at (cell, row) is float(cell_scale[cell] * row_scale[row]), the product in double,
// which is what a per-cell albedo times one curve along the angle needs without storing
// cells x rows values. Both forms are read alike, bilinear between texel centres.
struct FactorTable {
    int cells = 0, rows = 90;
    std::vector<float> values;
    std::vector<double> cell_scale, row_scale;
    bool separable() const { return values.empty() && !cell_scale.empty(); }
    float at(int cell, int row) const {
        return separable() ? float(cell_scale[std::size_t(cell)] * row_scale[std::size_t(row)]) : values[std::size_t(cell) * std::size_t(rows) + std::size_t(row)];
    }
    bool operator==(const FactorTable &) const = default;
};
// The table's cells x rows values, whichever form it has.
std::vector<float> expanded_values(const FactorTable &table);

// Simulated grids of a batch: [params][steps][cells]. Power in W, NaN where no return
// is expected within reach; hits = expected returns in the window; missing = expected
// share of the window's beams without a return.
struct SimGrids {
    int params = 0, steps = 0, cells = 0;
    std::vector<float> power, hits, missing;
    std::size_t at(int p, int step, int cell) const { return (std::size_t(p) * steps + step) * cells + cell; }
};

// Per-beam expected returns of one parameter set: for active beam b, power (W, times
// the detection probability) and the probability.
struct BeamReturns {
    std::vector<float> power, prob;
};

enum class Backend { automatic, cpu, vulkan, scalar };

class Engine {
public:
    virtual ~Engine() = default;
    virtual std::string name() const = 0;     // "cpu", "vulkan", "scalar"
    virtual std::string device() const = 0;   // what runs it, in words
    // Simulates every parameter set. `factors` may be null (all factors 1).
    virtual SimGrids simulate(const Layout &layout, std::span<const ParamSet> params, const FactorTable *factors) = 0;
    // The same into `out`, reusing its storage: a loop of calls of one size then
    // allocates (and zeroes) nothing after the first. The default calls simulate().
    virtual void simulate_into(const Layout &layout, std::span<const ParamSet> params, const FactorTable *factors, SimGrids &out) {
        out = simulate(layout, params, factors);
    }
    virtual BeamReturns beams(const Layout &layout, const ParamSet &params, const FactorTable *factors) = 0;
    // Expected power of every active beam before the receiver (no threshold, no
    // ceiling), W: [params][beams].
    virtual std::vector<float> beam_power(const Layout &layout, std::span<const ParamSet> params, const FactorTable *factors) = 0;
    // Whether calls from several threads at once are safe (the cpu backends: yes).
    virtual bool concurrent() const { return false; }
};

// Grids from beams' powers scaled by each of `scales`, through `sensor`'s receiver and
// the layout's weight matrix: grids[v] for power scales[v] * beam_power[b]. The BSDF
// value (tint) of every family is a pure factor, so a sweep over it needs the rays once.
SimGrids grids_from_beam_power(const Layout &layout, std::span<const float> beam_power, std::span<const float> scales,
                               const ParamSet &sensor);
// The same into `out`, reusing its storage.
void grids_from_beam_power(const Layout &layout, std::span<const float> beam_power, std::span<const float> scales,
                           const ParamSet &sensor, SimGrids &out);

std::unique_ptr<Engine> make_cpu_engine();
std::unique_ptr<Engine> make_scalar_engine();   // single thread, no SIMD: the baseline
// How the Vulkan engine shapes its dispatches. A GPU wants many small invocations: 4
// parameter sets and one beam each, in workgroups of 64. A CPU driver (lavapipe) wants few
// that reuse their reads: 256 sets and up to 4 beams each, in workgroups of one SIMD row.
// `device` picks by the device's type; the others force a shape, so that tests run a GPU's
// shape on lavapipe.
enum class VulkanShape { device, gpu, cpu };

// Throws fitmat::Error (device kind) naming how to install a driver when none is found.
std::unique_ptr<Engine> make_vulkan_engine(int device_index = -1, bool validation = false,
                                           VulkanShape shape = VulkanShape::device);

// `automatic` picks a hardware GPU when there is one; otherwise it times both backends
// on a small batch of `layout` and keeps the faster. `why` says which and why.
std::unique_ptr<Engine> make_engine(Backend backend, std::string *why = nullptr, int device_index = -1);
Backend parse_backend(const std::string &name);

// Throws fitmat::Error (limit) before any allocation when a batch of `params` sets would
// pass limits::max_batch or limits::max_output_bytes of returned grids.
void check_batch_size(const Layout &layout, std::size_t params);

// Throws fitmat::Error (bad_input), naming both sizes, when a measured-factor table is not
// one of layout.material_cells() cells by at least one row, or holds the wrong number of
// values (or scales, separable); null passes.
void check_factor_table(const Layout &layout, const FactorTable *table);

// A parameter set with the datasheet sensor and no extra lobe.
ParamSet base_params(std::uint32_t family, float value, float roughness, const Experiment &experiment,
                     float threshold_digits = -1e30f);

} // namespace fitmat

namespace fitmat {
// Messages of the Vulkan validation layers an engine has collected (empty for other
// backends, or without validation).
std::vector<std::string> vulkan_validation_messages(const Engine &engine);

// What the per-hit evaluation (fm_material_evaluate) needs of a material: its base BSDF,
// its measured factors [cell * rows + row] over an N x N grid (empty: all 1), and the
// sensor law of eq. 1.
struct HitMaterial {
    std::uint32_t family = 0;
    float value = 0, roughness = 0;
    std::uint32_t lobe_family = 0xffffffffu;   // kernel::FM_NO_LOBE: none
    float lobe_weight = 0, lobe_roughness = 0;
    float lobe2_weight = 0, lobe2_roughness = 0;   // a second lobe of lobe_family (0: none)
    int grid = 1, rows = 90;
    std::span<const float> factors;
    // Names the factor table's content: the engine keeps its device copy while calls pass
    // the same nonzero id. 0: copied on every call.
    std::uint64_t factors_id = 0;
    double radiometric_constant = 1, power_scale = 1, power_base = 2, max_digits = 0;
};

// The per-hit evaluation on a Vulkan engine (shaders/evaluate.comp; what it computes is
// lib/fitmat/simulate/evaluate_hits.h's evaluate_hits). Returns false, doing nothing, when `engine` is not
// a Vulkan engine. Either output may be null.
bool vulkan_evaluate_hits(Engine &engine, const HitMaterial &material, const float *u, const float *v, const float *theta_deg,
                          const float *range_m, std::size_t count, float *power, float *digits);
} // namespace fitmat
