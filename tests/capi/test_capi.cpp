// The C API through libfitmat.so alone: its error paths (NULL handles, wrong
// sizes, dead handles, bad paths), scans from folders and from memory, fits, materials,
// per-hit evaluation and diagnosis; and the C++ wrapper (fitmat.hpp) the CLI is built on.
// Scans come from the CLI's synth.
#include <fitmat/fitmat.h>
#include <fitmat/fitmat.hpp>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path &p) {
    std::ifstream f(p, std::ios::binary);
    std::stringstream ss;
    ss << f.rdbuf();
    return ss.str();
}

// A small synth scan written once per test process (20 steps, 4 sub-rays) in a folder
// removed when the process exits.
const fs::path &scan_dir() {
    struct Dir {
        fs::path path;
        Dir() {
            std::random_device rd;
            path = fs::temp_directory_path() / ("fitmat-capi-" + std::to_string(rd()));
            fs::create_directories(path);
            std::string cmd = std::string(FITMAT_CLI) + " synth '" + (path / "scan").string() + "' --steps 20 --subrays 4 --seed 5 > /dev/null";
            REQUIRE(std::system(cmd.c_str()) == 0);
        }
        ~Dir() {
            std::error_code ec;
            fs::remove_all(path, ec);
        }
    };
    static const Dir dir;
    return dir.path;
}

struct Ctx {
    fm_context *ctx = nullptr;
    Ctx() {
        fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
        o.backend = FM_BACKEND_CPU;
        REQUIRE(fm_context_create(&ctx, &o) == FM_OK);
    }
    ~Ctx() { fm_context_destroy(ctx); }
};

// The points of a binary PLY that synth wrote (float x, y, z, ushort intensity).
std::vector<float> read_synth_ply(const fs::path &p) {
    std::string s = slurp(p);
    auto end = s.find("end_header\n");
    REQUIRE(end != std::string::npos);
    std::size_t n = std::stoul(s.substr(s.find("element vertex ") + 15));
    const char *d = s.data() + end + 11;
    std::vector<float> out;
    for (std::size_t i = 0; i < n; ++i, d += 14) {
        float xyz[3];
        std::uint16_t q;
        std::memcpy(xyz, d, 12);
        std::memcpy(&q, d + 12, 2);
        out.insert(out.end(), {xyz[0], xyz[1], xyz[2], float(q)});
    }
    return out;
}

} // namespace

TEST_CASE("C API: version at compile time and at run time agree") {
    int a = -1, b = -1, c = -1;
    fm_version(&a, &b, &c);
    CHECK(a == FM_VERSION_MAJOR);
    CHECK(b == FM_VERSION_MINOR);
    CHECK(c == FM_VERSION_PATCH);
    fm_version(nullptr, nullptr, nullptr);
    CHECK(std::string(fm_version_string()) == std::to_string(a) + "." + std::to_string(b) + "." + std::to_string(c));
}

TEST_CASE("C API: NULL everywhere returns a status and a message, never crashes") {
    Ctx c;
    auto invalid = [](fm_status s) {
        CHECK(s == FM_ERR_INVALID_ARGUMENT);
        CHECK(std::strlen(fm_last_error()) > 0);
    };
    invalid(fm_context_create(nullptr, nullptr));
    invalid(fm_context_device(nullptr, nullptr, nullptr));
    fm_scan *scan = reinterpret_cast<fm_scan *>(1);
    invalid(fm_scan_open(&scan, nullptr, "x"));
    CHECK(scan == nullptr);
    invalid(fm_scan_open(&scan, c.ctx, nullptr));
    invalid(fm_scan_open(nullptr, c.ctx, "x"));
    invalid(fm_scan_from_memory(&scan, c.ctx, nullptr, nullptr, 0));
    invalid(fm_scan_steps(nullptr, nullptr));
    fm_grids g{};
    invalid(fm_scan_grids(&g, nullptr, 4, 1));
    invalid(fm_scan_grids(nullptr, nullptr, 4, 1));
    fm_material *m = nullptr;
    invalid(fm_fit(&m, nullptr, c.ctx, nullptr, nullptr));
    invalid(fm_material_load(&m, nullptr));
    invalid(fm_material_save(nullptr, "x"));
    invalid(fm_material_mdl(nullptr, nullptr));
    invalid(fm_material_grid(nullptr, nullptr));
    invalid(fm_material_evaluate(nullptr, nullptr, c.ctx, nullptr, nullptr, nullptr, nullptr, nullptr, 1));
    invalid(fm_simulate(nullptr, c.ctx, nullptr, "{}", "x", nullptr));
    invalid(fm_fit_folder(nullptr, c.ctx, nullptr, nullptr, "x"));
    const char *name = nullptr;
    invalid(fm_scan_material(&name, nullptr));
    invalid(fm_material_name(nullptr, nullptr));
    char *json = nullptr;
    invalid(fm_scan_grids_json(&json, nullptr, 4));
    invalid(fm_scan_grid_figures(nullptr, 4, "x"));
    invalid(fm_compare(&json, nullptr, nullptr, nullptr));
    invalid(fm_diagnose_effects(nullptr));
    invalid(fm_diagnose(&json, c.ctx, nullptr, nullptr));
    invalid(fm_diagnose(nullptr, nullptr, nullptr, nullptr));
    // Destroying NULL does nothing; freeing NULL does nothing.
    fm_context_destroy(nullptr);
    fm_scan_destroy(nullptr);
    fm_material_destroy(nullptr);
    fm_grids_release(nullptr);
    fm_free(nullptr);
    // A success clears the message.
    const char *backend = nullptr;
    CHECK(fm_context_device(&backend, nullptr, c.ctx) == FM_OK);
    CHECK(std::string(backend) == "cpu");
    CHECK(std::string(fm_last_error()).empty());
}

