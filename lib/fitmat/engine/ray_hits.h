// Rays against the sample mesh in batches: kernel::hit_triangle's arithmetic
// (shaders/fm/trace.h) in a loop that vectorises over the rays, with the scalar form's
// results. The trace's sub-rays (cpu/cpu_engine.cpp) and a layout's raster beams
// (layout.cpp) go through it.
#pragma once

#include <fitmat/engine/kernel.h>

#include <glm/vec3.hpp>

#include <cstdint>
#include <vector>

namespace fitmat {

// The rays' unit directions in M (dx, dy, dz: set by the caller), and their nearest front
// hits (kernel::MeshHit's fields; t < 0: none).
struct RayHits {
    std::vector<float> dx, dy, dz, t, u, v, cos_theta, sin2_theta;
    std::vector<std::uint32_t> surface;
    void resize(int n) {
        for (auto *a : {&dx, &dy, &dz, &t, &u, &v, &cos_theta, &sin2_theta}) a->resize(std::size_t(n));
        surface.resize(std::size_t(n));
    }
};

// The first n rays of h from origin o against every triangle of `mesh`, in order: each lane
// computes hit_triangle's arithmetic in its order without its early returns, and keeps the
// hit where every one of its tests passes, so that the hits are those of the scalar form.
void hit_mesh(const std::vector<kernel::Triangle> &mesh, glm::vec3 o, int n, RayHits &h);

} // namespace fitmat
