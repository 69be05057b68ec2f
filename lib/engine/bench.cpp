#include <fitmat/engine/bench.h>

#include <functional>
#include <fitmat/engine/engine.h>
#include <fitmat/fit/grid_search.h>
#include <fitmat/scan/turntable.h>

#include <omp.h>

#include <algorithm>
#include <chrono>
#include <fstream>
#include <thread>

namespace fitmat {

FactorTable bench_factors(int cells) {
    FactorTable t;
    t.cells = cells;
    t.rows = 360;
    t.values.resize(std::size_t(cells) * t.rows);
    for (std::size_t i = 0; i < t.values.size(); ++i) t.values[i] = 0.9f + 0.2f * float((i * 2654435761u) % 1000) / 1000;
    return t;
}

namespace {

using clock_type = std::chrono::steady_clock;
double since(clock_type::time_point t0) { return std::chrono::duration<double>(clock_type::now() - t0).count(); }

std::string machine() {
    std::ifstream f("/proc/cpuinfo");
    std::string line, model = "unknown CPU";
    while (std::getline(f, line))
        if (line.rfind("model name", 0) == 0) {
            model = line.substr(line.find(':') + 2);
            break;
        }
    return model + ", " + std::to_string(std::thread::hardware_concurrency()) + " hardware threads";
}

// The grid search's mix: half diffuse (Fujii), half simple glossy, spread over values
// and roughnesses.
std::vector<ParamSet> batch_of(int n, const Experiment &e) {
    std::vector<ParamSet> b;
    for (int i = 0; i < n; ++i)
        b.push_back(base_params(i % 2 ? kernel::FM_SIMPLE_GLOSSY : kernel::FM_DIFFUSE_FUJII, 0.2f + 0.6f * float(i % 97) / 97,
                                0.1f + 0.8f * float(i % 89) / 89, e, 1300));
    return b;
}

// Seconds per call of `call`: repeated until 0.3 s have passed (at least once), after
// one call that is not timed. A backend's first call with a new mix of variants does work
// no later one repeats: Vulkan makes each (family, lobe, factors, ...) pipeline on its
// first use (lavapipe compiles it, tenths of a second) and grows its buffers to the batch.
// That cost is the first-call overhead, reported on its own; a fit pays it once.
double seconds_per_call(const std::function<void()> &call) {
    call();
    int reps = 0;
    auto t0 = clock_type::now();
    do {
        call();
        ++reps;
    } while (since(t0) < 0.3);
    return since(t0) / reps;
}

// Times simulate_into() for a batch. The grids' storage is allocated before the clock
// starts and reused, as a fitting loop reuses it: the figures are the forward model's, not
// the page faults of fresh memory.
double time_batch(Engine &engine, const Layout &L, const std::vector<ParamSet> &batch, const FactorTable *factors = nullptr) {
    SimGrids out;
    const size_t n = batch.size() * size_t(L.steps) * L.cells();
    out.power.resize(n);
    out.hits.resize(n);
    out.missing.resize(n);
    return seconds_per_call([&] { engine.simulate_into(L, batch, factors, out); });
}

// Times beam_power() for a batch: every beam's expected return, read back, without the
// grid accumulation (which is what simulate_into adds).
double time_beams(Engine &engine, const Layout &L, const std::vector<ParamSet> &batch) {
    return seconds_per_call([&] { engine.beam_power(L, batch, nullptr); });
}

nlohmann::json bench_backend(Engine &engine, const Layout &L, const Experiment &e, const BenchOptions &o, double budget_s,
                             const std::function<void(const std::string &)> &log) {
    const double rays = double(L.beams()) * L.subrays;
    nlohmann::json j = {{"device", engine.device()}};
    auto one = batch_of(1, e);
    auto t0 = clock_type::now();
    engine.simulate(L, one, nullptr);  // traces and uploads the layout
    j["first_call_s"] = since(t0);
    j["per_call_s_at_p1"] = time_batch(engine, L, one);
    nlohmann::json batches = nlohmann::json::object();
    double best = 0, last_rate = 0;
    for (int P : o.batches) {
        if (last_rate > 0 && rays * P / last_rate > budget_s) {
            if (log) log("  " + engine.name() + " P=" + std::to_string(P) + ": skipped (over the time budget)");
            continue;
        }
        const std::vector<ParamSet> batch = batch_of(P, e);
        double t = time_batch(engine, L, batch);
        double rate = rays * P / t;
        last_rate = rate;
        best = std::max(best, rate);
        batches[std::to_string(P)] = {{"seconds", t}, {"rays_per_s", rate}};
        std::string also;
        // Up to P = 1024 (8192 beams' returns alone are 760 MB read back): how much of
        // the time the grids take.
        if (P <= 1024) {
            double tb = time_beams(engine, L, batch);
            batches[std::to_string(P)]["beams_only_rays_per_s"] = rays * P / tb;
            also = " (" + std::to_string(rays * P / tb / 1e6) + " M rays/s without the grids)";
        }
        if (log) log("  " + engine.name() + " P=" + std::to_string(P) + ": " + std::to_string(rate / 1e6) + " M rays/s" + also);
    }
    j["batches"] = batches;
    j["best_rays_per_s"] = best;
    // The same batches with a fitted material's factor table (`with_factors`).
    const FactorTable table = bench_factors(L.cells());
    nlohmann::json with = nlohmann::json::object();
    for (int P : o.factor_batches) {
        // The budget from the last rate with the table once there is one: the lookup
        // slows the scalar build by about 40 %.
        if (last_rate > 0 && rays * P / last_rate > budget_s) {
            if (log) log("  " + engine.name() + " P=" + std::to_string(P) + " with a factor table: skipped (over the time budget)");
            continue;
        }
        double t = time_batch(engine, L, batch_of(P, e), &table);
        last_rate = rays * P / t;
        with[std::to_string(P)] = {{"seconds", t}, {"rays_per_s", rays * P / t}};
        if (log) log("  " + engine.name() + " P=" + std::to_string(P) + " with a factor table: " + std::to_string(rays * P / t / 1e6) + " M rays/s");
    }
    j["with_factors"] = with;
    return j;
}

} // namespace

nlohmann::json run_bench(const BenchOptions &o, const std::function<void(const std::string &)> &log) {
    Experiment e = turntable_experiment(90);
    Layout L = make_layout(e, make_grid_spec(e.roi, 16));
    nlohmann::json out = {{"machine", machine()},
                          {"experiment", {{"steps", L.steps}, {"grid", 16}, {"beams", L.beams()}, {"subrays", L.subrays},
                                          {"rays_per_parameter_set", double(L.beams()) * L.subrays}}},
                          {"note", "one ray evaluation = one sub-ray, grid accumulation included; ratio_to_scalar divides by "
                                   "the scalar baseline's rate at the same batch size, or at its largest measured one"}};
    nlohmann::json backends = nlohmann::json::object();
    if (log) log("scalar baseline (1 thread, no SIMD)");
    auto scalar = make_scalar_engine();
    backends["scalar"] = bench_backend(*scalar, L, e, o, o.scalar_budget_s, log);
    std::vector<std::unique_ptr<Engine>> engines;
    engines.push_back(make_cpu_engine());
    if (o.vulkan) {
        try {
            engines.push_back(make_vulkan_engine(-1));
        } catch (const std::exception &ex) {
            backends["vulkan"] = {{"error", ex.what()}};
        }
    }
    Engine *fastest = nullptr;
    double fastest_rate = 0;
    for (auto &eng : engines) {
        if (log) log(eng->name() + " on " + eng->device());
        nlohmann::json j = bench_backend(*eng, L, e, o, 1e9, log);
        double best = j["best_rays_per_s"];
        if (best > fastest_rate) { fastest_rate = best; fastest = eng.get(); }
        backends[eng->name()] = j;
    }
    // Ratios to the scalar baseline, measured in this run: each table against the scalar's
    // same table (with factors against with factors).
    for (const char *table : {"batches", "with_factors"}) {
        const nlohmann::json sb = backends["scalar"][table];
        for (auto &[name, j] : backends.items()) {
            if (!j.contains(table)) continue;
            double best_ratio = 0;
            for (auto &[p, b] : j[table].items()) {
                double base = 0;
                if (sb.contains(p)) base = sb[p]["rays_per_s"];
                else for (auto &[q, sbq] : sb.items()) base = sbq["rays_per_s"];  // the largest measured batch
                b["ratio_to_scalar"] = base > 0 ? double(b["rays_per_s"]) / base : 0.0;
                best_ratio = std::max(best_ratio, double(b["ratio_to_scalar"]));
            }
            if (std::string(table) == "batches") j["best_ratio_to_scalar"] = best_ratio;
        }
    }
    out["backends"] = backends;
    if (o.grid_search && fastest) {
        // A full 2 x 64 x 64 search against a reference simulated with known parameters.
        GridSet reference = simulated_reference(fastest->simulate(L, batch_of(1, e), nullptr), 0, L);
        GridSearchSpec spec;
        spec.families = {kernel::FM_DIFFUSE_FUJII, kernel::FM_SIMPLE_GLOSSY};
        if (log) log("grid search 2 x 64 x 64 on " + fastest->name());
        GridSearchResult r = grid_search(*fastest, L, reference, base_params(0, 0, 0, e), spec);
        out["grid_search_s"] = r.seconds;
        out["grid_search_backend"] = fastest->name();
        out["grid_search_evaluations"] = r.evaluations;
    }
    return out;
}

} // namespace fitmat
