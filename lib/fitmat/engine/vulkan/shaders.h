// The compute shaders of shaders/, compiled to SPIR-V at build time and embedded.
#pragma once

#include <cstdint>
#include <span>
#include <string_view>

namespace fitmat::vk {

// Throws fitmat::Error (internal) for an unknown name.
std::span<const std::uint32_t> shader(std::string_view name);

} // namespace fitmat::vk
