// The physical base (a body, a lobe, per-cell albedo in the mix weights), the measured
// shapes of data/, the calibration of K, and the fit's honesty checks.
#include "cli.h"

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/diagnose/relative_scale.h>
#include <fitmat/engine/engine.h>
#include <fitmat/export/mdl_writer.h>
#include <fitmat/fit/calibrate.h>
#include <fitmat/fit/fit.h>
#include <fitmat/simulate/evaluate_hits.h>
#include <fitmat/synth/materials.h>
#include <fitmat/synth/measured.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <numbers>
#include <regex>

using namespace fitmat;
using namespace fitmat::test;

namespace {

constexpr double pi = std::numbers::pi;

// Fujii's Oren-Nayar in retro-reflection (MDL.md): tint/pi (1 + s sin t tan t)/(1 + 0.28779 s).
double fujii(double tint, double s, double t) { return tint / pi * (1 + s * std::sin(t) * std::tan(t)) / (1 + 0.28779 * s); }
// GGX with separable Smith in retro-reflection (MDL.md): tint G1^2 D / (4 cos^2).
double ggx(double tint, double a, double t) {
    const double c = std::cos(t), s = std::sin(t), a2 = a * a;
    const double D = a2 / (pi * std::pow(a2 * c * c + s * s, 2));
    const double G1 = 2 / (1 + std::sqrt(1 + a2 * std::tan(t) * std::tan(t)));
    return tint * G1 * G1 * D / (4 * c * c);
}

Material mix_material() {
    Material m;
    m.name = "coated paint";
    m.grid = 2;
    m.family = kernel::FM_DIFFUSE_FUJII;
    m.value = 0.4f;
    m.roughness = 0.3f;
    m.lobe_family = kernel::FM_GGX_SMITH;
    m.lobe_weight = 0.2f;
    m.lobe_roughness = 0.1f;
    m.cell_scale = {1.0f, 1.2f, 0.9f, 1.5f};
    m.encoding = Encoding::floating;
    m.factors = {4, 90, std::vector<float>(4 * 90)};
    for (int c = 0; c < 4; ++c)
        for (int j = 0; j < 90; ++j) m.factors.values[std::size_t(c * 90 + j)] = m.cell_scale[std::size_t(c)] * (1.0f + 0.001f * float(j));
    return m;
}

} // namespace

TEST_CASE("the bundled measured curves are 37 shapes of 90 positive values each", "[measured]") {
    const auto &curves = synth::measured_curves();
    REQUIRE(curves.size() == 37);
    for (const auto &c : curves) {
        REQUIRE(c.f_r.size() == 90);
        for (double f : c.f_r) CHECK(f > 0);
    }
    CHECK(synth::find_material("measured:chrome").name == "measured:merl/chrome");
    CHECK(synth::find_material("measured:merl/chrome").curve.size() == 90);
    CHECK_THROWS_WITH(synth::find_material("measured:unobtainium"), Catch::Contains("measured:merl/chrome"));
}

TEST_CASE("the measured-curve parser refuses other shapes of file", "[measured]") {
    CHECK_THROWS_WITH(synth::parse_measured_curves("angle,merl|x\n0,1\n"), Catch::Contains("theta_deg"));
    CHECK_THROWS_WITH(synth::parse_measured_curves("theta_deg,x\n0,1\n"), Catch::Contains("SOURCE|material"));
    CHECK_THROWS_WITH(synth::parse_measured_curves("theta_deg,a|b\n0,1\n"), Catch::Contains("expected 90 rows"));
    CHECK_THROWS_WITH(synth::parse_measured_curves("theta_deg,a|b\n0,abc\n"), Catch::Contains("not a finite number"));
    CHECK_THROWS_WITH(synth::parse_measured_curves("theta_deg,a|b\n0,1,2\n"), Catch::Contains("fields"));
}

