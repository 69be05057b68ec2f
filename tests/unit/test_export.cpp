#include "cli.h"

#include <fitmat/export/identifier.h>
#include <fitmat/export/mdl_writer.h>
#include <fitmat/fit/fit.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/report/fit_json.h>
#include <fitmat/synth/materials.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>

#include <OpenImageIO/imageio.h>

#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>

using namespace fitmat;
using namespace fitmat::test;

namespace {
Material small_material(const std::string &name, Encoding enc) {
    Material m;
    m.name = name;
    m.grid = 2;
    m.family = kernel::FM_GGX_SMITH;
    m.value = 0.5f;
    m.roughness = 0.3f;
    m.encoding = enc;
    m.factors = {4, 90, std::vector<float>(4 * 90)};
    for (int c = 0; c < 4; ++c)
        for (int j = 0; j < 90; ++j) m.factors.values[c * 90 + j] = std::round((0.2f + 0.002f * j + 0.1f * c) * 255) / 255;
    return m;
}
std::string slurp_file(const std::filesystem::path &p) {
    std::ifstream f(p);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}
} // namespace

TEST_CASE("identifiers from free-text names are sanitised, never pasted") {
    for (std::string name : {std::string("kapton\"; export material x() = ..."), std::string("a\nb */ c"), std::string("../../etc"),
                             std::string("\xc3\xa9tain"), std::string(""), std::string("42"), std::string("material")}) {
        std::string id = mdl_identifier(name);
        CHECK(std::regex_match(id, std::regex("[A-Za-z_][A-Za-z0-9_]*")));
        CHECK(id != "material");
        std::string stem = file_stem(name);
        CHECK(std::regex_match(stem, std::regex("[A-Za-z0-9_-]+")));
        std::string lit = mdl_string(name);
        CHECK(lit.find('\n') == std::string::npos);
        for (size_t i = 0; i < lit.size(); ++i)
            if (lit[i] == '"') CHECK((i > 0 && lit[i - 1] == '\\'));
    }
}

TEST_CASE("the exported MDL module has the structure MDL.md requires") {
    TempDir dir;
    Material m = small_material("kapton\"; export material x() = 1", Encoding::u8);
    write_material(dir / "mat", m);
    std::string id = mdl_identifier(m.name);
    std::string text = slurp_file(dir / "mat" / (id + ".mdl"));
    CHECK(text.rfind("mdl 1.6;\n", 0) == 0);
    for (const char *imp : {"import ::df::*;", "import ::tex::*;", "import ::state::*;", "import ::anno::*;"}) CHECK_THAT(text, Catch::Contains(imp));
    CHECK_THAT(text, !Catch::Contains("import ::df;"));
    CHECK_THAT(text, Catch::Contains("export material " + id + "("));
    CHECK_THAT(text, Catch::Contains("df::microfacet_ggx_smith_bsdf(roughness_u:"));
    // Balanced constructs.
    for (auto [open, close] : {std::pair{'(', ')'}, std::pair{'{', '}'}, std::pair{'[', ']'}})
        CHECK(std::count(text.begin(), text.end(), open) == std::count(text.begin(), text.end(), close));
    // Every texture is a uniform parameter with gamma_linear, and its file exists.
    std::regex tex("uniform texture_2d (cell_[0-9]+_[0-9]+) = texture_2d\\(\"\\./([^\"]+)\", tex::gamma_linear\\)");
    int textures = 0;
    for (auto it = std::sregex_iterator(text.begin(), text.end(), tex); it != std::sregex_iterator(); ++it) {
        CHECK(std::filesystem::exists(dir / "mat" / (*it)[2].str()));
        CHECK_THAT(text, Catch::Contains("values: " + (*it)[1].str() + ","));
        ++textures;
    }
    CHECK(textures == 4);
    // The pasted name appears only inside escaped string literals: one material is
    // declared, and the name's quote is escaped.
    std::regex decl("\nexport material ");
    CHECK(std::distance(std::sregex_iterator(text.begin(), text.end(), decl), std::sregex_iterator()) == 1);
    CHECK_THAT(text, Catch::Contains("kapton\\\"; export"));
}

