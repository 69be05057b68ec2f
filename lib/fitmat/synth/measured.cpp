#include <fitmat/synth/measured.h>
#include <fitmat/core/error.h>
#include <fitmat/synth/materials.h>
#include <fitmat/scan/experiment.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <numbers>
#include <sstream>

namespace fitmat::synth {

// The CSV's text, generated at build time from data/measured_retro_curves.csv.
extern const char *const kMeasuredCurvesCsv;

namespace {

std::vector<std::string> split(const std::string &line) {
    std::vector<std::string> out;
    std::string field;
    std::istringstream s(line);
    while (std::getline(s, field, ',')) out.push_back(field);
    if (!line.empty() && line.back() == ',') out.emplace_back();
    return out;
}

[[noreturn]] void bad(const std::string &what) { throw Error(ErrorKind::bad_input, "measured curves: " + what); }

double number(const std::string &text, int row, const std::string &column) {
    double v = 0;
    const char *end = text.data() + text.size();
    auto r = std::from_chars(text.data(), end, v);
    if (r.ec != std::errc() || r.ptr != end || !std::isfinite(v))
        bad("row " + std::to_string(row) + ", column '" + column + "': '" + text + "' is not a finite number");
    return v;
}

} // namespace

std::vector<MeasuredCurve> parse_measured_curves(std::string_view csv) {
    std::istringstream in{std::string(csv)};
    std::string line;
    if (!std::getline(in, line)) bad("empty file");
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::vector<std::string> head = split(line);
    if (head.size() < 2 || head[0] != "theta_deg") bad("the first column must be theta_deg, then one column per material");
    std::vector<MeasuredCurve> curves;
    for (size_t c = 1; c < head.size(); ++c) {
        const auto bar = head[c].find('|');
        if (bar == std::string::npos || bar == 0 || bar + 1 == head[c].size()) bad("column '" + head[c] + "' is not SOURCE|material");
        MeasuredCurve m;
        m.source = head[c].substr(0, bar);
        m.name = kMeasuredPrefix + m.source + "/" + head[c].substr(bar + 1);
        curves.push_back(std::move(m));
    }
    int row = 0;
    while (std::getline(in, line)) {
        if (!line.empty() && line.back() == '\r') line.pop_back();
        if (line.empty()) continue;
        const std::vector<std::string> f = split(line);
        if (f.size() != head.size()) bad("row " + std::to_string(row) + " has " + std::to_string(f.size()) + " fields, not " + std::to_string(head.size()));
        if (number(f[0], row, "theta_deg") != row) bad("row " + std::to_string(row) + " is not theta = " + std::to_string(row) + " deg");
        for (size_t c = 1; c < f.size(); ++c) {
            curves[c - 1].f_r.push_back(number(f[c], row, head[c]));
        }
        ++row;
    }
    if (row != 90) bad("expected 90 rows (theta = 0..89 deg), found " + std::to_string(row));
    // The neural fits dip below zero near grazing on a few RGL curves (a reflectance cannot):
    // such an entry has no value, and the curve holds the last positive one before it.
    for (MeasuredCurve &m : curves) {
        if (!(m.f_r[0] > 0)) bad("column '" + m.name + "' is not positive at normal incidence");
        for (std::size_t i = 1; i < m.f_r.size(); ++i)
            if (!(m.f_r[i] > 0)) m.f_r[i] = m.f_r[i - 1];
    }
    return curves;
}

const std::vector<MeasuredCurve> &measured_curves() {
    static const std::vector<MeasuredCurve> curves = parse_measured_curves(kMeasuredCurvesCsv);
    return curves;
}

double measured_retro(const std::vector<double> &f_r, double theta) {
    const double deg = std::clamp(theta * 180.0 / std::numbers::pi, 0.0, double(f_r.size() - 1));
    const size_t i = std::min(size_t(deg), f_r.size() - 2);
    const double t = deg - double(i);
    return std::exp((1 - t) * std::log(f_r[i]) + t * std::log(f_r[i + 1]));
}

// The level a measured shape is scanned at. The curves are visible-light reflectances and a
// LiDAR's near-infrared albedo differs (data/README.md): the shape is what they are for. Each
// is scaled so that its normal-incidence value reads kPeakDigits on synth's sensor at 1 m
// (P = K f / R^2, eq. 1 inverted), below the 4095-digit ceiling, unless that would lift its
// body (the median over 10..60 deg) above a diffuse albedo of kMaxBodyAlbedo. A mirror-like
// shape then loses its body's returns below the detection threshold, as on a real sensor.
constexpr double kPeakDigits = 3900;
constexpr double kMaxBodyAlbedo = 0.9;

double scan_scale(const std::vector<double> &f_r) {
    const Sensor sensor;
    const double peak = sensor.power(kPeakDigits) / kDefaultRadiometricConstant;   // 1/sr at 1 m, normal incidence
    std::vector<double> body(f_r.begin() + 10, f_r.begin() + 61);
    std::nth_element(body.begin(), body.begin() + std::ptrdiff_t(body.size() / 2), body.end());
    const double median = body[body.size() / 2];
    return std::min(peak / f_r[0], kMaxBodyAlbedo / std::numbers::pi / median);
}

const std::vector<Material> &measured_library() {
    static const std::vector<Material> lib = [] {
        std::vector<Material> out;
        for (const MeasuredCurve &c : measured_curves()) {
            Material m;
            m.name = c.name;
            m.description = "measured retro-reflection curve (" + c.source + ", data/README.md)";
            m.source = c.source;
            m.curve = c.f_r;
            m.curve_scale = scan_scale(c.f_r);
            for (double &f : m.curve) f *= m.curve_scale;
            m.albedo = c.f_r[45] * std::numbers::pi;   // for the truth file: pi f_r at 45 deg
            m.sigma = 0;
            m.mixture = true;
            out.push_back(std::move(m));
        }
        return out;
    }();
    return lib;
}

} // namespace fitmat::synth
