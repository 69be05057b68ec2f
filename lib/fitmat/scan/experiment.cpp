#include <fitmat/scan/experiment.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>

#include <nlohmann/json.hpp>
#include <glm/trigonometric.hpp>
#include <glm/matrix.hpp>
#include <glm/geometric.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <sstream>

namespace fs = std::filesystem;
using nlohmann::json;

namespace fitmat {

int RasterAxis::count() const {
    // Clamped before the conversion: a span of 1e100 steps is "too many", not undefined.
    // (Found by fuzz_scan_memory.)
    const double n = std::floor((max_deg - min_deg) / step_deg + 1e-9) + 1;
    return n < 1e9 ? static_cast<int>(n) : 1'000'000'000;
}

double Sensor::power(double d) const {
    switch (law) {
    case DigitsLaw::exponential: return power_scale * std::pow(power_base, d);
    case DigitsLaw::linear: return power_scale * d;
    case DigitsLaw::table: {
        const auto &x = table_digits;
        if (d <= x.front()) return table_power_w.front();
        if (d >= x.back()) return table_power_w.back();
        const std::size_t i = std::size_t(std::upper_bound(x.begin(), x.end(), d) - x.begin());
        const double t = (d - x[i - 1]) / (x[i] - x[i - 1]);
        return std::exp((1 - t) * std::log(table_power_w[i - 1]) + t * std::log(table_power_w[i]));
    }
    }
    return 0;
}

double Sensor::digits(double p) const {
    switch (law) {
    case DigitsLaw::exponential: return std::log(p / power_scale) / std::log(power_base);
    case DigitsLaw::linear: return p / power_scale;
    case DigitsLaw::table: {
        const auto &y = table_power_w;
        if (p <= y.front()) return table_digits.front();
        if (p >= y.back()) return table_digits.back();
        const std::size_t i = std::size_t(std::upper_bound(y.begin(), y.end(), p) - y.begin());
        const double t = (std::log(p) - std::log(y[i - 1])) / (std::log(y[i]) - std::log(y[i - 1]));
        return table_digits[i - 1] + t * (table_digits[i] - table_digits[i - 1]);
    }
    }
    return 0;
}

bool Sensor::reads(double d) const {
    return law != DigitsLaw::table || (d >= table_digits.front() && d <= table_digits.back());
}

namespace {
double engine_low_digits(const Sensor &s) { return s.law == DigitsLaw::table ? s.table_digits.front() : 1.0; }
} // namespace

double Sensor::engine_log_scale() const {
    if (law == DigitsLaw::exponential) return std::log(power_scale);
    const double d0 = engine_low_digits(*this), d1 = std::max(max_digits, d0 + 1);
    const double b = (std::log(power(d1)) - std::log(power(d0))) / (d1 - d0);
    return std::log(power(d0)) - b * d0;
}

double Sensor::engine_log_base() const {
    if (law == DigitsLaw::exponential) return std::log(power_base);
    const double d0 = engine_low_digits(*this), d1 = std::max(max_digits, d0 + 1);
    return (std::log(power(d1)) - std::log(power(d0))) / (d1 - d0);
}

double Sensor::engine_digits(double d) const {
    if (law == DigitsLaw::exponential) return d;
    const double p = power(d);
    return p > 0 ? (std::log(p) - engine_log_scale()) / engine_log_base() : -1e30;
}

double Sensor::digits_from_engine(double e) const {
    if (law == DigitsLaw::exponential) return e;
    return digits(std::exp(engine_log_scale() + e * engine_log_base()));
}

double Sensor::digits_noise_from_engine(double sigma, double at) const {
    if (law == DigitsLaw::exponential) return sigma;
    // d(engine digits)/d(reading) at the reading, by a central difference of one digit.
    const double slope = (engine_digits(at + 0.5) - engine_digits(at - 0.5));
    return slope > 0 ? sigma / slope : sigma;
}

Sensor Sensor::engine_sensor() const {
    Sensor s = *this;
    if (law == DigitsLaw::exponential) return s;
    s.law = DigitsLaw::exponential;
    s.power_scale = std::exp(engine_log_scale());
    s.power_base = std::exp(engine_log_base());
    s.max_digits = engine_digits(max_digits);
    s.table_digits.clear();
    s.table_power_w.clear();
    return s;
}

glm::dvec3 Sensor::beam_direction(double az_deg, double el_deg) const {
    double a = glm::radians(az_deg), e = glm::radians(el_deg);
    return {std::cos(e) * std::cos(a), std::cos(e) * std::sin(a), std::sin(e)};
}

bool Roi::contains(glm::dvec2 uv) const {
    auto l = lo(), h = hi();
    return uv.x >= l.x && uv.x <= h.x && uv.y >= l.y && uv.y <= h.y;
}

void check_rigid(const glm::dmat4 &m, const fs::path &file, const std::string &where) {
    constexpr double tol = 1e-4; // poses are recorded to ~6 digits
    for (int c = 0; c < 4; ++c)
        for (int r = 0; r < 4; ++r)
            if (!std::isfinite(m[c][r])) fail_input(file, where + " has a non-finite entry");
    if (std::abs(m[0][3]) > 1e-9 || std::abs(m[1][3]) > 1e-9 || std::abs(m[2][3]) > 1e-9 ||
        std::abs(m[3][3] - 1) > 1e-9)
        fail_input(file, where + " is not a rigid transform: last row must be [0, 0, 0, 1]");
    glm::dmat3 r(m);
    glm::dmat3 e = glm::transpose(r) * r;
    for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 3; ++k)
            if (std::abs(e[c][k] - (c == k ? 1.0 : 0.0)) > tol)
                fail_input(file, where + " is not a rigid transform: its rotation is not orthonormal");
    if (glm::determinant(r) < 0) fail_input(file, where + " is not a rigid transform: it is a reflection");
}