TEST_CASE("a measured curve is interpolated in ln f between whole degrees", "[measured]") {
    const std::vector<double> f = {100.0, 1.0, 1.0};
    CHECK(synth::measured_retro(f, 0) == Approx(100));
    CHECK(synth::measured_retro(f, 0.5 * pi / 180) == Approx(10));   // geometric mean, not 50.5
    CHECK(synth::measured_retro(f, 5 * pi / 180) == Approx(1));      // held beyond the last degree
}

TEST_CASE("a mix material writes per-cell normalized mixes of tint-1 components whose weights sum to at most 1", "[physical][mdl]") {
    const Material m = mix_material();
    const std::string mdl = mdl_module(m);
    CHECK(mdl.find("bsdf body = df::diffuse_reflection_bsdf(tint: color(1.0), roughness: 0.300000012)") != std::string::npos);
    CHECK(mdl.find("bsdf lobe = df::microfacet_ggx_smith_bsdf(roughness_u: 0.100000001, roughness_v: 0.100000001, tint: color(1.0), mode: "
                   "df::scatter_reflect)") != std::string::npos);
    const std::regex cell(R"(values: cell_(\d)_(\d), base: df::normalized_mix\(components: df::bsdf_component\[\]\(df::bsdf_component\(weight: ([0-9.e-]+), component: body\), df::bsdf_component\(weight: ([0-9.e-]+), component: lobe\)\)\)\))");
    int found = 0;
    for (auto it = std::sregex_iterator(mdl.begin(), mdl.end(), cell); it != std::sregex_iterator(); ++it, ++found) {
        const int c = std::stoi((*it)[1]) * 2 + std::stoi((*it)[2]);
        const double wb = std::stod((*it)[3]), wl = std::stod((*it)[4]);
        CHECK(wb == Approx(m.cell_scale[std::size_t(c)] * 0.4).epsilon(1e-6));
        CHECK(wl == Approx(m.cell_scale[std::size_t(c)] * 0.2).epsilon(1e-6));
        CHECK(wb + wl <= 1.0);
    }
    CHECK(found == 4);
}

TEST_CASE("a mix material's folder round-trips and its textures hold the residual", "[physical][mdl]") {
    TempDir t;
    const Material m = mix_material();
    write_material(t / "mat", m);
    const nlohmann::json j = nlohmann::json::parse(slurp(t / "mat" / "material.json"));
    CHECK(j["lobe"]["family"] == "ggx");
    CHECK(j["cell_scale"].size() == 4);
    const Material r = read_material(t / "mat");
    CHECK(r.has_lobe());
    CHECK(r.lobe_weight == Approx(0.2));
    REQUIRE(r.factors.values.size() == m.factors.values.size());
    for (std::size_t i = 0; i < m.factors.values.size(); ++i) CHECK(r.factors.values[i] == Approx(m.factors.values[i]).epsilon(1e-6));
}

TEST_CASE("a single-base material folder has no mix and loads as before", "[physical][mdl]") {
    TempDir t;
    Material m = mix_material();
    m.lobe_family = kernel::FM_NO_LOBE;
    m.lobe_weight = 0;
    m.cell_scale.clear();
    write_material(t / "mat", m);
    const nlohmann::json j = nlohmann::json::parse(slurp(t / "mat" / "material.json"));
    CHECK_FALSE(j.contains("lobe"));
    CHECK_FALSE(j.contains("cell_scale"));
    CHECK(mdl_module(m).find("bsdf base = df::diffuse_reflection_bsdf(tint: color(0.400000006)") != std::string::npos);
    const Material r = read_material(t / "mat");
    CHECK_FALSE(r.is_mix());
}

TEST_CASE("a material's lobe with a non-glossy family is refused with the file named", "[physical][mdl]") {
    TempDir t;
    write_material(t / "mat", mix_material());
    nlohmann::json j = nlohmann::json::parse(slurp(t / "mat" / "material.json"));
    j["lobe"]["family"] = "diffuse";
    std::ofstream(t / "mat" / "material.json") << j.dump();
    CHECK_THROWS_WITH(read_material(t / "mat"), Catch::Contains("material.json") && Catch::Contains("glossy"));
}