TEST_CASE("factor textures hold the curve bottom-up and read back exactly") {
    for (Encoding enc : {Encoding::u8, Encoding::u16, Encoding::floating}) {
        TempDir dir;
        Material m = small_material("paint", enc);
        write_material(dir / "mat", m);
        auto in = OIIO::ImageInput::open((dir / "mat" / texture_name(m, 1, 0)).string());
        REQUIRE(in);
        CHECK(in->spec().width == 1);
        CHECK(in->spec().height == 90);
        std::vector<float> px(90);
        in->read_image(0, 0, 0, 1, OIIO::TypeDesc::FLOAT, px.data());
        // Cell (1, 0) is cell index 2; the image's last (bottom) row is theta = 0.5 deg.
        CHECK(px[89] == Approx(m.factors.values[2 * 90 + 0]).margin(1e-6));
        CHECK(px[0] == Approx(m.factors.values[2 * 90 + 89]).margin(1e-6));
        Material back = read_material(dir / "mat");
        REQUIRE(back.factors.values.size() == m.factors.values.size());
        for (size_t i = 0; i < m.factors.values.size(); ++i) CHECK(back.factors.values[i] == Approx(m.factors.values[i]).margin(1e-6));
        CHECK(back.family == m.family);
    }
}

TEST_CASE("a material.json whose keys have the wrong types is refused naming the file") {
    // Found by fuzz_material: a number where the format string belongs escaped as a JSON
    // type error (tests/fuzz/regressions/material/format-is-a-number).
    TempDir dir;
    write_material(dir / "mat", small_material("paint", Encoding::floating));
    const auto file = dir / "mat" / "material.json";
    nlohmann::json j = nlohmann::json::parse(std::ifstream(file));
    for (const char *key : {"format", "name", "grid", "family", "texture_rows"}) {
        nlohmann::json bad = j;
        bad[key] = bad[key].is_string() ? nlohmann::json(8) : nlohmann::json("eight");
        std::ofstream(file) << bad.dump();
        CAPTURE(key);
        CHECK_THROWS_WITH(read_material(dir / "mat"), Catch::Contains(file.string()));
    }
}

TEST_CASE("encodings clip and quantise as stated") {
    FactorTable t{1, 4, {0.5f, 1.5f, -0.2f, 0.123456f}};
    EncodingCost c8, cf;
    FactorTable u8 = encode(t, Encoding::u8, &c8), fl = encode(t, Encoding::floating, &cf);
    CHECK(u8.values[1] == 1.0f);
    CHECK(u8.values[2] == 0.0f);
    CHECK(u8.values[3] == Approx(31.0 / 255));
    CHECK(c8.clipped_share == Approx(0.25));
    CHECK(c8.max_quantization <= 0.5 / 255 + 1e-7);
    CHECK(fl.values[1] == 1.5f);
    CHECK(cf.clipped_share == 0);
    FactorTable big{1, 2, {100.0f, 2.0f}};
    CHECK(encode(big, Encoding::floating).values[0] == kMaxFloatFactor);
}

TEST_CASE("a fitted material loads back and reproduces its fitted grids within the encoding") {
    synth::Options o;
    o.material = "white_paint";
    o.steps = 60;
    o.noise = false;
    synth::Scan s = synth::synthesize(o);
    Dataset d = make_dataset(s.experiment, s.clouds);
    FitOptions fo;
    fo.grid = 4;
    fo.values = fo.roughnesses = 16;
    fo.encoding = Encoding::u8;
    auto engine = make_cpu_engine();
    FitResult r = fit_dataset(d, fo, *engine);
    TempDir dir;
    write_material(dir / "mat", r.material, {{"fit.json", report::fit_json(r).dump()}});
    Material back = read_material(dir / "mat");
    Layout L = make_layout(d.experiment, r.reference.spec);
    SimGrids a = simulate_material(*engine, L, r.material), b = simulate_material(*engine, L, back);
    for (size_t i = 0; i < a.power.size(); ++i) {
        if (std::isnan(a.power[i])) { CHECK(std::isnan(b.power[i])); continue; }
        CHECK(b.power[i] == Approx(a.power[i]).epsilon(1e-6));  // the same u8 codes come back
    }
    // Noiseless data: the in-sample relative error is small (u8: 1/255 steps).
    CHECK(double(report::fit_json(r)["metrics"]["in_sample"]["mre"]) < 0.02);
}