namespace {

std::string num(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.6g", v);
    return b;
}

struct Reader {
    const fs::path &file;

    const json &need(const json &obj, const char *key, const std::string &path) const {
        if (!obj.is_object()) fail_input(file, "'" + path + "' must be an object");
        auto it = obj.find(key);
        if (it == obj.end()) fail_input(file, "missing required key '" + path + (path.empty() ? "" : ".") + key + "'");
        return *it;
    }
    double number(const json &v, const std::string &path) const {
        if (!v.is_number()) fail_input(file, "'" + path + "' must be a number");
        double d = v.get<double>();
        if (!std::isfinite(d)) fail_input(file, "'" + path + "' must be finite");
        return d;
    }
    double number(const json &obj, const char *key, const std::string &path) const {
        return number(need(obj, key, path), path + "." + key);
    }
    double optional(const json &obj, const char *key, double fallback, const std::string &path) const {
        auto it = obj.find(key);
        return it == obj.end() ? fallback : number(*it, path + "." + key);
    }
    std::string string(const json &v, const std::string &path) const {
        if (!v.is_string()) fail_input(file, "'" + path + "' must be a string");
        return v.get<std::string>();
    }
    RasterAxis axis(const json &scan, const char *key) const {
        std::string path = std::string("sensor.scan.") + key;
        const json &a = need(scan, key, "sensor.scan");
        RasterAxis r{number(a, "min", path), number(a, "max", path), number(a, "step", path)};
        if (r.step_deg <= 0) fail_input(file, "'" + path + ".step' must be positive");
        if (r.max_deg < r.min_deg) fail_input(file, "'" + path + "' has max below min");
        if (r.count() > limits::max_raster_axis)
            fail(ErrorKind::limit, file, "'" + path + "' has " + std::to_string(r.count()) +
                 " beams, more than the cap of " + std::to_string(limits::max_raster_axis));
        return r;
    }
    glm::dvec2 pair(const json &v, const std::string &path) const {
        if (!v.is_array() || v.size() != 2) fail_input(file, "'" + path + "' must be an array of 2 numbers");
        return {number(v[0], path + "[0]"), number(v[1], path + "[1]")};
    }
    glm::dmat4 matrix(const json &v, const std::string &path) const {
        if (!v.is_array() || v.size() != 4) fail_input(file, "'" + path + "' must be a 4x4 array");
        glm::dmat4 m(1.0);
        for (int r = 0; r < 4; ++r) {
            if (!v[r].is_array() || v[r].size() != 4) fail_input(file, "'" + path + "' must be a 4x4 array");
            for (int c = 0; c < 4; ++c) m[c][r] = number(v[r][c], path);
        }
        return m;
    }

    std::string cloud_path(const json &v, const std::string &path) const {
        std::string s = string(v, path);
        fs::path p(s);
        if (s.empty()) fail_input(file, "'" + path + "' is empty");
        if (p.is_absolute()) fail_input(file, "'" + path + "' = \"" + s + "\" leaves the dataset folder (absolute path)");
        int depth = 0;
        for (const auto &part : p.lexically_normal()) {
            if (part == "..") --depth; else if (part != ".") ++depth;
            if (depth < 0) fail_input(file, "'" + path + "' = \"" + s + "\" leaves the dataset folder");
        }
        return s;
    }