namespace {
// The per-hit power of material m at cell (0, 1), 1.5 m, at each angle (deg), under a sensor of
// K = 0.0129 W m^2 sr and the paper's eq. 1.
std::vector<float> cell01_power(Material m, const std::vector<double> &degrees) {
    m.metadata = {{"sensor", {{"radiometric_constant", 0.0129}, {"power_scale", 1.0042e-6}, {"power_base", 1.00422}, {"max_digits", 4095}}}};
    const std::size_t n = degrees.size();
    std::vector<float> u(n, 0.75f), v(n, 0.25f), th(n), r(n, 1.5f), power(n);
    for (std::size_t i = 0; i < n; ++i) th[i] = float(degrees[i]);
    evaluate_hits(m, u.data(), v.data(), th.data(), r.data(), n, power.data(), nullptr);
    return power;
}
// What it must be for a base of retro BSDF f (1/sr): K f factor cos(theta) / R^2, the factor
// bilinear between texel centres (j + 0.5) deg of cell 1's curve 1.2 (1 + 0.001 j).
double cell01_expected(double deg, double f) {
    const double factor = 1.2 * (1 + 0.001 * std::clamp(deg - 0.5, 0.0, 89.0));
    return 0.0129 * f * factor * std::cos(deg * pi / 180) / (1.5 * 1.5);
}
} // namespace

TEST_CASE("per-hit evaluation of a mix is body plus lobe in libbsdf's retro forms, times the factor", "[physical][evaluate]") {
    const std::vector<double> degrees = {0.5, 5.0, 20.0, 45.0, 70.0};
    const std::vector<float> power = cell01_power(mix_material(), degrees);
    for (std::size_t i = 0; i < degrees.size(); ++i) {
        const double t = float(degrees[i]) * pi / 180;
        CHECK(power[i] == Approx(cell01_expected(float(degrees[i]), fujii(0.4, 0.3, t) + ggx(0.2, 0.1, t))).epsilon(1e-4));
    }
}

TEST_CASE("a mix with two lobes writes both beside the body, round-trips, and evaluates as the sum of libbsdf's retro forms",
          "[physical][mdl][evaluate]") {
    Material m = mix_material();
    m.value = 0.3f;
    m.lobe2_weight = 0.1f;
    m.lobe2_roughness = 0.02f;
    const std::string mdl = mdl_module(m);
    CHECK(mdl.find("bsdf lobe2 = df::microfacet_ggx_smith_bsdf(roughness_u: 0.0199999996, roughness_v: 0.0199999996, tint: color(1.0), mode: "
                   "df::scatter_reflect)") != std::string::npos);
    const std::regex cell(R"(values: cell_(\d)_(\d), base: df::normalized_mix\(components: df::bsdf_component\[\]\(df::bsdf_component\(weight: ([0-9.e-]+), component: body\), df::bsdf_component\(weight: ([0-9.e-]+), component: lobe\), df::bsdf_component\(weight: ([0-9.e-]+), component: lobe2\)\)\)\))");
    int found = 0;
    for (auto it = std::sregex_iterator(mdl.begin(), mdl.end(), cell); it != std::sregex_iterator(); ++it, ++found) {
        const double s_c = m.cell_scale[std::size_t(std::stoi((*it)[1]) * 2 + std::stoi((*it)[2]))];
        CHECK(std::stod((*it)[3]) == Approx(s_c * 0.3).epsilon(1e-6));
        CHECK(std::stod((*it)[4]) == Approx(s_c * 0.2).epsilon(1e-6));
        CHECK(std::stod((*it)[5]) == Approx(s_c * 0.1).epsilon(1e-6));
        CHECK(std::stod((*it)[3]) + std::stod((*it)[4]) + std::stod((*it)[5]) <= 1.0);
    }
    CHECK(found == 4);

    TempDir t;
    write_material(t / "mat", m);
    const Material r = read_material(t / "mat");
    CHECK(r.has_second_lobe());
    CHECK(r.lobe2_weight == Approx(0.1));
    CHECK(r.lobe2_roughness == Approx(0.02));

    // Per hit: body + lobe + second lobe, each its retro form, times the factor.
    const std::vector<double> degrees = {0.0, 0.5, 2.0, 5.0, 20.0, 60.0};
    const std::vector<float> power = cell01_power(m, degrees);
    for (std::size_t i = 0; i < degrees.size(); ++i) {
        INFO(degrees[i]);
        const double a = degrees[i] * pi / 180;
        CHECK(power[i] == Approx(cell01_expected(degrees[i], fujii(0.3, 0.3, a) + ggx(0.2, 0.1, a) + ggx(0.1, 0.02, a))).epsilon(1e-4));
    }
}

