#include "cli.h"

#include <fitmat/scan/ply.h>

#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

using namespace fitmat;
using namespace fitmat::test;

namespace {
// A valid two-step dataset with points in the ROI, written by hand.
void write_dataset(const std::filesystem::path &dir, Experiment e = small_experiment(2)) {
    std::filesystem::create_directories(dir / "steps");
    for (const auto &s : e.steps) write_ply(dir / s.cloud, std::vector<PlyVertex>{on_sample(s, 0, 0, 1000), on_sample(s, 0.01, 0, 1000)});
    std::ofstream(dir / "experiment.json") << format_experiment(e);
}
nlohmann::json experiment_json(const std::filesystem::path &dir) { return nlohmann::json::parse(slurp(dir / "experiment.json")); }
void save(const std::filesystem::path &dir, const nlohmann::json &j) { std::ofstream(dir / "experiment.json") << j.dump(); }

// One bad input: exit 1, one line on stderr naming `file` and `problem`, no output.
void check_rejected(const TempDir &dir, const std::string &file, const std::string &problem) {
    auto json = dir / "grids.json";
    CliResult r = run_cli("grids '" + (dir / "ds").string() + "' --grid 4 --json '" + json.string() + "'");
    INFO(r.err);
    CHECK(r.code == 1);
    CHECK(lines(r.err) == 1);
    CHECK_THAT(r.err, Catch::Contains(file) && Catch::Contains(problem));
    CHECK(!std::filesystem::exists(json));
    for (const auto &f : std::filesystem::directory_iterator(dir.path())) CHECK(f.path().filename().string().find(".tmp") == std::string::npos);
}
} // namespace

TEST_CASE("fitmat grids writes the JSON layout of the foundation issue") {
    TempDir dir;
    write_dataset(dir / "ds");
    CliResult r = run_cli("grids '" + (dir / "ds").string() + "' --grid 2 --json '" + (dir / "g.json").string() + "' --quiet");
    REQUIRE(r.code == 0);
    auto j = nlohmann::json::parse(slurp(dir / "g.json"));
    CHECK(j["grid"] == 2);
    REQUIRE(j["steps"].size() == 2);
    for (const char *k : {"angle_deg", "time_s", "power", "theta_deg", "hits", "missing_fraction"}) CHECK(j["steps"][0].contains(k));
    CHECK(j["steps"][1]["angle_deg"] == 1.0);
    CHECK(j["steps"][0]["power"].size() == 2);
    CHECK(j["steps"][0]["power"][0].size() == 2);
}

TEST_CASE("usage errors exit 2, --help exits 0") {
    CHECK(run_cli("").code == 2);
    CHECK(run_cli("grids").code == 2);
    CHECK(run_cli("grids x --grid 0").code == 2);
    CHECK(run_cli("grids x --grid 65").code == 2);
    CHECK(run_cli("nonsense").code == 2);
    CHECK(run_cli("diagnose x --folds 1").code == 2);
    CHECK(run_cli("diagnose x --effects glare").code == 1);
    for (const char *c : {"--help", "grids --help", "synth --help", "diagnose --help"}) {
        CliResult r = run_cli(c);
        CHECK(r.code == 0);
        CHECK_THAT(r.out, Catch::Contains("Usage"));
    }
}

