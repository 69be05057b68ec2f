// `fitmat batch`: naming, the input hash, resuming, failures that do not stop
// the batch, interruption that writes nothing, and the index's numbers.
#include "cli.h"

#include <fitmat/batch/batch.h>
#include <fitmat/core/error.h>
#include <fitmat/engine/engine.h>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>

#include <csignal>
#include <fstream>
#include <regex>
#include <thread>
#include <unistd.h>

using namespace fitmat;
using namespace fitmat::test;
namespace fs = std::filesystem;

namespace {

// A small scan: 30 steps and 4 sub-rays keep a fit at grid 4 to a second or two.
void small_scan(const fs::path &dir, const std::string &material, int seed) {
    auto r = run_cli("synth '" + dir.string() + "' --material " + material + " --steps 30 --subrays 4 --seed " + std::to_string(seed));
    REQUIRE(r.code == 0);
}

batch::Options quick_options() {
    batch::Options o;
    o.fit.grid = 4;
    o.fit.folds = 2;
    o.fit.values = o.fit.roughnesses = 16;
    o.fit.compare_encodings = false;
    o.diagnose = false;
    return o;
}

bool has_temporaries(const fs::path &dir) {
    for (const auto &e : fs::directory_iterator(dir))
        if (e.path().filename().string().find(".tmp-") != std::string::npos) return true;
    return false;
}

nlohmann::json read_json(const fs::path &p) { return nlohmann::json::parse(slurp(p)); }

} // namespace

TEST_CASE("batch names outputs by folder, uniquely and safely", "[batch]") {
    auto items = batch::plan({"a/kapton", "b/kapton/", "c/Kapton", "d/white paint", "e/../x"});
    REQUIRE(items.size() == 5);
    CHECK(items[0].name == "kapton");
    CHECK(items[1].name == "kapton_2");
    CHECK(items[2].name == "Kapton_3");   // as a case-insensitive volume would see it
    CHECK(items[3].name == "white_paint");
    CHECK(items[4].name == "x");
    CHECK_THROWS_AS(batch::plan({}), Error);
}

TEST_CASE("the input hash follows the dataset's files and the options", "[batch]") {
    TempDir t;
    small_scan(t / "s", "kapton", 3);
    auto o = quick_options();
    const std::string h = batch::input_hash(t / "s", batch::options_json(o));
    CHECK(h.size() == 64);
    CHECK(batch::input_hash(t / "s", batch::options_json(o)) == h);
    o.fit.grid = 8;
    CHECK(batch::input_hash(t / "s", batch::options_json(o)) != h);
    {
        std::ofstream f(t / "s" / "steps" / "extra.txt");
        f << "x";
    }
    CHECK(batch::input_hash(t / "s", batch::options_json(quick_options())) != h);
    CHECK_THROWS_WITH(batch::input_hash(t / "nope", batch::options_json(o)), Catch::Contains("nope"));
}

TEST_CASE("batch fits, skips what is unchanged, reports failures and writes nothing when interrupted", "[batch]") {
    TempDir t;
    small_scan(t / "kapton", "kapton", 4);
    fs::create_directories(t / "broken");
    {
        std::ofstream f(t / "broken" / "experiment.json");
        f << "{ not json";
    }
    auto engine = make_engine(Backend::cpu);
    const auto o = quick_options();
    const fs::path out = t / "lib";
    auto items = batch::plan({t / "kapton", t / "broken"});

    std::vector<batch::Outcome> first = {batch::fit_one(items[0], out, o, *engine), batch::fit_one(items[1], out, o, *engine)};
    CHECK(first[0].status == batch::Status::fitted);
    CHECK(first[1].status == batch::Status::failed);
    CHECK_THAT(first[1].error, Catch::Contains("experiment.json"));
    CHECK(fs::exists(out / "kapton" / "batch.json"));
    CHECK(fs::exists(out / "kapton" / "thumbnail.png"));
    CHECK(fs::exists(out / "kapton" / "report.html"));
    CHECK_FALSE(fs::exists(out / "broken"));

    // Unchanged: skipped, and the folder is untouched.
    auto stamp = fs::last_write_time(out / "kapton" / "fit.json");
    CHECK(batch::fit_one(items[0], out, o, *engine).status == batch::Status::skipped);
    CHECK(fs::last_write_time(out / "kapton" / "fit.json") == stamp);

    // Other options: fitted again. Interrupted on its way: nothing new, the old one kept.
    auto other = o;
    other.fit.encoding = Encoding::u8;
    std::atomic<bool> stop{false};
    int calls = 0;
    auto r = batch::fit_one(items[0], out, other, *engine, [&](const std::string &, double) {
        if (++calls == 3) stop = true;
    }, &stop);
    CHECK(r.status == batch::Status::interrupted);
    CHECK(read_json(out / "kapton" / "fit.json")["encoding"] == "float");
    CHECK_FALSE(has_temporaries(out));
    CHECK(batch::fit_one(items[0], out, other, *engine).status == batch::Status::fitted);
    CHECK(read_json(out / "kapton" / "fit.json")["encoding"] == "u8");

    // The index's numbers are fit.json's.
    batch::write_index(out, {batch::fit_one(items[0], out, other, *engine), first[1]});
    const nlohmann::json fit = read_json(out / "kapton" / "fit.json");
    const std::string csv = slurp(out / "summary.csv");
    std::istringstream lines(csv);
    std::string header, kapton, broken;
    std::getline(lines, header);
    std::getline(lines, kapton);
    std::getline(lines, broken);
    CHECK(header.rfind("name,status,material,family,value,roughness", 0) == 0);
    CHECK(kapton.rfind("kapton,skipped,", 0) == 0);
    char mre[32];
    std::snprintf(mre, sizeof mre, "%.6g", double(fit["metrics"]["in_sample"]["mre"]));
    CHECK_THAT(kapton, Catch::Contains(std::string(",") + mre + ","));
    CHECK_THAT(kapton, Catch::Contains(",not run,"));   // no diagnosis was asked for
    CHECK(broken.rfind("broken,failed,", 0) == 0);
    CHECK_THAT(broken, Catch::Contains("experiment.json"));
    const std::string index = slurp(out / "index.html");
    CHECK_THAT(index, Catch::Contains("kapton/report.html"));
    CHECK_THAT(index, Catch::Contains("kapton/thumbnail.png"));
    CHECK_THAT(index, Catch::Contains("class=\"failed\""));
}

