// Fault injection: a device error raised inside the diagnosis's searches (NLopt's
// objectives, the free shape's rounds, the knife edge, the folds) reaches the caller with
// its kind, from the library and through the CLI, and nothing is written.
#include "cli.h"
#include "helpers.h"

#include <fitmat/core/error.h>
#include <fitmat/core/parallel.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/fit/fit_scan.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/scan/dataset.h>
#include <fitmat/synth/synth.h>

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <omp.h>

#include <atomic>
#include <filesystem>
#include <memory>
#include <thread>

using namespace fitmat;
using fitmat::test::CliResult;
using fitmat::test::run_cli;
using fitmat::test::run_cli_env;

namespace {

// The CPU engine, whose call number `fail_at` (counting every simulate, beams and
// beam_power call from 1) throws a device error; fail_at 0 never fails and only counts.
// Only that one call fails, so that a search which swallowed the error would go on and
// return, and the test would see it. `concurrent`: whether it lets the diagnosis call it
// from several threads at once, as the cpu engine does.
class FaultyEngine : public Engine {
public:
    explicit FaultyEngine(long fail_at, bool concurrent = false) : inner_(make_cpu_engine()), fail_at_(fail_at), concurrent_(concurrent) {}
    bool concurrent() const override { return concurrent_; }
    std::string name() const override { return inner_->name(); }
    std::string device() const override { return inner_->device(); }
    SimGrids simulate(const Layout &l, std::span<const ParamSet> p, const FactorTable *f) override {
        tick();
        return inner_->simulate(l, p, f);
    }
    void simulate_into(const Layout &l, std::span<const ParamSet> p, const FactorTable *f, SimGrids &out) override {
        tick();
        inner_->simulate_into(l, p, f, out);
    }
    BeamReturns beams(const Layout &l, const ParamSet &p, const FactorTable *f) override {
        tick();
        return inner_->beams(l, p, f);
    }
    std::vector<float> beam_power(const Layout &l, std::span<const ParamSet> p, const FactorTable *f) override {
        tick();
        return inner_->beam_power(l, p, f);
    }
    long calls() const { return calls_; }

private:
    void tick() {
        const long n = ++calls_;
        if (n == fail_at_)
            throw Error(ErrorKind::device, "injected: device lost at engine call " + std::to_string(n));
    }
    std::unique_ptr<Engine> inner_;
    long fail_at_;
    bool concurrent_;
    std::atomic<long> calls_{0};
};

Dataset offset_scan() {
    synth::Options o;
    o.material = "white_paint";
    o.seed = 11;
    o.steps = 40;
    synth::add_effect(o, "angle_offset=1.5");
    synth::Scan scan = synth::synthesize(o);
    return make_dataset(scan.experiment, scan.clouds, "synth-white_paint");
}

int errors(const std::string &err) {
    int n = 0;
    for (std::size_t p = err.find("fitmat: error:"); p != std::string::npos; p = err.find("fitmat: error:", p + 1)) ++n;
    return n;
}

diagnose::Options grid8() {
    diagnose::Options o;
    o.grid = 8;
    return o;
}

// Diagnoses d on an engine whose call `at` fails, and checks that the device error ends it
// with its kind; the engine's calls made.
long diagnosis_fails_at(const Dataset &d, long at, bool concurrent) {
    FaultyEngine faulty(at, concurrent);
    try {
        diagnose::diagnose(d, grid8(), faulty);
        FAIL_CHECK("the diagnosis returned although engine call " << at << " failed");
    } catch (const Error &e) {
        CHECK(e.kind() == ErrorKind::device);
        CHECK_THAT(std::string(e.what()), Catch::Contains("injected: device lost"));
    }
    return faulty.calls();
}

} // namespace

TEST_CASE("run_jobs rethrows a job's exception on the caller's thread once its helpers stop", "[faults]") {
    std::atomic<int> ran{0};
    auto job = [&](int j) {
        ++ran;
        if (j == 5) throw Error(ErrorKind::device, "job 5 failed");
    };
    try {
        run_jobs(64, 4, job);
        FAIL("no exception reached the caller");
    } catch (const Error &e) {
        CHECK(e.kind() == ErrorKind::device);
        CHECK_THAT(std::string(e.what()), Catch::Contains("job 5"));
    }
    CHECK(ran >= 6);
    ran = 0;
    run_jobs(64, 4, [&](int) { ++ran; });
    CHECK(ran == 64);
}

TEST_CASE("a device error at any point of a diagnosis reaches the caller with its kind", "[faults][slow]") {
    const Dataset d = offset_scan();
    FaultyEngine counting(0);
    const diagnose::Diagnosis clean = diagnose::diagnose(d, grid8(), counting);
    const long total = counting.calls();
    // The scan holds an offset, so the run goes through the shape search, the geometric
    // search and the folds; the fault is placed at its first call, at its last, and at three
    // between (an eighth and three quarters in fall inside Nelder-Mead's objective on this
    // scan: with the error dropped there, the diagnosis returned).
    REQUIRE(total > 20);
    REQUIRE(!clean.findings.empty());
    for (long at : {1L, total / 8, total / 2, 3 * total / 4, total}) {
        CAPTURE(at, total);
        CHECK(diagnosis_fails_at(d, at, false) >= at);
    }
}