TEST_CASE("C API: a destroyed handle is reported, not used") {
    fm_context *ctx = nullptr;
    fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
    o.backend = FM_BACKEND_CPU;
    REQUIRE(fm_context_create(&ctx, &o) == FM_OK);
    fm_context_destroy(ctx);
    CHECK(fm_context_device(nullptr, nullptr, ctx) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("not a live handle"));
    fm_context_destroy(ctx);   // a second destroy is detected and ignored
    fm_scan *scan = nullptr;
    CHECK(fm_scan_open(&scan, ctx, scan_dir().string().c_str()) == FM_ERR_INVALID_ARGUMENT);
}

TEST_CASE("C API: bad paths, wrong sizes and unset option structs give one clear error") {
    Ctx c;
    fm_scan *scan = nullptr;
    const std::string missing = (scan_dir() / "no-such-scan").string();
    fm_status s = fm_scan_open(&scan, c.ctx, missing.c_str());
    CHECK((s == FM_ERR_BAD_INPUT || s == FM_ERR_IO));
    CHECK_THAT(fm_last_error(), Catch::Contains("no-such-scan"));
    CHECK(scan == nullptr);
    fm_material *m = nullptr;
    CHECK(fm_material_load(&m, missing.c_str()) != FM_OK);
    CHECK_THAT(fm_last_error(), Catch::Contains("no-such-scan"));

    const std::string exp = slurp(scan_dir() / "scan" / "experiment.json");
    std::vector<fm_step_points> steps(3);
    CHECK(fm_scan_from_memory(&scan, c.ctx, exp.c_str(), steps.data(), steps.size()) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("20 steps"));
    CHECK(fm_scan_from_memory(&scan, c.ctx, "{not json", steps.data(), 3) == FM_ERR_BAD_INPUT);

    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    fm_grids g{};
    g.steps = 7;   // caller-provided buffers of the wrong shape
    g.n = 4;
    CHECK(fm_scan_grids(&g, scan, 4, 0) == FM_ERR_INVALID_ARGUMENT);
    CHECK(fm_scan_grids(&g, scan, 0, 1) == FM_ERR_INVALID_ARGUMENT);
    CHECK(fm_scan_grids(&g, scan, 65, 1) == FM_ERR_INVALID_ARGUMENT);
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.struct_size = 0;
    CHECK(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("struct_size"));
    fo = FM_FIT_OPTIONS_INIT;
    fo.optimizer = "gradient";
    CHECK(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("neldermead"));
    fm_scan_destroy(scan);
}

TEST_CASE("C API: a scan from memory grids exactly as the same scan from its folder") {
    Ctx c;
    const fs::path dir = scan_dir() / "scan";
    fm_scan *a = nullptr, *b = nullptr;
    REQUIRE(fm_scan_open(&a, c.ctx, dir.string().c_str()) == FM_OK);
    const std::string exp = slurp(dir / "experiment.json");
    auto j = nlohmann::json::parse(exp);
    std::vector<std::vector<float>> pts;
    std::vector<fm_step_points> steps;
    for (const auto &s : j["steps"]) pts.push_back(read_synth_ply(dir / s["cloud"].get<std::string>()));
    for (const auto &p : pts) steps.push_back({p.data(), p.size() / 4});
    REQUIRE(fm_scan_from_memory(&b, c.ctx, exp.c_str(), steps.data(), steps.size()) == FM_OK);
    size_t n_steps = 0;
    REQUIRE(fm_scan_steps(&n_steps, b) == FM_OK);
    CHECK(n_steps == 20);

    fm_grids ga{}, gb{};
    REQUIRE(fm_scan_grids(&ga, a, 8, 1) == FM_OK);
    // Caller-provided buffers, power and hits only.
    std::vector<double> power(20 * 64);
    std::vector<int32_t> hits(20 * 64);
    gb.steps = 20;
    gb.n = 8;
    gb.power = power.data();
    gb.hits = hits.data();
    REQUIRE(fm_scan_grids(&gb, b, 8, 0) == FM_OK);
    int valid = 0;
    for (size_t i = 0; i < 20 * 64; ++i) {
        CHECK(ga.hits[i] == hits[i]);
        if (std::isnan(ga.power[i])) CHECK(std::isnan(power[i]));
        else {
            CHECK(ga.power[i] == power[i]);
            ++valid;
        }
    }
    CHECK(valid > 500);
    CHECK(ga.step_limit == gb.step_limit);
    fm_grids_release(&ga);
    CHECK(ga.power == nullptr);
    fm_scan_destroy(a);
    fm_scan_destroy(b);
}