    Experiment read(const json &root) const {
        if (!root.is_object()) fail_input(file, "the top level must be a JSON object");
        Experiment e;
        std::string format = string(need(root, "format", ""), "format");
        if (format != "fitmat-scan/1") fail_input(file, "unsupported format '" + format + "' (expected 'fitmat-scan/1')");
        e.material = string(need(root, "material", ""), "material");

        const json &s = need(root, "sensor", "");
        e.sensor.wavelength_nm = optional(s, "wavelength_nm", 1064, "sensor");
        const json &law = need(s, "power_from_digits", "sensor");
        if (!law.is_object()) fail_input(file, "'sensor.power_from_digits' must be an object");
        const std::string kind = law.contains("law") ? string(law["law"], "sensor.power_from_digits.law") : "exponential";
        if (kind == "exponential") {
            e.sensor.law = DigitsLaw::exponential;
            e.sensor.power_scale = number(law, "scale", "sensor.power_from_digits");
            e.sensor.power_base = number(law, "base", "sensor.power_from_digits");
            if (!(e.sensor.power_scale > 0) || !(e.sensor.power_base > 1))
                fail_input(file, "'sensor.power_from_digits' needs scale > 0 and base > 1");
        } else if (kind == "linear") {
            e.sensor.law = DigitsLaw::linear;
            e.sensor.power_scale = number(law, "scale", "sensor.power_from_digits");
            if (!(e.sensor.power_scale > 0)) fail_input(file, "'sensor.power_from_digits' (linear) needs scale > 0");
        } else if (kind == "table") {
            e.sensor.law = DigitsLaw::table;
            auto list = [&](const char *key) {
                const json &a = need(law, key, "sensor.power_from_digits");
                if (!a.is_array() || a.size() < 2)
                    fail_input(file, std::string("'sensor.power_from_digits.") + key + "' must be an array of two or more numbers");
                std::vector<double> v;
                for (const auto &x : a) {
                    if (!x.is_number()) fail_input(file, std::string("'sensor.power_from_digits.") + key + "' must hold numbers only");
                    v.push_back(x.get<double>());
                }
                for (std::size_t i = 1; i < v.size(); ++i)
                    if (!(v[i] > v[i - 1]))
                        fail_input(file, std::string("'sensor.power_from_digits.") + key + "' is not strictly increasing (entry " +
                                             std::to_string(i) + ": " + num(v[i]) + " after " + num(v[i - 1]) + ")");
                return v;
            };
            e.sensor.table_digits = list("digits");
            e.sensor.table_power_w = list("power_w");
            if (e.sensor.table_digits.size() != e.sensor.table_power_w.size())
                fail_input(file, "'sensor.power_from_digits' has " + std::to_string(e.sensor.table_digits.size()) + " digits but " +
                                     std::to_string(e.sensor.table_power_w.size()) + " power_w entries");
            if (!(e.sensor.table_power_w.front() > 0))
                fail_input(file, "'sensor.power_from_digits.power_w' must be positive (it is interpolated in log P)");
        } else {
            fail_input(file, "'sensor.power_from_digits.law' is '" + kind + "': expected exponential, linear or table");
        }
        const json &scan = need(s, "scan", "sensor");
        e.sensor.azimuth = axis(scan, "azimuth_deg");
        e.sensor.elevation = axis(scan, "elevation_deg");
        if (std::int64_t(e.sensor.azimuth.count()) * e.sensor.elevation.count() > limits::max_beams_per_step)
            fail(ErrorKind::limit, file, "the scan raster has more than " + std::to_string(limits::max_beams_per_step) + " beams");
        e.sensor.beam_divergence_mrad = optional(s, "beam_divergence_mrad", kDefaultBeamDivergenceMrad, "sensor");
        e.sensor.range_noise_m = optional(s, "range_noise_m", kDefaultRangeNoiseM, "sensor");
        e.sensor.max_digits = optional(s, "max_digits", kDefaultMaxDigits, "sensor");
        e.sensor.radiometric_constant = optional(s, "radiometric_constant", kDefaultRadiometricConstant, "sensor");
        e.sensor.radiometric_calibrated = s.contains("radiometric_constant");
        if (e.sensor.beam_divergence_mrad < 0 || e.sensor.range_noise_m < 0 || e.sensor.max_digits <= 0 ||
            e.sensor.radiometric_constant <= 0)
            fail_input(file, "'sensor' has a negative divergence or noise, or a non-positive max_digits");

        const json &sample = need(root, "sample", "");
        const json &roi = need(sample, "roi", "sample");
        e.roi.center = pair(need(roi, "center_m", "sample.roi"), "sample.roi.center_m");
        e.roi.size = pair(need(roi, "size_m", "sample.roi"), "sample.roi.size_m");
        if (!(e.roi.size.x > 0) || !(e.roi.size.y > 0)) fail_input(file, "'sample.roi.size_m' has zero or negative size");
        e.reference_reflectance = optional(sample, "reference_reflectance", -1, "sample");
        if (sample.contains("reference_reflectance") && !(e.reference_reflectance > 0 && e.reference_reflectance <= 1))
            fail_input(file, "'sample.reference_reflectance' must be in (0, 1]");

        const json &steps = need(root, "steps", "");
        if (!steps.is_array() || steps.empty()) fail_input(file, "'steps' must be a non-empty array");
        if (steps.size() > limits::max_steps)
            fail(ErrorKind::limit, file, "'steps' has " + std::to_string(steps.size()) + " entries, more than the cap of " +
                 std::to_string(limits::max_steps));
        for (size_t i = 0; i < steps.size(); ++i) {
            std::string p = "steps[" + std::to_string(i) + "]";
            const json &st = steps[i];
            Step step;
            step.angle_deg = number(st, "angle_deg", p);
            step.time_s = optional(st, "time_s", 0.0, p);
            step.cloud = cloud_path(need(st, "cloud", p), p + ".cloud");
            step.sample_to_sensor = matrix(need(st, "sample_to_sensor", p), p + ".sample_to_sensor");
            check_rigid(step.sample_to_sensor, file, "'" + p + ".sample_to_sensor'");
            e.steps.push_back(std::move(step));
        }
        return e;
    }
};

} // namespace