TEST_CASE("a repeatable option takes one value an occurrence, so the positional after it stays positional") {
    // CLI11 lets a vector option take every word after it unless told otherwise; then
    // `synth --effect X OUT` lost OUT ("OUT is required") and `diagnose --effects a DATASET`
    // its dataset.
    TempDir dir;
    CliResult r = run_cli("synth --steps 2 --subrays 2 --effect angle_offset=1 --effect beam_divergence=3 '" + (dir / "s").string() + "'");
    INFO(r.err);
    REQUIRE(r.code == 0);
    auto truth = nlohmann::json::parse(slurp(dir / "s.truth.json"));
    CHECK(double(truth["effects"]["angle_offset"]["offset_deg"]) == 1.0);
    CHECK(double(truth["effects"]["beam_divergence"]["divergence_mrad"]) == 3.0);
    // A second word after one --effect is an extra positional, not a second effect.
    CHECK(run_cli("synth --effect angle_offset=1 beam_divergence=3 '" + (dir / "t").string() + "'").code == 2);
    CHECK(!std::filesystem::exists(dir / "t"));
    // diagnose's list options: the dataset after them is the dataset (here, not one).
    r = run_cli("diagnose --effects angle_offset,holder_tilt --families diffuse,ggx '" + (dir / "none").string() + "'");
    CHECK(r.code == 1);
    CHECK_THAT(r.err, Catch::Contains("none") && Catch::Contains("not a dataset"));
}

TEST_CASE("bad input: a missing or unreadable file") {
    TempDir dir;
    write_dataset(dir / "ds");
    std::filesystem::remove(dir / "ds/steps/1.ply");
    check_rejected(dir, "steps/1.ply", "cannot open");
    std::filesystem::remove(dir / "ds/experiment.json");
    check_rejected(dir, "experiment.json", "cannot open");
}

TEST_CASE("bad input: JSON that is not JSON, or a wrong format") {
    TempDir dir;
    write_dataset(dir / "ds");
    std::ofstream(dir / "ds/experiment.json") << "{ not json";
    check_rejected(dir, "experiment.json", "not valid JSON");
    write_dataset(dir / "ds");
    auto j = experiment_json(dir / "ds");
    j["format"] = "other/1";
    save(dir / "ds", j);
    check_rejected(dir, "experiment.json", "unsupported format");
}

TEST_CASE("bad input: a missing required key") {
    TempDir dir;
    write_dataset(dir / "ds");
    auto j = experiment_json(dir / "ds");
    j["sample"]["roi"].erase("center_m");
    save(dir / "ds", j);
    check_rejected(dir, "experiment.json", "sample.roi.center_m");
}

TEST_CASE("bad input: a pose that is not rigid, a cloud path leaving the folder, a zero ROI") {
    TempDir dir;
    write_dataset(dir / "ds");
    auto j = experiment_json(dir / "ds");
    auto bad = j;
    bad["steps"][1]["sample_to_sensor"][1][1] = 2.0;
    save(dir / "ds", bad);
    check_rejected(dir, "experiment.json", "not a rigid transform");
    bad = j;
    bad["steps"][0]["cloud"] = "../../etc/passwd";
    save(dir / "ds", bad);
    check_rejected(dir, "experiment.json", "leaves the dataset folder");
    bad = j;
    bad["sample"]["roi"]["size_m"] = {0.08, 0.0};
    save(dir / "ds", bad);
    check_rejected(dir, "experiment.json", "zero or negative size");
}

TEST_CASE("bad input: broken PLY clouds") {
    TempDir dir;
    write_dataset(dir / "ds");
    auto ply = dir / "ds/steps/0.ply";
    std::filesystem::resize_file(ply, std::filesystem::file_size(ply) - 3);
    check_rejected(dir, "steps/0.ply", "truncated");
    write_dataset(dir / "ds");
    std::ofstream(ply) << "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 0 0\n";
    check_rejected(dir, "steps/0.ply", "'intensity'");
    std::ofstream(ply) << "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\n1 0 0 5\n";
    check_rejected(dir, "steps/0.ply", "truncated");
    std::ofstream(ply) << "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\n1 0 0 5\n1 0 0 5\n";
    check_rejected(dir, "steps/0.ply", "more data than");
    std::ofstream(ply) << "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\nnan 0 0 5\n";
    check_rejected(dir, "steps/0.ply", "NaN");
    std::ofstream(ply) << "ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\nproperty float y\nproperty float z\nproperty float intensity\nend_header\n";
    check_rejected(dir, "steps/0.ply", "cap");
}