TEST_CASE("batch outcomes round-trip through JSON and bad ones are refused", "[batch]") {
    batch::Outcome o{{"kapton", "scans/kapton"}, batch::Status::failed, "scans/kapton/experiment.json: not valid JSON", 1.5};
    auto back = batch::outcome_from_json(batch::outcome_json(o));
    CHECK(back.item.name == "kapton");
    CHECK(back.status == batch::Status::failed);
    CHECK(back.error == o.error);
    CHECK_THROWS_WITH(batch::outcome_from_json({{"name", "../x"}, {"dataset", "d"}, {"status", "fitted"}}), Catch::Contains("safe"));
    CHECK_THROWS_WITH(batch::outcome_from_json({{"name", "x"}, {"dataset", "d"}, {"status", "done"}}), Catch::Contains("status"));
    CHECK_THROWS_WITH(batch::outcome_from_json({{"name", "x"}}), Catch::Contains("dataset"));
}

TEST_CASE("fitmat batch goes on past a bad dataset, exits 1, and resumes after SIGTERM", "[batch][cli]") {
    TempDir t;
    small_scan(t / "a", "kapton", 5);
    small_scan(t / "b", "white_paint", 6);
    fs::create_directories(t / "empty");
    const std::string quick = " --grid 4 --folds 0 --no-diagnose --progress lines --backend cpu";
    const std::string args = "batch '" + (t / "a").string() + "' '" + (t / "empty").string() + "' '" + (t / "b").string() +
                             "' --out '" + (t / "out").string() + "'" + quick;

    // Interrupted while the first fit runs: no material appears, the exit says why.
    const std::string cmd = std::string("exec '") + FITMAT_CLI + "' " + args + " > '" + (t / "log").string() + "' 2>&1";
    pid_t pid = fork();
    REQUIRE(pid >= 0);
    if (pid == 0) {
        execl("/bin/sh", "sh", "-c", cmd.c_str(), (char *)nullptr);
        _exit(127);
    }
    for (int i = 0; i < 300 && slurp(t / "log").find("started") == std::string::npos; ++i)
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
    kill(pid, SIGTERM);
    int status = 0;
    waitpid(pid, &status, 0);
    INFO(slurp(t / "log"));
    REQUIRE(WIFEXITED(status));
    CHECK(WEXITSTATUS(status) == 128 + SIGTERM);
    CHECK_FALSE(fs::exists(t / "out" / "a" / "batch.json"));
    CHECK_FALSE(fs::exists(t / "out" / "b"));
    if (fs::exists(t / "out")) CHECK_FALSE(has_temporaries(t / "out"));

    // Run again: everything that can be fitted is, the bad one is named, exit 1.
    auto r = run_cli(args);
    INFO(r.err);
    CHECK(r.code == 1);
    CHECK_THAT(r.err, Catch::Contains("empty"));
    CHECK_THAT(r.out, Catch::Contains("3 datasets: 2 fitted, 0 unchanged, 1 failed"));
    CHECK(fs::exists(t / "out" / "a" / "batch.json"));
    CHECK(fs::exists(t / "out" / "b" / "batch.json"));

    // And again: nothing to do.
    r = run_cli(args);
    CHECK(r.code == 1);
    CHECK_THAT(r.out, Catch::Contains("0 fitted, 2 unchanged, 1 failed"));
    CHECK(std::regex_search(slurp(t / "out" / "summary.csv"), std::regex("\nempty,failed,[^\n]*experiment.json")));
}
