// Streaming reader and writer for the PLY point clouds of fitmat-scan/1.
//
// No Debian package provides a standalone PLY reader (tinyply, RPly and happly are not
// packaged; PCL and Open3D carry one inside 500 and 80 packages of dependencies, print
// through their own loggers and do not say why a file failed), so fitmat reads PLY
// itself: strictly, in one pass, with the exact reason for every rejection.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <span>
#include <vector>

namespace fitmat {

struct PlyVertex {
    double x, y, z;     // metres, sensor frame
    double intensity;   // raw reading, digits
};

enum class PlyFormat { ascii, binary_little_endian, binary_big_endian };

// Calls `sink` with consecutive chunks of the vertex element, in file order. Accepts
// every PLY numeric type for every property, other elements before or after `vertex`,
// list properties, comments and obj_info. Throws fitmat::Error naming `file` for a
// malformed header, a missing x/y/z/intensity, a truncated or over-long body, a vertex
// count over the cap, and non-finite coordinates.
void read_ply(const std::filesystem::path &file, const std::function<void(std::span<const PlyVertex>)> &sink);
std::vector<PlyVertex> read_ply(const std::filesystem::path &file);

// Writes x, y, z as float and intensity as ushort (clamped to 0..65535).
void write_ply(const std::filesystem::path &file, std::span<const PlyVertex> vertices,
               PlyFormat format = PlyFormat::binary_little_endian);

} // namespace fitmat