TEST_CASE("every synth material fits below 2% in-sample, and Nelder-Mead matches the grid search cheaply") {
    // Default settings on default scans (seed 1). The paper reports < 2 % relative
    // per-position error in-sample; the optimizer must reach 99 % of the grid search's
    // best reward with at most 5 % of its evaluations.
    auto engine = make_cpu_engine();
    for (const auto &mat : synth::library()) {
        synth::Options o;
        o.material = mat.name;
        synth::Scan s = synth::synthesize(o);
        Dataset d = make_dataset(s.experiment, s.clouds);
        FitOptions fo;              // defaults, less the report-only extras that do not
        fo.compare_encodings = false;  // change the material (the held-out folds and the
        fo.folds = 0;                  // other encodings' own fits), to keep the test short
        FitResult r = fit_dataset(d, fo, *engine);
        const nlohmann::json j = report::fit_json(r);
        INFO(mat.name);
        CHECK(double(j["metrics"]["in_sample"]["mre"]) < 0.02);
        double grid_best = 0, nm_best = 0;
        for (const auto &run : j["optimizers"]) {
            if (run["algorithm"] == "grid") grid_best = run["reward"];
            else nm_best = std::max(nm_best, double(run["reward"]));
        }
        // The fit gives the optimizers 5 % of the grid search's evaluations (a budget, so not
        // checked here); what can fail is the reward they reach with it.
        CHECK(nm_best >= 0.99 * grid_best);
    }
}

TEST_CASE("fitmat simulate scans a material folder into a dataset whose grids match the fit") {
    TempDir dir;
    REQUIRE(run_cli("synth '" + (dir / "scan").string() + "' --material black_paint --steps 40").code == 0);
    CliResult fit = run_cli("fit '" + (dir / "scan").string() + "' --out '" + (dir / "mat").string() + "' --grid 8 --folds 0 --no-correct");
    INFO(fit.err);
    REQUIRE(fit.code == 0);
    // report.html: every image it shows exists, and its numbers are fit.json's.
    std::string page = slurp_file(dir / "mat/report.html");
    std::regex img("<img src=\"([^\"]+)\"");
    int images = 0;
    for (auto it = std::sregex_iterator(page.begin(), page.end(), img); it != std::sregex_iterator(); ++it, ++images)
        CHECK(std::filesystem::exists(dir / "mat" / (*it)[1].str()));
    CHECK(images >= 6);
    auto report = nlohmann::json::parse(slurp_file(dir / "mat/fit.json"));
    char mre[32];
    std::snprintf(mre, sizeof mre, "%.2f%%", 100 * double(report["metrics"]["in_sample"]["mre"]));
    CHECK_THAT(page, Catch::Contains(std::string("<td id=\"in_sample_mre\">") + mre + "</td>"));
    CliResult sim = run_cli("simulate --material '" + (dir / "mat").string() + "' --experiment '" + (dir / "scan/experiment.json").string() +
                            "' --out '" + (dir / "sim").string() + "'");
    INFO(sim.err);
    REQUIRE(sim.code == 0);
    GridSet ref = compute_grids(read_dataset(dir / "scan"), 8), got = compute_grids(read_dataset(dir / "sim"), 8);
    GridMetrics m = compare_grids(ref, got);
    // The simulated dataset is read back like any scan: digits are whole (0.42 % steps)
    // and the reader sees one return per beam rather than the fit's range samples, so
    // 3 % rather than the fit's in-sample 1 %.
    CHECK(m.mean_mre < 0.03);
    CHECK(run_cli("simulate --material '" + (dir / "nothing").string() + "' --experiment '" + (dir / "scan/experiment.json").string() +
                  "' --out '" + (dir / "sim2").string() + "'").code == 1);
    CHECK(!std::filesystem::exists(dir / "sim2"));
}