TEST_CASE("C API: fit, save, load, export and evaluate a material") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 4;
    fo.folds = 0;
    fm_material *m = nullptr;
    char *report = nullptr;
    REQUIRE(fm_fit(&m, &report, c.ctx, scan, &fo) == FM_OK);
    REQUIRE(report);
    auto rep = nlohmann::json::parse(report);
    fm_free(report);
    CHECK(rep["grid"] == 4);
    int n = 0;
    CHECK(fm_material_grid(&n, m) == FM_OK);
    CHECK(n == 4);
    const fs::path out = scan_dir() / "material";
    REQUIRE(fm_material_save(m, out.string().c_str()) == FM_OK);
    fm_material *back = nullptr;
    REQUIRE(fm_material_load(&back, out.string().c_str()) == FM_OK);
    char *mdl = nullptr;
    REQUIRE(fm_material_mdl(&mdl, back) == FM_OK);
    CHECK_THAT(std::string(mdl), Catch::Contains("df::measured_factor"));
    fm_free(mdl);

    // Radiometry: P R^2 / cos(theta) does not depend on the range, and the reading is
    // eq. 1 inverted.
    std::vector<float> u = {0.4f, 0.4f, 0.6f}, v = {0.6f, 0.6f, 0.4f}, th = {30, 30, 10}, r = {1.0f, 2.0f, 1.0f};
    std::vector<float> p(3), d(3), p2(3);
    REQUIRE(fm_material_evaluate(p.data(), d.data(), c.ctx, back, u.data(), v.data(), th.data(), r.data(), 3) == FM_OK);
    CHECK(p[0] > 0);
    CHECK(p[1] * 4 == Approx(p[0]).epsilon(1e-5));
    CHECK(d[0] == Approx(std::log(p[0] / 1.0042e-6) / std::log(1.00422)).epsilon(1e-4));
    // The loaded material evaluates as the fitted one.
    REQUIRE(fm_material_evaluate(p2.data(), nullptr, c.ctx, m, u.data(), v.data(), th.data(), r.data(), 3) == FM_OK);
    for (int i = 0; i < 3; ++i) CHECK(p2[size_t(i)] == Approx(p[size_t(i)]).epsilon(1e-6));
    fm_material_destroy(back);
    fm_material_destroy(m);
    fm_scan_destroy(scan);

    // A folder whose base has a second lobe: its term adds to the power as the same lobe
    // alone would, (B + L1 + L2) F - (B + L1) F = (B + L2) F - B F, on the same factors.
    const nlohmann::json saved = nlohmann::json::parse(std::ifstream(out / "material.json"));
    auto with = [&](const char *name, const nlohmann::json &lobe, const nlohmann::json &lobe2) {
        const fs::path dir = scan_dir() / name;
        fs::remove_all(dir);
        fs::copy(out, dir, fs::copy_options::recursive);
        nlohmann::json j = saved;
        j.erase("lobe");
        j.erase("lobe2");
        if (!lobe.is_null()) j["lobe"] = lobe;
        if (!lobe2.is_null()) j["lobe2"] = lobe2;
        std::ofstream(dir / "material.json") << j.dump();
        fm_material *mm = nullptr;
        REQUIRE(fm_material_load(&mm, dir.string().c_str()) == FM_OK);
        std::vector<float> pw(3);
        REQUIRE(fm_material_evaluate(pw.data(), nullptr, c.ctx, mm, u.data(), v.data(), th.data(), r.data(), 3) == FM_OK);
        fm_material_destroy(mm);
        return pw;
    };
    const nlohmann::json l1 = {{"family", "ggx"}, {"weight", 0.2}, {"roughness", 0.15}}, l2 = {{"weight", 0.1}, {"roughness", 0.03}};
    const nlohmann::json l2_alone = {{"family", "ggx"}, {"weight", 0.1}, {"roughness", 0.03}};
    const auto none = with("m0", nullptr, nullptr), one = with("m1", l1, nullptr), two = with("m2", l1, l2), other = with("m3", l2_alone, nullptr);
    for (int i = 0; i < 3; ++i) {
        CHECK(two[size_t(i)] > one[size_t(i)]);
        // float sums of three terms: 1e-5 relative of the largest
        CHECK(two[size_t(i)] - one[size_t(i)] == Approx(other[size_t(i)] - none[size_t(i)]).margin(1e-5 * two[size_t(i)]));
    }
}

