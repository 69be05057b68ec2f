// The scene `fitmat synth` scans: the sample plate, the holder behind it, two clamps
// standing proud of the surface outside the ROI, and a background wall. The plate and
// its mounting parts are given in the sample frame M, the wall in the sensor frame S.
#pragma once

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include <vector>

namespace fitmat::synth {

enum class Surface { none, sample, holder, clamp, wall };

struct Box {
    glm::dvec3 lo, hi;  // axis-aligned in M, m
};

struct Scene {
    glm::dvec2 plate_half{0.06, 0.06};   // sample plate, front face at n = 0, m
    glm::dvec2 holder_half{0.09, 0.09};  // holder plate face at n = -holder_depth, m
    double holder_depth = 0.004;
    std::vector<Box> clamps;
    double wall_x = 2.5;                  // background wall: the plane x = wall_x in S, m
    double holder_albedo = 0.25, clamp_albedo = 0.30, wall_albedo = 0.50;

    // A plate that extends past the ROI by half its size, clamps above and below it.
    static Scene around_roi(glm::dvec2 roi_center, glm::dvec2 roi_size);
};

struct Hit {
    Surface surface = Surface::none;
    double t = 0;           // distance along the unit ray, m
    glm::dvec3 normal{0};   // unit, facing the ray origin, in the frame the ray was given in
    glm::dvec2 uv{0};       // position on the sample face, m (sample hits only)
};

// Nearest hit of the mounted sample (plate, holder, clamps) for a ray in M.
Hit trace_mount(const Scene &scene, glm::dvec3 origin_m, glm::dvec3 dir_m);
// The wall for a ray from the sensor origin with unit direction dir_s in S.
Hit trace_wall(const Scene &scene, glm::dvec3 dir_s);

} // namespace fitmat::synth
