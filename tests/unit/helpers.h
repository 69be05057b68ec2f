// Shared test fixtures: temporary folders, hand-built experiments and datasets.
#pragma once

#include <fitmat/scan/dataset.h>
#include <fitmat/scan/experiment.h>
#include <fitmat/scan/turntable.h>

#include <glm/gtc/matrix_transform.hpp>

#include <filesystem>
#include <random>
#include <string>

namespace fitmat::test {

// A fresh folder under the system temp dir, removed at the end of the test.
class TempDir {
public:
    TempDir() {
        std::random_device rd;
        path_ = std::filesystem::temp_directory_path() / ("fitmat-test-" + std::to_string(rd()) + std::to_string(rd()));
        std::filesystem::create_directories(path_);
    }
    ~TempDir() {
        std::error_code ec;
        std::filesystem::remove_all(path_, ec);
    }
    const std::filesystem::path &path() const { return path_; }
    std::filesystem::path operator/(const std::string &s) const { return path_ / s; }

private:
    std::filesystem::path path_;
};

// One-step experiment: ROI 8 cm square at the centre, a small raster.
inline Experiment small_experiment(int steps = 1) {
    Experiment e;
    e.material = "test";
    e.sensor.azimuth = {-1.0, 1.0, 0.5};
    e.sensor.elevation = {-1.0, 1.0, 0.5};
    e.roi = {{0, 0}, {0.08, 0.08}};
    for (int k = 0; k < steps; ++k)
        e.steps.push_back({double(k), double(k), "steps/" + std::to_string(k) + ".ply", turntable_pose(k)});
    return e;
}

// A return at (u, v) on the sample surface, in S, with reading `digits`.
inline PlyVertex on_sample(const Step &step, double u, double v, double digits) {
    glm::dvec4 s = step.sample_to_sensor * glm::dvec4(u, v, 0, 1);
    return {s.x, s.y, s.z, digits};
}

} // namespace fitmat::test