TEST_CASE("a material's second lobe without a first is refused with the file named", "[physical][mdl]") {
    TempDir t;
    Material m = mix_material();
    m.lobe2_weight = 0.1f;
    m.lobe2_roughness = 0.02f;
    write_material(t / "mat", m);
    nlohmann::json j = nlohmann::json::parse(slurp(t / "mat" / "material.json"));
    REQUIRE(j.contains("lobe2"));
    j.erase("lobe");
    std::ofstream(t / "mat" / "material.json") << j.dump();
    CHECK_THROWS_WITH(read_material(t / "mat"), Catch::Contains("material.json") && Catch::Contains("lobe2"));
}

TEST_CASE("the physical base reproduces measured shapes within 2 % and predicts held-out steps better than the single base",
          "[physical][measured][slow]") {
    // Fixed seed 1. Shapes with a diffuse body and a spike (alumina oxide, specular yellow
    // phenolic), a metallic paint, a diffuse RGL paint, and a mirror (chrome, whose spike
    // falls 300-fold from 0 to 1 deg and whose returns vanish after six steps); the paper's
    // 2 % is the bound, and the physical base must beat the paper's single base on the
    // 5-fold held-out MRE.
    TempDir t;
    for (const std::string name : {"measured:merl/alumina-oxide", "measured:merl/specular-yellow-phenolic", "measured:merl/gold-metallic-paint2",
                                   "measured:rgl-isotropic/cm_white_rgb", "measured:merl/chrome"}) {
        INFO(name);
        const auto d = t / "scan", out = t / "mat";
        REQUIRE(run_cli("synth '" + d.string() + "' --material " + name + " --seed 1").code == 0);
        const CliResult f = run_cli("fit '" + d.string() + "' --out '" + out.string() + "' --grid 8 --no-correct --backend cpu");
        INFO(f.err);
        REQUIRE(f.code == 0);
        const nlohmann::json r = nlohmann::json::parse(slurp(out / "fit.json"));
        CHECK(r["base"]["kind"] == "physical");
        CHECK(double(r["metrics"]["in_sample"]["mre"]) < 0.02);
        CHECK(r["reproduction"]["reproduces"] == true);
        CHECK(double(r["encodings"]["float"]["clipped_share"]) == 0.0);
        CHECK(double(r["bases"]["physical"]["held_out"]["mre"]) < double(r["bases"]["single"]["held_out"]["mre"]));
        // The MDL carries the mix the fit chose: a body, and the lobe where fit.json has one.
        std::string mdl;
        for (const auto &e : std::filesystem::directory_iterator(out))
            if (e.path().extension() == ".mdl") mdl = slurp(e.path());
        CHECK(mdl.find("component: body") != std::string::npos);
        CHECK((mdl.find("component: lobe") != std::string::npos) == r["base"].contains("lobe"));
    }
}

namespace {
// `fitmat simulate --compare` of material folder `material` under scan `scan`'s own experiment
// (work files in t): within the paper's 2 %.
void check_simulate_reproduces(const TempDir &t, const std::filesystem::path &material, const std::filesystem::path &scan) {
    const CliResult s = run_cli("simulate --material '" + material.string() + "' --experiment '" + (scan / "experiment.json").string() + "' --out '" +
                                (t / "sim").string() + "' --compare '" + scan.string() + "' --json '" + (t / "cmp.json").string() + "' --backend cpu");
    INFO(s.err);
    REQUIRE(s.code == 0);
    const nlohmann::json c = nlohmann::json::parse(slurp(t / "cmp.json"));
    INFO(c.dump());
    CHECK(double(c["mre"]) < 0.02);
}
} // namespace

