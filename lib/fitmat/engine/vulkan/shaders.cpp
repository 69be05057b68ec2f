#include <fitmat/engine/vulkan/shaders.h>
#include <fitmat/core/error.h>

#include <cstdint>

#include "trace.spv.h"
#include "beams.spv.h"
#include "grid.spv.h"
#include "evaluate.spv.h"

namespace fitmat::vk {

std::span<const std::uint32_t> shader(std::string_view name) {
    if (name == "trace") return fitmat_spv_trace;
    if (name == "beams") return fitmat_spv_beams;
    if (name == "grid") return fitmat_spv_grid;
    if (name == "evaluate") return fitmat_spv_evaluate;
    throw Error(ErrorKind::internal, "no embedded shader '" + std::string(name) + "'");
}

} // namespace fitmat::vk