TEST_CASE("a step with no points in the ROI warns, and no step with any is an error") {
    TempDir dir;
    Experiment e = small_experiment(2);
    write_dataset(dir / "ds", e);
    write_ply(dir / "ds" / e.steps[1].cloud, std::vector<PlyVertex>{on_sample(e.steps[1], 0.2, 0.2, 1000)});
    CliResult r = run_cli("grids '" + (dir / "ds").string() + "' --grid 2 --quiet");
    CHECK(r.code == 0);
    CHECK_THAT(r.err, Catch::Contains("warning") && Catch::Contains("step 1") && Catch::Contains("no point in the ROI"));
    write_ply(dir / "ds" / e.steps[0].cloud, std::vector<PlyVertex>{on_sample(e.steps[0], 0.2, 0.2, 1000)});
    check_rejected(dir, "experiment.json", "no step has any point in the ROI");
}

TEST_CASE("with no Vulkan driver, auto falls back to the cpu with a notice and vulkan says how to install one") {
    TempDir dir;
    REQUIRE(run_cli("synth '" + (dir / "scan").string() + "' --material black_paint --steps 10").code == 0);
    // An ICD list naming no driver: the loader finds no device, as on a machine without one.
    const std::string no_driver = "VK_ICD_FILENAMES=/nonexistent/icd.json VK_DRIVER_FILES=/nonexistent/icd.json ";
    std::string fit = " fit '" + (dir / "scan").string() + "' --grid 4 --folds 0 --no-correct --out '";
    CliResult gpu = run_cli_env(no_driver, fit + (dir / "a").string() + "' --backend vulkan");
    CHECK(gpu.code == 1);
    CHECK_THAT(gpu.err, Catch::Contains("install a Vulkan driver"));
    CHECK(!std::filesystem::exists(dir / "a"));
    CliResult fallback = run_cli_env(no_driver, fit + (dir / "b").string() + "' --backend auto");
    CHECK(fallback.code == 0);
    CHECK_THAT(fallback.err, Catch::Contains("backend cpu") && Catch::Contains("no Vulkan device"));
}

TEST_CASE("out of device memory and a lost device end in one error, writing nothing") {
    TempDir dir;
    REQUIRE(run_cli("synth '" + (dir / "scan").string() + "' --material black_paint --steps 10").code == 0);
    std::string fit = " fit '" + (dir / "scan").string() + "' --grid 4 --folds 0 --no-correct --backend vulkan --out '";
    // FITMAT_VULKAN_FAULT makes the named Vulkan call fail as a real GPU's would.
    CliResult oom = run_cli_env("FITMAT_VULKAN_FAULT=allocating ", fit + (dir / "a").string() + "'");
    CHECK(oom.code == 1);
    CHECK_THAT(oom.err, Catch::Contains("out of device memory"));
    CHECK_THAT(oom.err, Catch::StartsWith("fitmat: error: Vulkan: allocating"));
    CHECK(lines(oom.err) == 1);
    CliResult lost = run_cli_env("FITMAT_VULKAN_FAULT=dispatch ", fit + (dir / "b").string() + "'");
    CHECK(lost.code == 1);
    CHECK_THAT(lost.err, Catch::Contains("fitmat: error: Vulkan: running a dispatch failed (device lost"));
    CHECK(!std::filesystem::exists(dir / "a"));
    CHECK(!std::filesystem::exists(dir / "b"));
    for (const auto &e : std::filesystem::directory_iterator(dir.path())) CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
}

TEST_CASE("diagnose of a folder that is not a dataset fails naming it, writing nothing") {
    fitmat::test::TempDir dir;
    CliResult r = run_cli("diagnose '" + (dir / "none").string() + "' --json '" + (dir / "d.json").string() + "'");
    CHECK(r.code == 1);
    CHECK_THAT(r.err, Catch::Contains((dir / "none").string()));
    CHECK(!std::filesystem::exists(dir / "d.json"));
}
