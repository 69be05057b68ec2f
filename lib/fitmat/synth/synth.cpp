#include <fitmat/synth/synth.h>
#include <fitmat/synth/materials.h>
#include <fitmat/synth/scene.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/engine/layout.h>
#include <fitmat/scan/dataset.h>
#include <fitmat/scan/turntable.h>

#include <glm/geometric.hpp>
#include <glm/trigonometric.hpp>
#include <glm/matrix.hpp>

#include <algorithm>
#include <glm/gtc/matrix_inverse.hpp>
#include <glm/gtc/matrix_transform.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <numbers>
#include <random>

namespace fs = std::filesystem;
using nlohmann::json;

namespace fitmat::synth {

const std::vector<EffectInfo> &effects() {
    static const std::vector<EffectInfo> list = {
        {"detection_threshold", {"threshold_digits", "noise_digits"}, "returns below a noisy threshold are lost"},
        {"saturation", {"ceiling_digits"}, "readings clip at a ceiling below max_digits"},
        {"angle_offset", {"offset_deg"}, "the turntable's zero is off by offset_deg"},
        {"holder_tilt", {"tilt_deg"}, "the sample is tilted about its own +u axis"},
        {"specular_lobe", {"weight", "roughness"}, "an added GGX lobe the base family lacks"},
        {"beam_divergence", {"divergence_mrad"}, "the real beam is wider than the datasheet"},
        {"subcell_feature", {"contrast", "u_m", "v_m", "width_m"}, "a bright or dark spot smaller than a cell"},
        // No diagnosis candidate describes it: what the unexplained-structure tests hide.
        {"gain_drift", {"percent_per_min"}, "the receiver's gain drifts during the scan (no named effect: unexplained structure)"},
    };
    return list;
}

void add_effect(Options &opts, const std::string &spec) {
    auto eq = spec.find('=');
    if (eq == std::string::npos) throw Error(ErrorKind::bad_input, "effect '" + spec + "' must be NAME=VALUE");
    std::string key = spec.substr(0, eq), name = key, param;
    if (auto dot = key.find('.'); dot != std::string::npos) { name = key.substr(0, dot); param = key.substr(dot + 1); }
    const EffectInfo *info = nullptr;
    std::string known;
    for (const auto &e : effects()) {
        if (e.name == name) info = &e;
        known += (known.empty() ? "" : ", ") + e.name;
    }
    if (!info) throw Error(ErrorKind::bad_input, "unknown effect '" + name + "' (known: " + known + ")");
    if (param.empty()) param = info->parameters.front();
    if (std::find(info->parameters.begin(), info->parameters.end(), param) == info->parameters.end())
        throw Error(ErrorKind::bad_input, "effect '" + name + "' has no parameter '" + param + "'");
    char *end = nullptr;
    std::string value = spec.substr(eq + 1);
    double v = std::strtod(value.c_str(), &end);
    if (value.empty() || *end != '\0' || !std::isfinite(v))
        throw Error(ErrorKind::bad_input, "effect '" + key + "' has a value that is not a number: '" + value + "'");
    opts.effects[name][param] = v;
}

namespace {

// A linear receiver of Options::digits_law reads max_digits at the power of this many
// digits of the paper's law (57 mW): white paint's brightest windows at normal incidence
// (about 1900 of them) sit near 5 % of its range, a grazing return at the threshold near 0.4 %.
constexpr double kLinearFullScalePaperDigits = 2600;
constexpr double kPi = std::numbers::pi;

constexpr double pi = std::numbers::pi;

struct Truth {
    const Material *material;
    double threshold, threshold_noise, ceiling, divergence_mrad, offset_deg = 0, tilt_deg = 0;
    double lobe_weight = 0, lobe_roughness = 0.15;
    double feature_contrast = 0, feature_u = 0, feature_v = 0, feature_w = 0;
    double drift_per_s = 0;   // relative gain change per second of acquisition time
    bool texture = true;
};

double param(const Options &o, const char *effect, const char *p, double fallback) {
    auto it = o.effects.find(effect);
    if (it == o.effects.end()) return fallback;
    auto jt = it->second.find(p);
    return jt == it->second.end() ? fallback : jt->second;
}

Truth make_truth(const Options &o, const Experiment &e, std::mt19937_64 &rng) {
    Truth t;
    t.material = &find_material(o.material);
    t.texture = o.texture;
    // The default threshold as a power, and its noise as a share of it, in this receiver's
    // digits (the same as the paper's law's where the receiver is that law).
    const Sensor paper;
    const bool paper_receiver = o.digits_law == "exponential" && o.max_digits == kDefaultMaxDigits;
    double thr = o.threshold_digits, noise = o.threshold_noise_digits;
    if (!paper_receiver) {
        thr = e.sensor.digits(paper.power(o.threshold_digits));
        const double slope = std::log(e.sensor.power(thr + 0.5) / e.sensor.power(thr - 0.5));   // ln P per digit there
        if (slope > 0) noise = o.threshold_noise_digits * std::log(paper.power_base) / slope;
    }
    t.threshold = param(o, "detection_threshold", "threshold_digits", thr);
    t.threshold_noise = param(o, "detection_threshold", "noise_digits", noise);
    t.ceiling = param(o, "saturation", "ceiling_digits", e.sensor.max_digits);
    t.divergence_mrad = param(o, "beam_divergence", "divergence_mrad", e.sensor.beam_divergence_mrad);
    t.offset_deg = param(o, "angle_offset", "offset_deg", 0);
    t.tilt_deg = param(o, "holder_tilt", "tilt_deg", 0);
    std::uniform_real_distribution<double> U(0, 1);
    double r_lobe = 0.08 + 0.2 * U(rng);
    t.lobe_weight = param(o, "specular_lobe", "weight", 0);
    t.lobe_roughness = param(o, "specular_lobe", "roughness", r_lobe);
    double fu = e.roi.lo().x + e.roi.size.x * (0.2 + 0.6 * U(rng)), fv = e.roi.lo().y + e.roi.size.y * (0.2 + 0.6 * U(rng));
    double fw = 0.0015 + 0.0015 * U(rng);
    t.feature_contrast = param(o, "subcell_feature", "contrast", 0);
    t.feature_u = param(o, "subcell_feature", "u_m", fu);
    t.feature_v = param(o, "subcell_feature", "v_m", fv);
    t.feature_w = param(o, "subcell_feature", "width_m", fw);
    t.drift_per_s = param(o, "gain_drift", "percent_per_min", 0) / 100 / 60;
    return t;
}

// The receiver of Options::digits_law and max_digits, from the paper's law (eq. 1).
Sensor receiver(const Options &o, Sensor s) {
    const Sensor paper = s;
    const double m = o.max_digits;
    if (!(m >= 15)) throw Error(ErrorKind::bad_input, "synth: --max-digits must be 15 or more");
    s.max_digits = m;
    if (o.digits_law == "exponential") {
        if (m != kDefaultMaxDigits) s.power_base = std::pow(paper.power_base, kDefaultMaxDigits / m);
    } else if (o.digits_law == "linear") {
        s.law = DigitsLaw::linear;
        s.power_scale = paper.power(kLinearFullScalePaperDigits) / m;
    } else if (o.digits_law == "table") {
        s.law = DigitsLaw::table;
        for (int i = 0; i <= 16; ++i) {
            const double d = i * m / 16;
            s.table_digits.push_back(d);
            s.table_power_w.push_back(paper.power(kDefaultMaxDigits * d / m) * (1 + 0.15 * std::sin(kPi * i / 8)));
        }
    } else {
        throw Error(ErrorKind::bad_input, "synth: --digits-law is '" + o.digits_law + "': expected exponential, linear or table");
    }
    return s;
}

Experiment make_experiment(const Options &o) {
    Experiment e = turntable_experiment(o.steps, o.range_m, o.horizontal_axis);
    e.sensor = receiver(o, e.sensor);
    e.material = o.material;
    if (o.interleaved) {
        // The same 12 s a step, evens first: step k is taken k/2 steps in when even, and
        // ceil(steps/2) + (k-1)/2 when odd.
        const double per_step = e.steps.size() > 1 ? e.steps[1].time_s - e.steps[0].time_s : 12.0;
        const int evens = (o.steps + 1) / 2;
        for (int k = 0; k < int(e.steps.size()); ++k)
            e.steps[std::size_t(k)].time_s = per_step * (k % 2 == 0 ? k / 2 : evens + (k - 1) / 2);
    }
    e.reference_reflectance = find_material(o.material).reference_reflectance;
    return e;
}

// Sample BSDF value in retro-reflection, 1/sr: the material, its texture, the hidden
// lobe (GGX, F0 = weight, height-correlated Smith) and the hidden sub-cell feature.
double sample_bsdf(const Truth &t, std::uint64_t seed, glm::dvec2 uv, double theta) {
    const Material &m = *t.material;
    double f = m.retro_bsdf(theta) * (t.texture ? texture(m, seed, uv.x, uv.y) : 1.0);
    if (t.lobe_weight > 0) {
        Material lobe;
        lobe.albedo = 0;
        lobe.f0 = t.lobe_weight;
        lobe.alpha = t.lobe_roughness;
        f += lobe.retro_bsdf(theta);
    }
    if (t.feature_contrast != 0 && std::abs(uv.x - t.feature_u) < 0.5 * t.feature_w && std::abs(uv.y - t.feature_v) < 0.5 * t.feature_w)
        f *= std::max(0.0, 1 + t.feature_contrast);
    return f;
}

struct Beam {
    double power = 0;   // W, before speckle
    double range = 0;   // m, as the receiver reports it (Options::range_report)
};

// The footprint's sub-ray offsets (radians, along beam_axes' two axes) for Options::beam_profile.
// gaussian is the model's own (engine/layout.h); the others are drawn here.
std::vector<glm::dvec2> footprint(const std::string &profile, int n, double divergence_mrad, std::uint64_t seed) {
    if (profile == "gaussian" || n <= 1) return beam_footprint(n, divergence_mrad, seed);
    const double D = divergence_mrad * 1e-3;
    std::vector<glm::dvec2> d;
    if (profile == "tophat") {
        // Equal-area rings (a sunflower pattern): r = (D / 2) sqrt((i + 1/2) / n).
        const double golden = std::numbers::pi * (3 - std::sqrt(5.0));
        std::mt19937_64 rng(seed);
        const double turn = std::uniform_real_distribution<double>(0, 2 * std::numbers::pi)(rng);
        for (int i = 0; i < n; ++i) {
            const double r = 0.5 * D * std::sqrt((i + 0.5) / n);
            d.push_back(r * glm::dvec2(std::cos(turn + i * golden), std::sin(turn + i * golden)));
        }
        return d;
    }
    // elliptical: the round Gaussian's offsets stretched along the first axis, squeezed along the second.
    for (const glm::dvec2 &q : beam_footprint(n, divergence_mrad, seed)) d.push_back({q.x * std::sqrt(2.0), q.y / std::sqrt(2.0)});
    return d;
}

class Tracer {
public:
    Tracer(const Experiment &e, const Truth &t, const Scene &s, std::uint64_t seed, const Options &o)
        : e_(e), t_(t), s_(s), seed_(seed), strongest_(o.range_report == "strongest"),
          pattern_(footprint(o.beam_profile, o.subrays, t.divergence_mrad, seed ^ 0x5eedULL)) {}

