// The CPU forward kernels, compiled twice from cpu_kernels.cpp: vectorised and threaded
// (namespace simd) and plain single-thread scalar code (namespace scalar, the baseline).
#pragma once

#include <fitmat/engine/engine.h>

namespace fitmat::cpu {

// The layout's sub-rays traced once, by field, sub-ray-major ([s * beams + beam], at()):
// the hit, and the BSDFs' per-sub-ray terms (fm/bsdf/terms.h) so that a parameter set
// costs one eval per sub-ray and reads only the terms its family uses. Sub-ray-major, one
// set's beams are consecutive for a vector loop; a block of sets reads a beam's sub-rays
// one by one either way.
struct TracedLayout {
    std::size_t beams = 0;
    std::vector<float> geometry, cos_theta, sin2_theta, theta_deg;
    std::vector<float> st, c2, t2, rt, gm, l1m;  // SubrayTerms' fields
    std::vector<std::uint32_t> cell;
    std::size_t at(int subray, int beam) const { return std::size_t(subray) * beams + std::size_t(beam); }
};

// Traces a layout into T, reusing T's storage (a diagnosis traces a layout per geometry it
// tries, and fresh memory is paid for in page faults).
void trace(const Layout &layout, TracedLayout &T);

namespace simd {
int lanes();  // parameter sets per vector block
void raw_power(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, std::vector<float> &out);
void scaled_grids(const Layout &L, std::span<const float> power, std::span<const float> scales, const ParamSet &sensor, SimGrids &out);
void simulate(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out);
void beams(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, BeamReturns &out);
} // namespace simd
namespace scalar {
int lanes();
void raw_power(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, std::vector<float> &out);
void scaled_grids(const Layout &L, std::span<const float> power, std::span<const float> scales, const ParamSet &sensor, SimGrids &out);
void simulate(const Layout &L, const TracedLayout &T, std::span<const ParamSet> params, const FactorTable *f, SimGrids &out);
void beams(const Layout &L, const TracedLayout &T, const ParamSet &p, const FactorTable *f, BeamReturns &out);
} // namespace scalar

} // namespace fitmat::cpu
