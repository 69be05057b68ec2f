#include <fitmat/synth/scene.h>

#include <glm/geometric.hpp>

#include <cmath>
#include <limits>

namespace fitmat::synth {

Scene Scene::around_roi(glm::dvec2 c, glm::dvec2 size) {
    Scene s;
    s.plate_half = glm::abs(c) + 0.75 * size;
    s.holder_half = s.plate_half + 0.03;
    double top = s.plate_half.y - 0.005;
    // Clamps grip the top and bottom edges: 6 mm proud, outside the ROI along v.
    s.clamps.push_back({{c.x - 0.015, top - 0.012, 0.0}, {c.x + 0.015, s.plate_half.y + 0.004, 0.006}});
    s.clamps.push_back({{c.x - 0.015, -s.plate_half.y - 0.004, 0.0}, {c.x + 0.015, -top + 0.012, 0.006}});
    return s;
}

namespace {

void consider_plane(double z, glm::dvec2 half, Surface what, glm::dvec3 o, glm::dvec3 d, Hit &best) {
    if (d.z >= 0 || o.z <= z) return;  // faces +n only
    double t = (z - o.z) / d.z;
    if (t <= 0 || t >= best.t) return;
    glm::dvec3 p = o + t * d;
    if (std::abs(p.x) > half.x || std::abs(p.y) > half.y) return;
    best = {what, t, {0, 0, 1}, {p.x, p.y}};
}

void consider_box(const Box &b, glm::dvec3 o, glm::dvec3 d, Hit &best) {
    double t0 = 0, t1 = best.t;
    int axis = -1;
    for (int a = 0; a < 3; ++a) {
        if (std::abs(d[a]) < 1e-15) {
            if (o[a] < b.lo[a] || o[a] > b.hi[a]) return;
            continue;
        }
        double ta = (b.lo[a] - o[a]) / d[a], tb = (b.hi[a] - o[a]) / d[a];
        if (ta > tb) std::swap(ta, tb);
        if (ta > t0) { t0 = ta; axis = a; }
        t1 = std::min(t1, tb);
        if (t0 > t1) return;
    }
    if (axis < 0 || t0 >= best.t) return;
    glm::dvec3 n(0);
    n[axis] = d[axis] > 0 ? -1 : 1;
    best = {Surface::clamp, t0, n, {0, 0}};
}

} // namespace

Hit trace_mount(const Scene &s, glm::dvec3 o, glm::dvec3 d) {
    Hit best;
    best.t = std::numeric_limits<double>::infinity();
    consider_plane(0.0, s.plate_half, Surface::sample, o, d, best);
    consider_plane(-s.holder_depth, s.holder_half, Surface::holder, o, d, best);
    for (const auto &b : s.clamps) consider_box(b, o, d, best);
    return best;
}

Hit trace_wall(const Scene &s, glm::dvec3 d) {
    Hit h;
    if (d.x <= 0) return h;
    h.surface = Surface::wall;
    h.t = s.wall_x / d.x;
    h.normal = {-1, 0, 0};
    return h;
}

} // namespace fitmat::synth