TEST_CASE("C API: diagnosis returns the findings as JSON") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    fm_diagnose_options o = FM_DIAGNOSE_OPTIONS_INIT;
    o.grid = 8;
    o.effects = "saturation,specular_lobe";
    char *json = nullptr;
    REQUIRE(fm_diagnose(&json, c.ctx, scan, &o) == FM_OK);
    auto j = nlohmann::json::parse(json);
    fm_free(json);
    CHECK(j["grid"] == 8);
    for (const auto &cand : j["candidates"]) CHECK((cand["effect"] == "saturation" || cand["effect"] == "specular_lobe"));
    // The C API's diagnosis is the CLI's: the same findings and baseline on the same scan.
    const std::filesystem::path cli_json = scan_dir() / "diagnosis_cli.json";
    const std::string cmd = std::string(FITMAT_CLI) + " diagnose '" + (scan_dir() / "scan").string() +
                            "' --grid 8 --effects saturation,specular_lobe --json '" + cli_json.string() + "' > /dev/null";
    REQUIRE(std::system(cmd.c_str()) == 0);
    std::ifstream cf(cli_json);
    const auto cli = nlohmann::json::parse(cf);
    REQUIRE(cli["findings"].size() == j["findings"].size());
    for (std::size_t i = 0; i < j["findings"].size(); ++i) {
        CHECK(j["findings"][i]["effect"] == cli["findings"][i]["effect"]);
        CHECK(double(j["findings"][i]["gain"]) == Approx(double(cli["findings"][i]["gain"])).epsilon(1e-6));
    }
    CHECK(j["baseline"]["family"] == cli["baseline"]["family"]);
    CHECK(double(j["baseline"]["rmse"]) == Approx(double(cli["baseline"]["rmse"])).epsilon(1e-6));
    // synth clips nothing below its max_digits: no ceiling is named on this scan.
    for (const auto &f : j["findings"]) CHECK(f["effect"] != "saturation");
    o.effects = "glare";
    CHECK(fm_diagnose(&json, c.ctx, scan, &o) == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("glare"));
    CHECK(j["baseline"].contains("family"));
    fm_scan_destroy(scan);
}

TEST_CASE("C API: batch plan, fit and index, with their argument errors") {
    Ctx c;
    const fs::path out = scan_dir() / "batch";
    const std::string scan = (scan_dir() / "scan").string();
    const char *paths[] = {scan.c_str(), "/nonexistent/scan"};
    char *items = nullptr;
    REQUIRE(fm_batch_plan(&items, paths, 2) == FM_OK);
    auto plan = nlohmann::json::parse(items);
    fm_free(items);
    REQUIRE(plan.size() == 2);
    CHECK(plan[0]["name"] == "scan");
    CHECK(fm_batch_plan(&items, nullptr, 2) == FM_ERR_INVALID_ARGUMENT);
    CHECK(fm_batch_plan(&items, paths, 0) == FM_ERR_BAD_INPUT);

    fm_fit_options o = FM_FIT_OPTIONS_INIT;
    o.grid = 4;
    o.folds = 0;
    char *outcome = nullptr;
    CHECK(fm_batch_fit(&outcome, c.ctx, paths[0], out.c_str(), "../escape", &o, 0) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("folder name"));
    CHECK(fm_batch_fit(&outcome, nullptr, paths[0], out.c_str(), "scan", &o, 0) == FM_ERR_INVALID_ARGUMENT);
    nlohmann::json outcomes = nlohmann::json::array();
    for (int i = 0; i < 2; ++i) {
        REQUIRE(fm_batch_fit(&outcome, c.ctx, paths[i], out.c_str(), plan[i]["name"].get<std::string>().c_str(), &o, 0) == FM_OK);
        outcomes.push_back(nlohmann::json::parse(outcome));
        fm_free(outcome);
    }
    CHECK(outcomes[0]["status"] == "fitted");
    CHECK(outcomes[1]["status"] == "failed");     // an outcome, not an error status
    CHECK_THAT(outcomes[1]["error"].get<std::string>(), Catch::Contains("/nonexistent/scan"));
    CHECK(fs::exists(out / "scan" / "batch.json"));
    REQUIRE(fm_batch_fit(&outcome, c.ctx, paths[0], out.c_str(), "scan", &o, 0) == FM_OK);
    CHECK(nlohmann::json::parse(outcome)["status"] == "skipped");
    fm_free(outcome);
    REQUIRE(fm_batch_index(out.c_str(), outcomes.dump().c_str()) == FM_OK);
    CHECK_THAT(slurp(out / "summary.csv"), Catch::Contains("\nscan,fitted,"));
    CHECK(fm_batch_index(out.c_str(), "{\"not\": \"an array\"}") == FM_ERR_BAD_INPUT);
    CHECK(fm_batch_index(out.c_str(), "[{\"name\": \"x\", \"dataset\": \"d\", \"status\": \"done\"}]") == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("status"));
}