TEST_CASE("a spike beside a sheen is fitted as a diffuse body with two GGX lobes, which simulate reads", "[physical][measured][slow]") {
    // An RGL mint paint (seed 1): a spike at normal incidence that one GGX lobe beside the
    // body follows only with the factors passing float's cap on a few texels. The second lobe
    // must gain the lobe's 2 % on held-out steps, and the material, written as a three-
    // component mix, reproduce its scan within the paper's 2 % with no texel clipped, under
    // the fit and under `fitmat simulate --compare`.
    TempDir t;
    const auto d = t / "scan", out = t / "mat";
    REQUIRE(run_cli("synth '" + d.string() + "' --material measured:rgl-isotropic/chm_mint_rgb --seed 1").code == 0);
    const CliResult f = run_cli("fit '" + d.string() + "' --out '" + out.string() + "' --grid 8 --no-correct --folds 0 --backend cpu");
    INFO(f.err);
    REQUIRE(f.code == 0);
    const nlohmann::json r = nlohmann::json::parse(slurp(out / "fit.json"));
    const nlohmann::json &how = r["bases"]["physical"]["fitted"];
    INFO(how.dump());
    CHECK(how["two_lobes_kept"] == true);
    CHECK(double(how["two_lobes_heldout_gain"]) >= double(how["min_lobe_gain"]));
    REQUIRE(r["base"].contains("lobe2"));
    const double r1 = r["base"]["lobe"]["roughness"], r2 = r["base"]["lobe2"]["roughness"];
    CHECK(std::max(r1, r2) >= 2 * std::min(r1, r2));   // a sheen and a spike, not one lobe split in two
    CHECK(r["reproduction"]["reproduces"] == true);
    CHECK(double(r["reproduction"]["clipped_share"]) == 0.0);
    CHECK_THAT(f.out, Catch::Contains(" and ") && Catch::Contains("lobe"));
    std::string mdl;
    for (const auto &e : std::filesystem::directory_iterator(out))
        if (e.path().extension() == ".mdl") mdl = slurp(e.path());
    CHECK(mdl.find("bsdf lobe2 = df::microfacet_ggx_smith_bsdf(") != std::string::npos);
    CHECK(mdl.find("component: lobe2)") != std::string::npos);
    check_simulate_reproduces(t, out, d);
}

TEST_CASE("the base whose material reproduces its scan is taken, then the one that clips less or misses less", "[physical]") {
    const auto score = [](double mre, double clipped) {
        BaseScore s;
        s.in_sample.mean_mre = mre;
        s.clipped_share = clipped;
        return s;
    };
    std::string why;
    // Both reproduce cleanly: the sample's physical model, even where the single base is closer.
    CHECK(physical_preferred(score(0.010, 0), score(0.002, 0), why));
    CHECK(why == "the sample's physical model");
    // A clean material beats one that reproduces only with clipped texels, either way round.
    CHECK_FALSE(physical_preferred(score(0.001, 0.01), score(0.015, 0), why));
    CHECK_THAT(why, Catch::StartsWith("the single base's material reproduces its scan and"));
    CHECK(physical_preferred(score(0.015, 0), score(0.001, 0.01), why));
    // Within 2 % beats above it, clipped or not.
    CHECK(physical_preferred(score(0.019, 0.2), score(0.021, 0), why));
    // Both within 2 % with clipping: the smaller clipped share.
    CHECK(physical_preferred(score(0.0024, 0.0008), score(0.0021, 0.11), why));
    CHECK_THAT(why, Catch::EndsWith("the physical base clips fewer"));
    // Both above 2 % and of one standing: the lower in-sample error.
    CHECK_FALSE(physical_preferred(score(0.57, 0.12), score(0.043, 0.012), why));
    CHECK_THAT(why, Catch::EndsWith("the single base's in-sample error is lower"));
    CHECK(physical_preferred(score(0.03, 0), score(0.05, 0), why));
    // A material with no cell inside the step limit (MRE not finite) ranks last.
    CHECK_FALSE(physical_preferred(score(NAN, 0), score(0.5, 0.5), why));
}

