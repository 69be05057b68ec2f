#include <fitmat/scan/dataset.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>

#include <fstream>

#include <glm/mat4x4.hpp>
#include <glm/trigonometric.hpp>
#include <glm/gtc/matrix_inverse.hpp>

#include <cmath>

namespace fs = std::filesystem;

namespace fitmat {

double surface_tolerance(const Sensor &sensor) { return std::max(0.005, 5.0 * sensor.range_noise_m); }

std::int32_t beam_index(const Sensor &s, double x, double y, double z) {
    double az = glm::degrees(std::atan2(y, x));
    double el = glm::degrees(std::atan2(z, std::hypot(x, y)));
    long ia = std::lround((az - s.azimuth.min_deg) / s.azimuth.step_deg);
    long ie = std::lround((el - s.elevation.min_deg) / s.elevation.step_deg);
    if (ia < 0 || ia >= s.azimuth.count() || ie < 0 || ie >= s.elevation.count()) return -1;
    return static_cast<std::int32_t>(ie * s.azimuth.count() + ia);
}

namespace {

// Accumulates one step's returns, streaming: each vertex is transformed and kept or
// dropped at once, so memory grows with the kept points only.
class StepSink {
public:
    // `kept` counts the points kept over the whole dataset; past `max_points` the sink
    // throws a limit error naming `source`.
    StepSink(const Experiment &e, const Step &step, StepPoints &out, std::int64_t &kept, std::int64_t max_points, std::string source)
        : sensor_(e.sensor), roi_(e.roi), out_(out), to_sample_(glm::affineInverse(step.sample_to_sensor)),
          tol_(surface_tolerance(e.sensor)), kept_(kept), max_points_(max_points), source_(std::move(source)) {
        // Points up to one ROI size beyond the ROI can still fall in a grid window
        // (the window half-width is the grid spacing, at most the ROI size).
        reach_lo_ = roi_.lo() - roi_.size;
        reach_hi_ = roi_.hi() + roi_.size;
        origin_ = glm::dvec3(to_sample_ * glm::dvec4(0, 0, 0, 1));
    }

    void operator()(std::span<const PlyVertex> chunk) {
        out_.cloud_points += static_cast<std::int64_t>(chunk.size());
        for (const auto &p : chunk) {
            glm::dvec4 m = to_sample_ * glm::dvec4(p.x, p.y, p.z, 1.0);
            if (std::abs(m.z) > tol_ || !within_reach({m.x, m.y})) {
                // An echo off the surface (a clamp, the wall behind the holder) of a beam
                // aimed within reach: its beam returned, so it is not a lost one.
                const glm::dvec3 d = glm::dmat3(to_sample_) * glm::dvec3(p.x, p.y, p.z);
                const double t = d.z < 0 ? -origin_.z / d.z : -1;
                const glm::dvec2 h = glm::dvec2(origin_) + t * glm::dvec2(d);
                if (t > 0 && within_reach(h))
                    if (std::int32_t b = beam_index(sensor_, p.x, p.y, p.z); b >= 0) out_.off_surface.push_back(b);
                continue;
            }
            if (!sensor_.reads(p.intensity))
                throw Error(ErrorKind::bad_input, source_ + ": a reading of " + std::to_string(p.intensity) +
                                                      " digits lies outside sensor.power_from_digits' table (" +
                                                      std::to_string(sensor_.table_digits.front()) + " to " +
                                                      std::to_string(sensor_.table_digits.back()) + " digits)");
            SamplePoint sp{float(m.x), float(m.y), float(m.z), float(sensor_.power(p.intensity)),
                           beam_index(sensor_, p.x, p.y, p.z)};
            if (roi_.contains({m.x, m.y})) ++out_.roi_points;
            if (++kept_ > max_points_)
                throw Error(ErrorKind::limit, source_ + ": the dataset keeps more than " + std::to_string(max_points_) +
                                                  " points over its steps (the cap, docs/limits.md): use fewer or sparser clouds");
            out_.points.push_back(sp);
        }
    }

private:
    bool within_reach(glm::dvec2 p) const { return p.x >= reach_lo_.x && p.x <= reach_hi_.x && p.y >= reach_lo_.y && p.y <= reach_hi_.y; }

    const Sensor &sensor_;
    const Roi &roi_;
    StepPoints &out_;
    glm::dmat4 to_sample_;
    double tol_;
    glm::dvec3 origin_{0};   // the sensor in the sample's frame
    glm::dvec2 reach_lo_, reach_hi_;
    std::int64_t &kept_;
    std::int64_t max_points_;
    std::string source_;
};

void check_points_in_roi(Dataset &d, const std::string &source) {
    int empty = 0;
    for (size_t i = 0; i < d.steps.size(); ++i)
        if (d.steps[i].roi_points == 0) {
            ++empty;
            d.warnings.push_back(source + ": step " + std::to_string(i) + " (" + d.experiment.steps[i].cloud +
                                 ") has no point in the ROI");
        }
    if (empty == static_cast<int>(d.steps.size()))
        fail_input(source, "no step has any point in the ROI (check the ROI and the poses)");
}

} // namespace

Dataset read_dataset(const fs::path &folder, std::int64_t max_points) {
    Dataset d;
    d.folder = folder;
    if (!fs::is_directory(folder)) fail_input(folder, "not a dataset folder (no such directory)");
    d.experiment = read_experiment(folder / "experiment.json");
    d.steps.resize(d.experiment.steps.size());
    std::int64_t kept = 0;
    for (size_t i = 0; i < d.steps.size(); ++i) {
        const fs::path cloud = folder / d.experiment.steps[i].cloud;
        StepSink sink(d.experiment, d.experiment.steps[i], d.steps[i], kept, max_points, cloud.string());
        read_ply(cloud, std::ref(sink));
    }
    check_points_in_roi(d, (folder / "experiment.json").string());
    return d;
}

Dataset make_dataset(Experiment experiment, const std::vector<std::vector<PlyVertex>> &clouds, const std::string &source,
                     std::int64_t max_points) {
    Dataset d;
    d.experiment = std::move(experiment);
    if (clouds.size() != d.experiment.steps.size())
        fail_input(source, "has " + std::to_string(clouds.size()) + " clouds for " +
                   std::to_string(d.experiment.steps.size()) + " steps");
    d.steps.resize(clouds.size());
    std::int64_t kept = 0;
    for (size_t i = 0; i < clouds.size(); ++i) {
        for (size_t k = 0; k < clouds[i].size(); ++k) {
            const auto &v = clouds[i][k];
            if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z) || !std::isfinite(v.intensity))
                fail_input(source, "step " + std::to_string(i) + " point " + std::to_string(k) + " is NaN or infinite");
        }
        StepSink sink(d.experiment, d.experiment.steps[i], d.steps[i], kept, max_points, source + " step " + std::to_string(i));
        sink(clouds[i]);
    }
    check_points_in_roi(d, source);
    return d;
}

void write_dataset(const fs::path &folder, const Experiment &e, const std::vector<std::vector<PlyVertex>> &clouds) {
    if (clouds.size() != e.steps.size()) throw Error(ErrorKind::internal, "write_dataset: one cloud per step");
    AtomicOutput out(folder, true);
    for (size_t k = 0; k < clouds.size(); ++k) {
        fs::path p = out.path() / e.steps[k].cloud;
        fs::create_directories(p.parent_path());
        write_ply(p, clouds[k]);
    }
    {
        std::ofstream f(out.path() / "experiment.json");
        f << format_experiment(e);
        if (!f) fail(ErrorKind::io, folder / "experiment.json", "write failed");
    }
    out.commit();
}

} // namespace fitmat