TEST_CASE("C API: separate contexts work from several threads at once") {
    // Each thread opens, grids, fits and evaluates on its own context; CI runs this under
    // ThreadSanitizer (scripts/sanitize.sh tsan). All must agree exactly.
    const std::string dir = (scan_dir() / "scan").string();
    constexpr int threads = 3, hits = 64;
    std::vector<std::vector<double>> power(threads);
    std::vector<std::vector<float>> evaluated(threads, std::vector<float>(hits));
    std::vector<int> status(threads, -100);
    std::vector<float> u(hits), v(hits), theta(hits), range(hits, 1.0f);
    for (int k = 0; k < hits; ++k) {
        u[size_t(k)] = float(k % 8) / 8 + 0.05f;
        v[size_t(k)] = float(k / 8) / 8 + 0.05f;
        theta[size_t(k)] = float(k);
    }
    std::vector<std::thread> t;
    for (int i = 0; i < threads; ++i)
        t.emplace_back([&, i] {
            fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
            o.backend = FM_BACKEND_CPU;
            fm_context *ctx = nullptr;
            fm_scan *scan = nullptr;
            fm_material *m = nullptr;
            fm_grids g{};
            fm_fit_options fo = FM_FIT_OPTIONS_INIT;
            fo.grid = 2;
            fo.folds = 0;
            int s = fm_context_create(&ctx, &o);
            if (s == FM_OK) s = fm_scan_open(&scan, ctx, dir.c_str());
            if (s == FM_OK) s = fm_scan_grids(&g, scan, 6, 1);
            if (s == FM_OK) power[size_t(i)].assign(g.power, g.power + 20 * 36);
            if (s == FM_OK) s = fm_fit(&m, nullptr, ctx, scan, &fo);
            if (s == FM_OK)
                s = fm_material_evaluate(evaluated[size_t(i)].data(), nullptr, ctx, m, u.data(), v.data(), theta.data(), range.data(), hits);
            fm_grids_release(&g);
            fm_material_destroy(m);
            fm_scan_destroy(scan);
            fm_context_destroy(ctx);
            status[size_t(i)] = s;
        });
    for (auto &x : t) x.join();
    for (int i = 0; i < threads; ++i) CHECK(status[size_t(i)] == FM_OK);
    for (size_t k = 0; k < power[0].size(); ++k)
        for (int i = 1; i < threads; ++i)
            if (!std::isnan(power[0][k])) CHECK(power[size_t(i)][k] == power[0][k]);
    for (int i = 1; i < threads; ++i) CHECK(evaluated[size_t(i)] == evaluated[0]);
    CHECK(evaluated[0][10] > 0);
}

namespace {

// Counts the progress points and stops the call at the `stop_at`-th (0: never).
struct Stopper {
    int calls = 0, stop_at = 0;
    std::vector<std::string> stages;
    static int on_progress(void *user, const char *stage, double fraction) {
        auto *s = static_cast<Stopper *>(user);
        ++s->calls;
        if (s->stages.empty() || s->stages.back() != stage) s->stages.emplace_back(stage);
        CHECK(fraction >= 0);
        CHECK(fraction <= 1);
        return s->stop_at > 0 && s->calls >= s->stop_at;
    }
};

fm_context *progress_context(Stopper &s) {
    fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
    o.backend = FM_BACKEND_CPU;
    o.progress = &Stopper::on_progress;
    o.progress_user = &s;
    fm_context *ctx = nullptr;
    REQUIRE(fm_context_create(&ctx, &o) == FM_OK);
    return ctx;
}

} // namespace

TEST_CASE("C API: the progress callback sees the stages and stops a fit that then writes nothing") {
    Stopper go;
    fm_context *ctx = progress_context(go);
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 4;
    fo.folds = 0;
    const fs::path whole = scan_dir() / "progress-whole", stopped = scan_dir() / "progress-stopped";
    char *report = nullptr;
    REQUIRE(fm_fit_folder(&report, ctx, scan, &fo, whole.string().c_str()) == FM_OK);
    CHECK(nlohmann::json::parse(report)["grid"] == 4);
    fm_free(report);
    CHECK(fs::exists(whole / "fit.json"));
    CHECK(fs::exists(whole / "report.html"));
    CHECK(go.calls > 3);
    CHECK(go.stages.front() == "radiometric scale");

    // Stopped halfway: FM_ERR_CANCELLED, no folder, no temporary beside it.
    Stopper halfway;
    halfway.stop_at = go.calls / 2;
    fm_context *ctx2 = progress_context(halfway);
    report = reinterpret_cast<char *>(1);
    CHECK(fm_fit_folder(&report, ctx2, scan, &fo, stopped.string().c_str()) == FM_ERR_CANCELLED);
    CHECK(report == nullptr);
    CHECK_THAT(fm_last_error(), Catch::Contains("progress callback"));
    CHECK(halfway.calls == halfway.stop_at);   // it stopped at that point, not later
    CHECK(!fs::exists(stopped));
    for (const auto &e : fs::directory_iterator(scan_dir())) CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);

    // A batch fit stopped is an outcome, "interrupted", and writes nothing either.
    Stopper at_once;
    at_once.stop_at = 1;
    fm_context *ctx3 = progress_context(at_once);
    char *outcome = nullptr;
    const std::string dir = (scan_dir() / "scan").string(), root = (scan_dir() / "progress-batch").string();
    REQUIRE(fm_batch_fit(&outcome, ctx3, dir.c_str(), root.c_str(), "scan", &fo, 0) == FM_OK);
    CHECK(nlohmann::json::parse(outcome)["status"] == "interrupted");
    fm_free(outcome);
    CHECK(!fs::exists(fs::path(root) / "scan"));
    fm_scan_destroy(scan);
    fm_context_destroy(ctx3);
    fm_context_destroy(ctx2);
    fm_context_destroy(ctx);
}

TEST_CASE("C API: an older caller's shorter option struct keeps the defaults of the fields it lacks") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 2;
    fo.folds = 0;
    fo.glossy = "not a family";   // beyond the size the caller states: never read
    fm_material *m = nullptr;
    fo.struct_size = offsetof(fm_fit_options, glossy);
    REQUIRE(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_OK);
    fm_material_destroy(m);
    fo.struct_size = sizeof fo;   // now it is read, and refused
    CHECK(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("'not a family'"));
    fo.glossy = "diffuse";   // a family, but not a glossy one
    CHECK(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("options.glossy"));
    fm_scan_destroy(scan);
}