namespace {
// Sets sensor.radiometric_constant in a dataset's experiment.json: its K is then calibrated.
void calibrate_to(const std::filesystem::path &dataset, double k) {
    nlohmann::json e = nlohmann::json::parse(slurp(dataset / "experiment.json"));
    e["sensor"]["radiometric_constant"] = k;
    std::ofstream(dataset / "experiment.json") << e.dump(1);
}
} // namespace

TEST_CASE("a material that does not reproduce its scan says so and why", "[physical][measured][slow]") {
    // An RGL golden yellow paint (seed 1) under a calibrated K at synth's own: its spike
    // needs a GGX lobe's weight past libbsdf's bound of 1, both bases' weights sit at 1 and
    // the factors pass float's cap of 64 (about 8 % of the texels at grid 8). A calibrated K
    // is never changed, so neither base holds it; the fit must say so.
    TempDir t;
    const auto d = t / "scan", out = t / "mat";
    REQUIRE(run_cli("synth '" + d.string() + "' --material measured:rgl-isotropic/vch_golden_yellow_rgb --seed 1").code == 0);
    calibrate_to(d, kDefaultRadiometricConstant);
    const CliResult f = run_cli("fit '" + d.string() + "' --out '" + out.string() + "' --grid 8 --no-correct --folds 0 --backend cpu");
    REQUIRE(f.code == 0);
    const nlohmann::json r = nlohmann::json::parse(slurp(out / "fit.json"));
    CHECK(r["radiometric_constant"]["calibrated"] == true);
    CHECK(double(r["radiometric_constant"]["relative_scale"]) == 1.0);
    CHECK(double(r["radiometric_constant"]["value"]) == Approx(kDefaultRadiometricConstant));
    CHECK(r["reproduction"]["reproduces"] == false);
    CHECK_FALSE(r["reproduction"]["why"].get<std::string>().empty());
    // Neither base's material reproduces it: the one taken is the one that misses it least.
    const double physical = r["bases"]["physical"]["in_sample"]["mre"], single = r["bases"]["single"]["in_sample"]["mre"];
    CHECK(r["base"]["kind"] == (physical <= single ? "physical" : "single"));
    CHECK(double(r["metrics"]["in_sample"]["mre"]) == Approx(std::min(physical, single)).epsilon(0.05));
    CHECK_FALSE(r["bases"]["why"].get<std::string>().empty());
    CHECK_THAT(f.out, Catch::Contains("DOES NOT REPRODUCE ITS SCAN"));
    CHECK_THAT(f.err, Catch::Contains("above the paper's 2 %"));
}

TEST_CASE("an uncalibrated scan brighter than libbsdf's bound is fitted at a raised relative K, which simulate uses",
          "[physical][measured][slow]") {
    // The same golden yellow without a K: its reflectances are relative, and at the default
    // K its base sits at the bound. At a K raised fourfold at a time the physical base holds
    // the spike (a diffuse body and a GGX lobe) and the material reproduces its scan within
    // the paper's 2 % with no texel clipped; `fitmat simulate` under the scan's own,
    // uncalibrated experiment scans at that K and predicts the scan within 2 % too.
    TempDir t;
    const auto d = t / "scan", out = t / "mat";
    REQUIRE(run_cli("synth '" + d.string() + "' --material measured:rgl-isotropic/vch_golden_yellow_rgb --seed 1").code == 0);
    const CliResult f = run_cli("fit '" + d.string() + "' --out '" + out.string() + "' --grid 8 --no-correct --folds 0 --backend cpu");
    REQUIRE(f.code == 0);
    const nlohmann::json r = nlohmann::json::parse(slurp(out / "fit.json"));
    const nlohmann::json &k = r["radiometric_constant"];
    CHECK(k["calibrated"] == false);
    const double scale = k["relative_scale"];
    CHECK(scale > 1);
    CHECK(double(k["value"]) == Approx(scale * kDefaultRadiometricConstant));
    CHECK(k["tried"].size() >= 2);
    CHECK(k["tried"][0]["at_bound"] == true);
    CHECK(r["base"].contains("lobe"));
    CHECK(r["reproduction"]["reproduces"] == true);
    CHECK(double(r["reproduction"]["clipped_share"]) == 0.0);
    CHECK_THAT(f.err, Catch::Contains("times the default"));
    const nlohmann::json md = nlohmann::json::parse(slurp(out / "material.json"));
    CHECK(double(md["metadata"]["sensor"]["radiometric_constant"]) == Approx(double(k["value"])));
    check_simulate_reproduces(t, out, d);
}