    Beam beam(const glm::dmat4 &to_sample, glm::dvec3 dir) const {
        const auto [a, b] = beam_axes(dir);
        glm::dvec3 o = glm::dvec3(to_sample * glm::dvec4(0, 0, 0, 1));
        glm::dmat3 r(to_sample);
        Beam out;
        double wr = 0, strongest = 0, strongest_range = 0;
        for (const auto &q : pattern_) {
            glm::dvec3 d = glm::normalize(dir + q.x * a + q.y * b);
            Hit h = trace_mount(s_, o, r * d);
            double rho_over_pi = 0;
            bool is_sample = h.surface == Surface::sample;
            if (h.surface == Surface::none) { h = trace_wall(s_, d); rho_over_pi = s_.wall_albedo / pi; }
            else if (h.surface == Surface::holder) rho_over_pi = s_.holder_albedo / pi;
            else if (h.surface == Surface::clamp) rho_over_pi = s_.clamp_albedo / pi;
            if (h.surface == Surface::none) continue;
            glm::dvec3 dn = h.surface == Surface::wall ? d : r * d;
            double cos_t = std::clamp(-glm::dot(dn, h.normal), 0.0, 1.0);
            double f = is_sample ? sample_bsdf(t_, seed_, h.uv, std::acos(cos_t)) : rho_over_pi;
            // Received power, W: P = K f cos(theta) / R^2 (the range equation for a target that fills the beam, ../shared/FORMAT.md).
            double p = e_.sensor.radiometric_constant * f * cos_t / (h.t * h.t) / double(pattern_.size());
            out.power += p;
            wr += p * h.t;
            if (p > strongest) strongest = p, strongest_range = h.t;
        }
        out.range = strongest_ ? strongest_range : out.power > 0 ? wr / out.power : 0;
        return out;
    }

private:
    const Experiment &e_;
    const Truth &t_;
    const Scene &s_;
    std::uint64_t seed_;
    bool strongest_;
    std::vector<glm::dvec2> pattern_;
};

json truth_json(const Options &o, const Truth &t, const Experiment &e) {
    const Material &m = *t.material;
    json fx = json::object();
    for (const auto &[name, params] : o.effects) fx[name] = params;
    if (o.effects.count("specular_lobe")) fx["specular_lobe"]["roughness"] = t.lobe_roughness;
    if (o.effects.count("subcell_feature"))
        fx["subcell_feature"] = {{"contrast", t.feature_contrast}, {"u_m", t.feature_u}, {"v_m", t.feature_v}, {"width_m", t.feature_w}};
    return {{"generator", "fitmat synth"},
            {"seed", o.seed},
            {"material", {{"name", m.name}, {"description", m.description}, {"albedo", m.albedo}, {"sigma_rad", m.sigma},
                          {"f0", m.f0}, {"alpha", m.alpha}, {"cell_aspect", m.aspect}, {"texture_contrast", m.contrast},
                          {"texture_scale_m", m.scale_m}, {"texture", o.texture}, {"mixture", m.mixture},
                          {"measured_curve", !m.curve.empty()}, {"source", m.source}, {"curve_scale", m.curve_scale}}},
            {"sensor", {{"radiometric_constant", e.sensor.radiometric_constant}, {"threshold_digits", t.threshold},
                        {"digits_law", o.digits_law}, {"max_digits", e.sensor.max_digits},
                        {"threshold_noise_digits", t.threshold_noise}, {"ceiling_digits", std::min(t.ceiling, e.sensor.max_digits)},
                        {"divergence_mrad", t.divergence_mrad}, {"speckle", o.noise ? o.speckle : 0.0},
                        {"range_noise_m", o.noise ? e.sensor.range_noise_m : 0.0}, {"subrays", o.subrays},
                        {"beam_profile", o.beam_profile}, {"range_report", o.range_report}}},
            {"geometry", {{"range_m", o.range_m}, {"horizontal_axis", o.horizontal_axis}, {"interleaved", o.interleaved}, {"angle_offset_deg", t.offset_deg},
                          {"holder_tilt_deg", t.tilt_deg}}},
            {"effects", fx}};
}

} // namespace

Scan synthesize(const Options &o) {
    if (o.steps < 1 || o.steps > 90) throw Error(ErrorKind::bad_input, "synth: --steps must be 1..90");
    if (o.subrays < 1 || o.subrays > 1024) throw Error(ErrorKind::bad_input, "synth: --subrays must be 1..1024");
    if (!(o.range_m > 0.2 && o.range_m < 2.0)) throw Error(ErrorKind::bad_input, "synth: --range must be between 0.2 and 2 m");
    if (o.beam_profile != "gaussian" && o.beam_profile != "tophat" && o.beam_profile != "elliptical")
        throw Error(ErrorKind::bad_input, "synth: --beam-profile must be gaussian, tophat or elliptical, not '" + o.beam_profile + "'");
    if (o.range_report != "mean" && o.range_report != "strongest")
        throw Error(ErrorKind::bad_input, "synth: --range-report must be mean or strongest, not '" + o.range_report + "'");
    Scan scan;
    scan.experiment = make_experiment(o);
    const Experiment &e = scan.experiment;
    std::mt19937_64 rng(o.seed);
    Truth t = make_truth(o, e, rng);
    Scene scene = Scene::around_roi(e.roi.center, e.roi.size);
    Tracer tracer(e, t, scene, o.seed, o);
    const Sensor &s = e.sensor;
    double ceiling = std::min(t.ceiling, s.max_digits);
    scan.clouds.resize(e.steps.size());

    #pragma omp parallel for schedule(dynamic)
    for (int k = 0; k < static_cast<int>(e.steps.size()); ++k) {
        // True pose: the nominal one turned by the turntable's offset, the sample tilted
        // about its own +u axis first (the diagnosis issues' angle_offset and holder_tilt).
        glm::dmat4 pose = turntable_pose(e.steps[k].angle_deg + t.offset_deg, o.range_m, o.horizontal_axis) *
                          glm::rotate(glm::dmat4(1), glm::radians(t.tilt_deg), glm::dvec3(1, 0, 0));
        glm::dmat4 to_sample = glm::affineInverse(pose);
        std::mt19937_64 noise(o.seed * 1000003ULL + static_cast<std::uint64_t>(k));
        double k_shape = 1.0 / (o.speckle * o.speckle);
        std::gamma_distribution<double> speckle(k_shape, 1.0 / k_shape);
        std::normal_distribution<double> N(0, 1);
        auto &cloud = scan.clouds[k];
        for (int ie = 0; ie < s.elevation.count(); ++ie)
            for (int ia = 0; ia < s.azimuth.count(); ++ia) {
                glm::dvec3 dir = s.beam_direction(s.azimuth.value(ia), s.elevation.value(ie));
                Beam b = tracer.beam(to_sample, dir);
                if (b.power <= 0) continue;
                double p = o.noise ? b.power * speckle(noise) : b.power;
                // A receiver gain drifting linearly with the step's acquisition time.
                p *= std::max(0.0, 1 + t.drift_per_s * e.steps[std::size_t(k)].time_s);
                double d = s.digits(p);
                double seen = d + (o.noise ? t.threshold_noise * N(noise) : 0.0);
                if (seen < t.threshold) continue;
                d = std::clamp(std::round(std::min(d, ceiling)), 0.0, s.max_digits);
                double r = b.range + (o.noise ? s.range_noise_m * N(noise) : 0.0);
                glm::dvec3 x = r * dir;
                cloud.push_back({x.x, x.y, x.z, d});
            }
    }
    scan.truth = truth_json(o, t, e);
    return scan;
}

fs::path truth_path(const fs::path &folder) {
    fs::path f = folder.filename().empty() ? folder.parent_path() : folder;
    return f.parent_path() / (f.filename().string() + ".truth.json");
}

void write_scan(const Scan &scan, const fs::path &folder) {
    AtomicOutput truth(truth_path(folder), false);
    {
        std::ofstream f(truth.path());
        f << scan.truth.dump(1) << "\n";
        if (!f) fail(ErrorKind::io, truth.target(), "write failed");
    }
    write_dataset(folder, scan.experiment, scan.clouds);
    truth.commit();
}

} // namespace fitmat::synth
