// The C++ view of the shaders' shared headers (shaders/fm/): the same structs and the
// same arithmetic, compiled by the host compiler, with glm standing in for GLSL's
// vector types. The CPU backend runs these; the Vulkan backend's results are tested
// against it.
#pragma once

#include <glm/common.hpp>
#include <glm/exponential.hpp>
#include <glm/geometric.hpp>
#include <glm/mat3x3.hpp>
#include <glm/mat4x4.hpp>
#include <glm/trigonometric.hpp>
#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <glm/vec4.hpp>

#include <bit>
#include <cmath>
#include <cstdint>
#include <type_traits>

namespace fitmat::kernel {
using namespace glm;
using uint = std::uint32_t;
#include <fm/common.h>
#include <fm/types.h>
#include <fm/bsdf/bsdf.h>
#include <fm/sensor.h>
#include <fm/trace.h>

static_assert(sizeof(ParamSet) == 64, "std430 ParamSet");
static_assert(sizeof(PreparedParams) == 64, "std140 PreparedParams");
static_assert(sizeof(SensorLaw) == 16, "std430 SensorLaw");
static_assert(sizeof(SubrayHit) == 16, "std430 SubrayHit");
static_assert(sizeof(Triangle) == 64, "std430 Triangle");
static_assert(offsetof(Triangle, v_terms) == 48, "std430 Triangle");

// What both backends' kernels read of a parameter set: its BSDF constants (fm/bsdf/terms.h)
// and its receiver's limits (fm/sensor.h), computed once per set. `lobe`: the extra lobe's
// family, FM_NO_LOBE for none (its constants are then 0); the second lobe's constants are
// those of the same family at its own weight and roughness (0 without a first lobe).
inline PreparedParams prepare_params(const ParamSet &p, const SensorLaw &law, uint lobe) {
    const BsdfConsts b = bsdf_consts(p.family, p.value, p.roughness);
    BsdfConsts e{0, 0, 0}, e2{0, 0, 0};
    if (lobe != FM_NO_LOBE) {
        e = bsdf_consts(lobe, p.lobe_weight, p.lobe_roughness);
        if (p.lobe2_weight > 0) e2 = bsdf_consts(lobe, p.lobe2_weight, p.lobe2_roughness);
    }
    const Limits lim = sensor_limits(p, law);
    return {b.k0, b.k1, b.k2, e.k0, e.k1, e.k2, lim.threshold_power, lim.ceiling_power,
            p.threshold_digits, p.threshold_sigma_digits, p.speckle_shift_digits, p.albedo_scale,
            e2.k0, e2.k1, e2.k2, 0.0f};
}
// Whether a set evaluates a second lobe: one of positive weight beside a first lobe.
inline bool has_second_lobe(const ParamSet &p) {
    return p.lobe_family != FM_NO_LOBE && p.lobe_weight > 0 && p.lobe2_weight > 0;
}
// Calls fn(std::integral_constant<uint, F>) for the family id, so that a loop can be
// compiled once per family; an unknown family calls nothing (it reflects nothing).
template <class Fn>
void with_family(uint family, Fn &&fn) {
    switch (family) {
    case FM_DIFFUSE_CLASSIC: fn(std::integral_constant<uint, FM_DIFFUSE_CLASSIC>{}); break;
    case FM_DIFFUSE_FUJII: fn(std::integral_constant<uint, FM_DIFFUSE_FUJII>{}); break;
    case FM_SIMPLE_GLOSSY: fn(std::integral_constant<uint, FM_SIMPLE_GLOSSY>{}); break;
    case FM_GGX_SMITH: fn(std::integral_constant<uint, FM_GGX_SMITH>{}); break;
    case FM_BECKMANN_SMITH: fn(std::integral_constant<uint, FM_BECKMANN_SMITH>{}); break;
    default: break;
    }
}
} // namespace fitmat::kernel

#undef FM_INLINE