TEST_CASE("a scan with a hidden offset whose base sits at the bound is fitted at the first K that frees it", "[physical][measured][slow]") {
    // The RGL golden yellow (seed 1) with a turntable offset of -1.04 deg, uncorrected before
    // the diagnosis: no lobe fits the shifted spike, so the base is one broad family whose
    // held-out score is the same at every K (the per-cell albedo takes the scale), and at the
    // default K its tint sits at 1 and 8 % of its factors pass float's cap. The first K at which
    // no tint sits at the bound predicts as well and is kept; with the diagnosis's offset
    // corrected, the material reproduces its scan within the paper's 2 % with no clipped texel.
    TempDir t;
    const auto d = t / "scan", out = t / "mat";
    REQUIRE(run_cli("synth '" + d.string() + "' --material measured:rgl-isotropic/vch_golden_yellow_rgb --seed 1 --effect angle_offset=-1.0428")
                .code == 0);
    const CliResult f = run_cli("fit '" + d.string() + "' --out '" + out.string() + "' --grid 8 --folds 0 --backend cpu");
    INFO(f.err);
    REQUIRE(f.code == 0);
    const nlohmann::json r = nlohmann::json::parse(slurp(out / "fit.json"));
    const nlohmann::json &k = r["radiometric_constant"];
    INFO(k.dump());
    CHECK(double(k["relative_scale"]) > 1);
    CHECK(k["tried"][0]["at_bound"] == true);
    CHECK_THAT(k["why"].get<std::string>(), Catch::Contains("no tint sits at the bound"));
    // The choice is made again under the corrections, and recorded as such.
    bool corrected = false;
    for (const auto &tr : k["tried"]) corrected = corrected || tr["corrected"] == true;
    CHECK(corrected);
    CHECK(r["corrections"]["effects"].size() >= 1);
    CHECK(r["reproduction"]["reproduces"] == true);
    CHECK(double(r["reproduction"]["clipped_share"]) == 0.0);
}

TEST_CASE("the relative K is chosen again under corrections only for an uncalibrated scan, from the K it had", "[physical][measured][slow]") {
    // The same scan, handed to rescale_corrected at the default K with its offset as the
    // correction: the base fitted under it sits at the bound at the default K and 4-fold, and
    // the K raised until no tint does is kept, the tries marked corrected. Without
    // corrections, or for a calibrated scan, nothing is tried and K stays.
    TempDir t;
    const auto dir = t / "scan";
    REQUIRE(run_cli("synth '" + dir.string() + "' --material measured:rgl-isotropic/vch_golden_yellow_rgb --seed 1 --effect angle_offset=-1.0428")
                .code == 0);
    const Dataset d = read_dataset(dir);
    auto engine = make_cpu_engine();
    const SimOptions sim = diagnose::Options::default_simulation();
    diagnose::ScaledScan from;
    from.problem = std::make_unique<diagnose::Problem>(d, 8, *engine, sim);
    from.scale.constant = d.experiment.sensor.radiometric_constant;
    Corrections c;
    c.offset_deg = -1.04;
    c.effects = {"angle_offset"};
    const diagnose::ScaledScan again = diagnose::rescale_corrected(d, 8, *engine, sim, c, from);
    REQUIRE(again.scale.tried.size() >= 2);
    for (const auto &tr : again.scale.tried) CHECK(tr.corrected);
    CHECK(again.scale.tried.front().scale == 1.0);
    CHECK(again.scale.tried.front().at_bound);
    CHECK(again.scale.scale > 1);
    CHECK(again.scale.constant == Approx(again.scale.scale * d.experiment.sensor.radiometric_constant));
    REQUIRE(again.problem);
    REQUIRE(again.dataset);
    CHECK(again.dataset->experiment.sensor.radiometric_constant == Approx(again.scale.constant));

    CHECK(diagnose::rescale_corrected(d, 8, *engine, sim, Corrections{}, from).scale.tried.empty());
    diagnose::ScaledScan calibrated;
    calibrated.problem = std::make_unique<diagnose::Problem>(d, 8, *engine, sim);
    calibrated.scale.calibrated = true;
    calibrated.scale.constant = d.experiment.sensor.radiometric_constant;
    const diagnose::ScaledScan kept = diagnose::rescale_corrected(d, 8, *engine, sim, c, calibrated);
    CHECK(kept.scale.tried.empty());
    CHECK(kept.scale.scale == 1.0);
    CHECK_FALSE(kept.problem);
}

