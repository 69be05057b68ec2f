#include <fitmat/scan/turntable.h>

#include <glm/gtc/matrix_transform.hpp>

#include <cstdio>

namespace fitmat {

glm::dmat4 turntable_pose(double angle_deg, double range, bool horizontal) {
    glm::dmat4 base(glm::dvec4(0, -1, 0, 0), glm::dvec4(0, 0, 1, 0), glm::dvec4(-1, 0, 0, 0), glm::dvec4(0, 0, 0, 1));
    glm::dvec3 axis = horizontal ? glm::dvec3(0, -1, 0) : glm::dvec3(0, 0, 1);
    glm::dmat4 turn = glm::rotate(glm::dmat4(1), glm::radians(angle_deg), axis);
    return glm::translate(glm::dmat4(1), glm::dvec3(range, 0, 0)) * turn * base;
}

Experiment turntable_experiment(int steps, double range, bool horizontal) {
    Experiment e;
    e.material = "sample";
    e.sensor.azimuth = {-4.0, 4.0, 0.2292};
    e.sensor.elevation = {-4.0, 4.0, 0.2292};
    e.roi = {{0, 0}, {0.08, 0.08}};
    for (int k = 0; k < steps; ++k) {
        char name[32];
        std::snprintf(name, sizeof name, "steps/%03d.ply", k);
        e.steps.push_back({double(k), 12.0 * k, name, turntable_pose(k, range, horizontal)});
    }
    return e;
}

} // namespace fitmat
