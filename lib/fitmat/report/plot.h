// Small raster figures for reports and `fitmat grids --png`: line plots with axes and
// heat-map contact sheets with a colour scale. Drawn with OpenCV, written as PNG.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

namespace fitmat::report {

struct Series {
    std::vector<double> x, y;      // NaN in y breaks the line
    unsigned rgb = 0x1f77b4;       // colour, 0xRRGGBB
    int thickness = 1;
    double alpha = 1.0;            // 0..1, for many overlapping curves
};

struct LinePlot {
    std::string title, x_label, y_label;
    std::vector<Series> series;
    std::vector<double> vertical_markers;   // e.g. the step limit's angle
    std::vector<std::string> legend;        // one entry per leading series, optional
    int width = 900, height = 560;
    int scaled_width = 0;                   // > 0: drawn at width x height, saved scaled to this width
};

// A heat map of one value per grid cell for each of many panels (one per step).
struct ContactSheet {
    std::string title, unit;
    int n = 0;                                // grid size
    std::vector<std::vector<double>> panels;  // each n*n, row i along +v (drawn bottom-up), NaN = no value
    std::vector<std::string> labels;          // one per panel
    bool log_scale = false;
};

void write_png(const std::filesystem::path &file, const LinePlot &plot);
void write_png(const std::filesystem::path &file, const ContactSheet &sheet);

} // namespace fitmat::report