TEST_CASE("C API: grids as JSON agree with the arrays; simulate with a threshold; compare a simulation with its scan") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    const char *sample = nullptr;
    REQUIRE(fm_scan_material(&sample, scan) == FM_OK);
    CHECK(std::string(sample) == "white_paint");   // synth's default sample
    char *text = nullptr;
    REQUIRE(fm_scan_grids_json(&text, scan, 4) == FM_OK);
    const auto j = nlohmann::json::parse(text);
    fm_free(text);
    fm_grids g{};
    REQUIRE(fm_scan_grids(&g, scan, 4, 1) == FM_OK);
    REQUIRE(j["steps"].size() == g.steps);
    CHECK(j["step_limit"] == g.step_limit);
    for (std::size_t s = 0; s < g.steps; ++s)
        for (std::size_t i = 0; i < 4; ++i)
            for (std::size_t k = 0; k < 4; ++k) {
                const double p = g.power[(s * 4 + i) * 4 + k];
                const auto &x = j["steps"][s]["power"][i][k];
                if (std::isnan(p)) CHECK(x.is_null());
                else CHECK(x.get<double>() == p);
            }
    fm_grids_release(&g);
    CHECK(fm_scan_grids_json(&text, scan, 0) == FM_ERR_INVALID_ARGUMENT);

    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 4;
    fo.folds = 0;
    fm_material *m = nullptr;
    REQUIRE(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_OK);
    const char *name = nullptr;
    REQUIRE(fm_material_name(&name, m) == FM_OK);
    CHECK(std::string(name) == "white_paint");
    const std::string exp = slurp(scan_dir() / "scan" / "experiment.json");
    const fs::path all = scan_dir() / "sim-all", some = scan_dir() / "sim-threshold";
    std::size_t n_all = 0, n_some = 0;
    fm_simulate_options so = FM_SIMULATE_OPTIONS_INIT;
    REQUIRE(fm_simulate(&n_all, c.ctx, m, exp.c_str(), all.string().c_str(), &so) == FM_OK);
    // A threshold at the mean reading of normal incidence (eq. 1 inverted) drops the
    // weaker returns of the later steps (cos theta) but keeps the stronger ones.
    double mean = 0;
    int cells = 0;
    for (const auto &row : j["steps"][0]["power"])
        for (const auto &x : row)
            if (x.is_number()) {
                mean += x.get<double>();
                ++cells;
            }
    REQUIRE(cells > 0);
    so.threshold_digits = std::log(mean / cells / 1.0042e-6) / std::log(1.00422);
    REQUIRE(fm_simulate(&n_some, c.ctx, m, exp.c_str(), some.string().c_str(), &so) == FM_OK);
    CHECK(n_all > 20000);
    CHECK(n_some > 0);
    CHECK(n_some < n_all);
    so.experiment_name = "my/experiment.json";
    CHECK(fm_simulate(nullptr, c.ctx, m, "{ not json", some.string().c_str(), &so) == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("my/experiment.json"));

    // The noise-free simulation of a material fitted on this scan predicts it within the
    // scan's own noise: synth's 5% speckle averages over ~70 returns per cell to ~0.6%.
    fm_scan *sim = nullptr;
    REQUIRE(fm_scan_open(&sim, c.ctx, all.string().c_str()) == FM_OK);
    REQUIRE(fm_compare(&text, m, scan, sim) == FM_OK);
    const auto cmp = nlohmann::json::parse(text);
    fm_free(text);
    CHECK(cmp["grid"] == 4);
    CHECK(cmp["step_limit"] == 20);
    CHECK(cmp["mre"].get<double>() < 0.02);
    CHECK(cmp["corrections"]["effects"].empty());
    fm_scan_destroy(sim);
    fm_material_destroy(m);
    fm_scan_destroy(scan);
}

