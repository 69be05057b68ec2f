// A fitmat-scan/1 dataset in memory: the experiment and, per step, the returns that lie
// on the sample, transformed into the sample frame M.
#pragma once

#include <fitmat/core/limits.h>

#include <fitmat/scan/experiment.h>
#include <fitmat/scan/ply.h>

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace fitmat {

// One return in the sample frame M (FORMAT.md): (u, v) on the surface, n along the
// outward normal, metres; power in W (paper eq. 1).
struct SamplePoint {
    float u, v, n;
    float power;
    std::int32_t beam;  // index into the step's raster (elevation-major), -1 if off the raster
};

struct StepPoints {
    std::vector<SamplePoint> points;  // near the surface and within reach of the ROI
    std::int64_t cloud_points = 0;    // all vertices of the cloud
    std::int64_t roi_points = 0;      // of those, inside the ROI and near the surface
    // Raster beams aimed within reach of the ROI (their ray meets the surface's plane there)
    // whose vertex is not kept: off the surface (a clamp, the wall behind the holder). They
    // echoed, so a reader that counts the missing ones (the knife edge's threshold) must
    // not count them.
    std::vector<std::int32_t> off_surface;
};

struct Dataset {
    std::filesystem::path folder;     // empty for a dataset built in memory
    Experiment experiment;
    std::vector<StepPoints> steps;
    std::vector<std::string> warnings; // e.g. steps with no point in the ROI
};

// How far from the surface plane a return may lie and still belong to the sample, m.
// Range noise moves a return along its beam, so along n by at most that noise; 5 sigma
// keeps all but 1 in 1.7 million, and 5 mm keeps thin coatings on noiseless data.
double surface_tolerance(const Sensor &sensor);

// Reads experiment.json and every cloud it lists. Throws fitmat::Error naming the file
// at fault. A step with no point in the ROI adds a warning; if no step has one, it throws.
// More than `max_points` kept points over all steps (limits::max_points_per_dataset by
// default) is a limit error naming the cloud that passed it.
Dataset read_dataset(const std::filesystem::path &folder, std::int64_t max_points = limits::max_points_per_dataset);

// Builds a dataset from clouds already in memory (one per step, sensor frame S).
// `source` only names the data in messages.
Dataset make_dataset(Experiment experiment, const std::vector<std::vector<PlyVertex>> &clouds,
                     const std::string &source = "<memory>", std::int64_t max_points = limits::max_points_per_dataset);

// Writes a fitmat-scan/1 dataset (experiment.json and every step's cloud, binary PLY) to
// `folder` atomically: a failure leaves nothing that looks like a dataset.
void write_dataset(const std::filesystem::path &folder, const Experiment &experiment,
                   const std::vector<std::vector<PlyVertex>> &clouds);

// The raster index of a direction in S, or -1 when it lies off the raster.
std::int32_t beam_index(const Sensor &sensor, double x, double y, double z);

} // namespace fitmat