Experiment parse_experiment(const std::string &text, const fs::path &file) {
    json root = json::parse(text, nullptr, false);
    if (root.is_discarded()) {
        // Parse again with exceptions on, only to get the position of the error.
        // (A number too large for a double is reported as out_of_range, not parse_error.)
        try { root = json::parse(text); } catch (const json::exception &e) {
            fail_input(file, std::string("not valid JSON (") + e.what() + ")");
        }
        fail_input(file, "not valid JSON");
    }
    return Reader{file}.read(root);
}

Experiment read_experiment(const fs::path &file) {
    std::ifstream in(file, std::ios::binary);
    if (!in) fail_input(file, "cannot open file");
    std::ostringstream ss;
    ss << in.rdbuf();
    if (in.bad()) fail_input(file, "cannot read file");
    return parse_experiment(ss.str(), file);
}

double beam_spacing_m(const Experiment &e) {
    const double step = std::min(e.sensor.azimuth.step_deg, e.sensor.elevation.step_deg) * std::numbers::pi / 180.0;
    double range = 1.0;
    if (!e.steps.empty()) range = glm::length(glm::dvec3(e.steps.front().sample_to_sensor[3]));
    return step * range;
}

namespace {
json power_law_json(const Sensor &s) {
    switch (s.law) {
    case DigitsLaw::linear: return {{"law", "linear"}, {"scale", s.power_scale}};
    case DigitsLaw::table: return {{"law", "table"}, {"digits", s.table_digits}, {"power_w", s.table_power_w}};
    case DigitsLaw::exponential: break;
    }
    return {{"scale", s.power_scale}, {"base", s.power_base}};
}
} // namespace

std::string format_experiment(const Experiment &e) {
    auto axis = [](const RasterAxis &a) { return json{{"min", a.min_deg}, {"max", a.max_deg}, {"step", a.step_deg}}; };
    json steps = json::array();
    for (const auto &s : e.steps) {
        json m = json::array();
        for (int r = 0; r < 4; ++r)
            m.push_back({s.sample_to_sensor[0][r], s.sample_to_sensor[1][r], s.sample_to_sensor[2][r], s.sample_to_sensor[3][r]});
        steps.push_back({{"angle_deg", s.angle_deg}, {"time_s", s.time_s}, {"cloud", s.cloud}, {"sample_to_sensor", m}});
    }
    json root = {
        {"format", "fitmat-scan/1"},
        {"material", e.material},
        {"sensor", {{"wavelength_nm", e.sensor.wavelength_nm},
                    {"power_from_digits", power_law_json(e.sensor)},
                    {"scan", {{"azimuth_deg", axis(e.sensor.azimuth)}, {"elevation_deg", axis(e.sensor.elevation)}}},
                    {"beam_divergence_mrad", e.sensor.beam_divergence_mrad},
                    {"range_noise_m", e.sensor.range_noise_m},
                    {"max_digits", e.sensor.max_digits}}},
        {"sample", {{"roi", {{"center_m", {e.roi.center.x, e.roi.center.y}}, {"size_m", {e.roi.size.x, e.roi.size.y}}}}}},
        {"steps", steps}};
    // K only where it was calibrated (FORMAT.md): without it the reflectances are relative.
    if (e.sensor.radiometric_calibrated) root["sensor"]["radiometric_constant"] = e.sensor.radiometric_constant;
    if (e.reference_reflectance > 0) root["sample"]["reference_reflectance"] = e.reference_reflectance;
    return root.dump(1) + "\n";
}

} // namespace fitmat