TEST_CASE("C API: bad paths and dead handles and out-of-range values of the remaining calls give one clear error") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").string().c_str()) == FM_OK);
    // A folder whose parent is a file: nothing can be written there.
    const fs::path file = scan_dir() / "a-file";
    std::ofstream(file) << "x";
    const std::string bad = (file / "out").string();
    CHECK(fm_scan_grid_figures(scan, 4, bad.c_str()) == FM_ERR_IO);
    CHECK_THAT(fm_last_error(), Catch::Contains("a-file"));
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 2;
    fo.folds = 0;
    char *report = nullptr;
    CHECK(fm_fit_folder(&report, c.ctx, scan, &fo, bad.c_str()) == FM_ERR_IO);
    CHECK(report == nullptr);
    CHECK_THAT(fm_last_error(), Catch::Contains("a-file"));
    fm_material *m = nullptr;
    REQUIRE(fm_fit(&m, nullptr, c.ctx, scan, &fo) == FM_OK);
    const std::string exp = slurp(scan_dir() / "scan" / "experiment.json");
    CHECK(fm_simulate(nullptr, c.ctx, m, exp.c_str(), bad.c_str(), nullptr) == FM_ERR_IO);
    CHECK(fs::is_regular_file(file));
    CHECK(fm_material_save(m, bad.c_str()) == FM_ERR_IO);
    CHECK_THAT(fm_last_error(), Catch::Contains("a-file"));
    // Wrong sizes and values: more hits than one call takes (checked before the arrays are
    // read), an unknown backend, diagnosis options out of range.
    float one = 0.5f;
    CHECK(fm_material_evaluate(nullptr, nullptr, c.ctx, m, &one, &one, &one, &one, std::size_t(1) << 40) == FM_ERR_LIMIT);
    CHECK_THAT(fm_last_error(), Catch::Contains("hits in one call"));
    fm_context_options co = FM_CONTEXT_OPTIONS_INIT;
    const int seven = 7;   // stored as a C caller may: C++ may not form the enum value itself
    std::memcpy(&co.backend, &seven, sizeof seven);
    fm_context *ctx = reinterpret_cast<fm_context *>(1);
    CHECK(fm_context_create(&ctx, &co) == FM_ERR_INVALID_ARGUMENT);
    CHECK(ctx == nullptr);
    fm_fit_options wrong = fo;
    std::memcpy(&wrong.encoding, &seven, sizeof seven);
    fm_material *none = nullptr;
    CHECK(fm_fit(&none, nullptr, c.ctx, scan, &wrong) == FM_ERR_INVALID_ARGUMENT);
    CHECK(none == nullptr);
    CHECK_THAT(fm_last_error(), Catch::Contains("options.encoding"));
    fm_diagnose_options dop = FM_DIAGNOSE_OPTIONS_INIT;
    char *findings = nullptr;
    dop.folds = 1;
    CHECK(fm_diagnose(&findings, c.ctx, scan, &dop) == FM_ERR_INVALID_ARGUMENT);
    dop = FM_DIAGNOSE_OPTIONS_INIT;
    dop.min_gain = 1.5;
    CHECK(fm_diagnose(&findings, c.ctx, scan, &dop) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("min_gain"));
    dop = FM_DIAGNOSE_OPTIONS_INIT;
    dop.families = "diffuse,velvet";
    CHECK(fm_diagnose(&findings, c.ctx, scan, &dop) == FM_ERR_BAD_INPUT);
    CHECK_THAT(fm_last_error(), Catch::Contains("velvet"));
    CHECK(findings == nullptr);
    // Dead handles.
    fm_material_destroy(m);
    const char *name = nullptr;
    CHECK(fm_material_name(&name, m) == FM_ERR_INVALID_ARGUMENT);
    CHECK_THAT(fm_last_error(), Catch::Contains("not a live handle"));
    char *text = nullptr;
    CHECK(fm_compare(&text, m, scan, scan) == FM_ERR_INVALID_ARGUMENT);
    fm_scan_destroy(scan);
    CHECK(fm_scan_material(&name, scan) == FM_ERR_INVALID_ARGUMENT);
    CHECK(fm_scan_grids_json(&text, scan, 4) == FM_ERR_INVALID_ARGUMENT);
    CHECK(text == nullptr);
}

TEST_CASE("C API: the effects diagnosis knows, as JSON") {
    char *text = nullptr;
    REQUIRE(fm_diagnose_effects(&text) == FM_OK);
    const auto j = nlohmann::json::parse(text);
    fm_free(text);
    std::vector<std::string> names;
    for (const auto &e : j) {
        names.push_back(e["name"]);
        CHECK(!e["meaning"].get<std::string>().empty());
        CHECK(e["parameters"].is_array());
    }
    for (const char *expected : {"saturation", "specular_lobe", "subcell_feature"})
        CHECK(std::find(names.begin(), names.end(), expected) != names.end());
}

TEST_CASE("C++ wrapper: failures throw fm::Error with the status and the message") {
    fm::Context ctx(FM_BACKEND_CPU);
    CHECK(ctx.backend() == "cpu");
    const std::string missing = (scan_dir() / "no-such-scan").string();
    try {
        fm::Scan::open(ctx, missing);
        FAIL("no error");
    } catch (const fm::Error &e) {
        CHECK((e.status() == FM_ERR_BAD_INPUT || e.status() == FM_ERR_IO));
        CHECK_THAT(e.what(), Catch::Contains("no-such-scan"));
    }
    CHECK_THROWS_AS(fm::Material::load(missing), fm::Error);
    fm::Scan scan = fm::Scan::open(ctx, (scan_dir() / "scan").string());
    try {
        scan.grids_json(0);
        FAIL("no error");
    } catch (const fm::Error &e) {
        CHECK(e.status() == FM_ERR_INVALID_ARGUMENT);
        CHECK_THAT(e.what(), Catch::Contains("fm_scan_grids_json"));
    }
    // Handles move; the moved-to one owns them.
    fm::Scan moved = std::move(scan);
    CHECK(moved.steps() == 20);
    CHECK(moved.material() == "white_paint");
    fm::Grids g = moved.grids(4);
    CHECK(g->n == 4);
    CHECK(g->steps == 20);
}

