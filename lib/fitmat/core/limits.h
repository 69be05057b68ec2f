// Documented caps on input sizes (docs/limits.md). Each is checked with a clear error
// before any allocation that depends on it.
#pragma once

#include <cstdint>
#include <cstddef>

namespace fitmat::limits {

inline constexpr std::int64_t max_points_per_cloud = 50'000'000;  // vertices in one PLY
// Points a dataset keeps over all its steps (those near the surface and within reach of
// the ROI, 20 B each): 4 GB. Without it memory grew with steps x points per cloud.
inline constexpr std::int64_t max_points_per_dataset = 200'000'000;
inline constexpr std::size_t max_steps = 1024;                    // steps in one experiment
inline constexpr int max_raster_axis = 4096;                      // beams along one raster axis
inline constexpr std::int64_t max_beams_per_step = 1 << 22;       // beams in one step's raster
inline constexpr int max_grid = 64;                               // N of an N x N grid
inline constexpr int max_folds = 30;                              // k of a k-fold over steps
inline constexpr double max_smoothing_deg = 45;                   // Gaussian smoothing of factor curves
inline constexpr int max_ply_header_bytes = 1 << 16;              // PLY header size
inline constexpr std::size_t max_batch = 65536;                   // parameter sets in one engine call
inline constexpr std::size_t max_output_bytes = std::size_t(4) << 30;  // grids one engine call returns

} // namespace fitmat::limits