// The diagnosis as JSON without its timings.
nlohmann::json without_seconds(nlohmann::json j) {
    if (j.is_object()) {
        j.erase("seconds");
        j.erase("timing");
        for (auto &[k, v] : j.items()) v = without_seconds(v);
    } else if (j.is_array()) {
        for (auto &v : j) v = without_seconds(v);
    }
    return j;
}

TEST_CASE("a diagnosis is the same whether its searches run on several threads or in turn", "[faults][slow]") {
    // Two threads at least, where ctest sets OMP_NUM_THREADS=1 (each test is its own process):
    // the free shape's values, the folds, the bases and the starts then run side by side.
    omp_set_num_threads(std::max(2, omp_get_max_threads()));
    const Dataset d = offset_scan();
    FaultyEngine serial(0, false), parallel(0, true);
    const diagnose::Diagnosis a = diagnose::diagnose(d, grid8(), serial);
    const diagnose::Diagnosis b = diagnose::diagnose(d, grid8(), parallel);
    REQUIRE(!a.findings.empty());
    CHECK(a.findings.front().effect == "angle_offset");
    // Every number bitwise: each job writes its own results, taken in order after.
    CHECK(without_seconds(report::diagnosis_json(a)).dump() == without_seconds(report::diagnosis_json(b)).dump());
    CHECK(serial.calls() == parallel.calls());
}

TEST_CASE("a device error inside the searches run on several threads reaches the caller with its kind", "[faults][slow]") {
    omp_set_num_threads(std::max(2, omp_get_max_threads()));
    const Dataset d = offset_scan();
    FaultyEngine counting(0, true);
    diagnose::diagnose(d, grid8(), counting);
    const long total = counting.calls();
    REQUIRE(total > 20);
    for (long at : {total / 8, total / 2, 3 * total / 4}) {
        CAPTURE(at, total);
        diagnosis_fails_at(d, at, true);
    }
}

TEST_CASE("a device error inside the correcting fit's diagnosis ends fit_scan with its kind", "[faults][slow]") {
    const Dataset d = offset_scan();
    FitOptions o;
    o.grid = 8;
    o.folds = 0;
    FaultyEngine counting(0);
    fit_scan(d, o, true, true, counting);
    const long total = counting.calls();
    REQUIRE(total > 20);
    for (long at : {total / 2}) {
        CAPTURE(at, total);
        FaultyEngine faulty(at);
        CHECK_THROWS_MATCHES(fit_scan(d, o, true, true, faulty), Error,
                             Catch::Predicate<Error>([](const Error &e) { return e.kind() == ErrorKind::device; }, "a device error"));
    }
}

TEST_CASE("a lost device inside the diagnosis ends diagnose and a correcting fit in one error, writing nothing", "[faults][slow]") {
    fitmat::test::TempDir dir;
    REQUIRE(run_cli("synth '" + (dir / "scan").string() + "' --material white_paint --steps 40 --effect angle_offset=1.5").code == 0);
    // A few hundred dispatches in: past the first simulations, inside the searches.
    const std::string fault = "FITMAT_VULKAN_FAULT=dispatch@300 ";
    CliResult diag = run_cli_env(fault, "diagnose '" + (dir / "scan").string() + "' --grid 8 --backend vulkan --json '" +
                                            (dir / "d.json").string() + "' --report '" + (dir / "d.html").string() + "'");
    CHECK(diag.code == 1);
    // The progress lines of the stages it ran, then the one error, last.
    CHECK_THAT(diag.err, Catch::EndsWith("\nfitmat: error: Vulkan: running a dispatch failed (device lost, -4)\n"));
    CHECK(errors(diag.err) == 1);
    CliResult fit = run_cli_env(fault, "fit '" + (dir / "scan").string() + "' --grid 8 --folds 0 --backend vulkan --out '" +
                                           (dir / "m").string() + "'");
    CHECK(fit.code == 1);
    CHECK_THAT(fit.err, Catch::EndsWith("\nfitmat: error: Vulkan: running a dispatch failed (device lost, -4)\n"));
    CHECK(errors(fit.err) == 1);
    CHECK(!std::filesystem::exists(dir / "d.json"));
    CHECK(!std::filesystem::exists(dir / "d.html"));
    CHECK(!std::filesystem::exists(dir / "m"));
    for (const auto &e : std::filesystem::directory_iterator(dir.path()))
        CHECK(e.path().filename().string().find(".tmp-") == std::string::npos);
}