TEST_CASE("fit refuses a grid whose cells are finer than the beams, naming the largest that works", "[physical][cli]") {
    TempDir t;
    REQUIRE(run_cli("synth '" + (t / "scan").string() + "' --steps 3").code == 0);
    const CliResult f = run_cli("fit '" + (t / "scan").string() + "' --out '" + (t / "mat").string() + "' --grid 32 --backend cpu");
    CHECK(f.code != 0);
    CHECK_THAT(f.err, Catch::Contains("finer than the beams") && Catch::Contains("--grid 21 or less"));
    CHECK_FALSE(std::filesystem::exists(t / "mat"));
}

TEST_CASE("calibrate recovers synth's radiometric constant within three of its stated sigmas", "[calibrate][slow]") {
    // Two panels and seeds; 3 sigma of a bootstrap over 40 steps (a two-sided 0.3 % bound
    // for a Gaussian estimate).
    TempDir t;
    for (const auto &[panel, seed] : std::vector<std::pair<std::string, int>>{{"panel_white", 1}, {"panel_grey", 5}}) {
        INFO(panel);
        const auto d = t / panel;
        REQUIRE(run_cli("synth '" + d.string() + "' --material " + panel + " --steps 40 --seed " + std::to_string(seed)).code == 0);
        const CliResult c = run_cli("calibrate '" + d.string() + "' --json '" + (t / "cal.json").string() + "' --backend cpu");
        REQUIRE(c.code == 0);
        const nlohmann::json j = nlohmann::json::parse(slurp(t / "cal.json"));
        const double k = j["radiometric_constant"], sigma = j["uncertainty"];
        CHECK(sigma > 0);
        CHECK(std::abs(k - kDefaultRadiometricConstant) < 3 * sigma);
    }
}

TEST_CASE("calibrate --write gives a dataset its K and refuses a scan that is no panel", "[calibrate]") {
    TempDir t;
    REQUIRE(run_cli("synth '" + (t / "panel").string() + "' --material panel_white --steps 5").code == 0);
    REQUIRE(run_cli("synth '" + (t / "scan").string() + "' --steps 3").code == 0);
    CHECK_FALSE(read_experiment(t / "scan" / "experiment.json").sensor.radiometric_calibrated);
    const CliResult no = run_cli("calibrate '" + (t / "scan").string() + "' --backend cpu");
    CHECK(no.code != 0);
    CHECK_THAT(no.err, Catch::Contains("reference_reflectance"));
    REQUIRE(run_cli("calibrate '" + (t / "panel").string() + "' --write '" + (t / "scan").string() + "' --backend cpu").code == 0);
    const Experiment e = read_experiment(t / "scan" / "experiment.json");
    CHECK(e.sensor.radiometric_calibrated);
    CHECK(e.sensor.radiometric_constant == Approx(kDefaultRadiometricConstant).epsilon(0.01));
}