TEST_CASE("C++ wrapper: progress stops a fit, and an exception thrown in a callback comes out of the call") {
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 2;
    fo.folds = 0;
    int calls = 0;
    fm::Context stop(FM_BACKEND_CPU, -1, {}, [&](const std::string &, double) { return ++calls < 3; });
    fm::Scan scan = fm::Scan::open(stop, (scan_dir() / "scan").string());
    try {
        fm::fit(stop, scan, fo);
        FAIL("no error");
    } catch (const fm::Error &e) {
        CHECK(e.status() == FM_ERR_CANCELLED);
    }
    CHECK(calls == 3);
    fm::Context thrower(FM_BACKEND_CPU, -1, {}, [](const std::string &stage, double) -> bool { throw std::runtime_error("host: " + stage); });
    CHECK_THROWS_WITH(fm::fit(thrower, scan, fo), "host: radiometric scale");
    // Afterwards the context works as before.
    std::string report;
    fm::Context plain(FM_BACKEND_CPU);
    fm::Material m = fm::fit(plain, scan, fo, &report);
    CHECK(nlohmann::json::parse(report)["grid"] == 2);
    CHECK(m.grid() == 2);
    CHECK(m.name() == "white_paint");
    CHECK_THAT(m.mdl(), Catch::Contains("df::measured_factor"));
}

TEST_CASE("C API: the base-choice problem scores bases as the fit's search and refuses bad ones") {
    Ctx c;
    fm_scan *scan = nullptr;
    REQUIRE(fm_scan_open(&scan, c.ctx, (scan_dir() / "scan").c_str()) == FM_OK);
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 4;
    fo.encoding = FM_ENCODING_U8;
    fm_base_problem *p = nullptr;
    REQUIRE(fm_base_problem_create(&p, c.ctx, scan, &fo) == FM_OK);
    size_t steps = 0;
    int n = 0, limit = 0;
    REQUIRE(fm_base_problem_shape(&steps, &n, &limit, p) == FM_OK);
    CHECK(steps == 20);
    CHECK(n == 4);
    // The reference is the scan's grids at that size, NaN where they have no value.
    std::vector<double> ref(steps * 16), grid_power(steps * 16);
    REQUIRE(fm_base_problem_reference(ref.data(), p) == FM_OK);
    fm_grids g{};
    g.steps = steps;
    g.n = 4;
    g.power = grid_power.data();
    REQUIRE(fm_scan_grids(&g, scan, 4, 0) == FM_OK);
    CHECK(g.step_limit == limit);
    for (size_t i = 0; i < ref.size(); ++i) CHECK(((std::isnan(ref[i]) && std::isnan(grid_power[i])) || ref[i] == grid_power[i]));
    // A bright base beats a black one; the same base in a batch of others and alone gets
    // one reward (rays are shared per roughness, and a value is a pure factor).
    const fm_base bases[3] = {{0, 0.9, 0.3}, {0, 0.02, 0.3}, {1, 0.9, 0.6}};
    double rewards[3] = {0, 0, 0}, again = 0;
    std::vector<float> power(3 * steps * 16);
    REQUIRE(fm_base_problem_evaluate(rewards, power.data(), p, bases, 3) == FM_OK);
    CHECK(rewards[0] > rewards[1]);
    CHECK(rewards[1] > 0);
    REQUIRE(fm_base_problem_evaluate(&again, nullptr, p, bases, 1) == FM_OK);
    CHECK(again == Approx(rewards[0]).epsilon(1e-5));
    // The simulated grids come back with the rewards.
    CHECK(std::any_of(power.begin(), power.begin() + long(steps * 16), [](float x) { return std::isfinite(x) && x > 0; }));
    const fm_base bad = {0, 1.5, 0.3};
    CHECK(fm_base_problem_evaluate(rewards, nullptr, p, &bad, 1) == FM_ERR_BAD_INPUT);
    CHECK(std::string(fm_last_error()).find("[0, 1]") != std::string::npos);
    CHECK(fm_base_problem_evaluate(nullptr, nullptr, p, bases, 1) == FM_ERR_INVALID_ARGUMENT);
    CHECK(fm_base_problem_evaluate(rewards, nullptr, nullptr, bases, 1) == FM_ERR_INVALID_ARGUMENT);
    fm_base_problem *none = nullptr;
    fo.grid = 0;
    CHECK(fm_base_problem_create(&none, c.ctx, scan, &fo) == FM_ERR_INVALID_ARGUMENT);
    CHECK(none == nullptr);
    fm_base_problem_destroy(p);
    CHECK(fm_base_problem_shape(&steps, &n, &limit, p) == FM_ERR_INVALID_ARGUMENT);
    fm_scan_destroy(scan);
}

TEST_CASE("C++ wrapper: the base-choice problem gives the C API's rewards and throws on a bad base") {
    fm::Context ctx(FM_BACKEND_CPU);
    fm::Scan scan = fm::Scan::open(ctx, (scan_dir() / "scan").string());
    fm_fit_options fo = FM_FIT_OPTIONS_INIT;
    fo.grid = 2;
    fo.encoding = FM_ENCODING_U8;
    fm::BaseProblem p(ctx, scan, fo);
    CHECK(p.steps() == 20);
    CHECK(p.n() == 2);
    CHECK(p.reference().size() == 20 * 4);
    std::vector<float> power;
    const std::vector<double> r = p.evaluate({{0, 0.9, 0.3}, {1, 0.5, 0.5}}, &power);
    REQUIRE(r.size() == 2);
    CHECK(power.size() == 2 * 20 * 4);
    CHECK(r[0] > 0);
    CHECK_THROWS_AS(p.evaluate({{0, 2.0, 0.3}}), fm::Error);
}
