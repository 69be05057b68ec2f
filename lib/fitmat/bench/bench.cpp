#include <fitmat/bench/bench.h>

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
// one call that is not timed where `warm` is asked. A backend's first call with a new mix
// of variants does work no later one repeats: Vulkan makes each (family, lobe, factors,
// ...) pipeline on its first use (lavapipe compiles it, tenths of a second) and grows its
// buffers to the batch. That cost is the first-call overhead, reported on its own; a fit
// pays it once.
double seconds_per_call(const std::function<void()> &call, bool warm = true) {
    if (warm) call();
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
double time_batch(Engine &engine, const Layout &L, const std::vector<ParamSet> &batch, const FactorTable *factors = nullptr,
                  bool warm = true) {
    SimGrids out;
    const size_t n = batch.size() * size_t(L.steps) * L.cells();
    out.power.resize(n);
    out.hits.resize(n);
    out.missing.resize(n);
    return seconds_per_call([&] { engine.simulate_into(L, batch, factors, out); }, warm);
}

// Times beam_power() for a batch: every beam's expected return, read back, without the
// grid accumulation (which is what simulate_into adds).
double time_beams(Engine &engine, const Layout &L, const std::vector<ParamSet> &batch, bool warm) {
    return seconds_per_call([&] { engine.beam_power(L, batch, nullptr); }, warm);
}

// One backend under test: its engine, its time budget per batch, its JSON so far.
struct Bench {
    Engine *engine;
    double budget_s;
    nlohmann::json j;
    double last_rate = 0;  // of its last timed batch, to foresee the next one's time
};

// One row of the tables (a batch size, with or without the factor table) on every
// backend: the backends take turns, `rounds` times, and each keeps its fastest round. A
// shared machine's load changes by tens of percent within a minute; so measured, each
// ratio compares rates taken seconds apart, and load only ever slows a round.
void bench_row(std::vector<Bench> &benches, const Layout &L, const Experiment &e, int P, const FactorTable *table, int rounds,
               const std::function<void(const std::string &)> &log) {
    const double rays = double(L.beams()) * L.subrays;
    const std::vector<ParamSet> batch = batch_of(P, e);
    const std::string what = "P=" + std::to_string(P) + (table ? " with a factor table" : "");
    // Up to P = 1024 (8192 beams' returns alone are 760 MB read back): how much of the
    // time the grids take.
    const bool beams_only = !table && P <= 1024;
    std::vector<char> run(benches.size(), 0);
    std::vector<double> best(benches.size(), 1e300), best_beams(benches.size(), 1e300);
    for (std::size_t i = 0; i < benches.size(); ++i) {
        run[i] = !(benches[i].last_rate > 0 && rays * P / benches[i].last_rate > benches[i].budget_s);
        if (!run[i] && log) log("  " + benches[i].engine->name() + " " + what + ": skipped (over the time budget)");
    }
    for (int r = 0; r < rounds; ++r)
        for (std::size_t i = 0; i < benches.size(); ++i) {
            if (!run[i]) continue;
            best[i] = std::min(best[i], time_batch(*benches[i].engine, L, batch, table, r == 0));
            if (beams_only) best_beams[i] = std::min(best_beams[i], time_beams(*benches[i].engine, L, batch, r == 0));
        }
    for (std::size_t i = 0; i < benches.size(); ++i) {
        if (!run[i]) continue;
        Bench &b = benches[i];
        const double rate = rays * P / best[i];
        b.last_rate = rate;
        nlohmann::json row = {{"seconds", best[i]}, {"rays_per_s", rate}};
        std::string also;
        if (beams_only) {
            row["beams_only_rays_per_s"] = rays * P / best_beams[i];
            also = " (" + std::to_string(rays * P / best_beams[i] / 1e6) + " M rays/s without the grids)";
        }
        b.j[table ? "with_factors" : "batches"][std::to_string(P)] = row;
        if (log) log("  " + b.engine->name() + " " + what + ": " + std::to_string(rate / 1e6) + " M rays/s" + also);
    }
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
    auto scalar = make_scalar_engine();
    std::vector<std::unique_ptr<Engine>> engines;
    engines.push_back(make_cpu_engine());
    if (o.vulkan) {
        try {
            engines.push_back(make_vulkan_engine(-1));
        } catch (const std::exception &ex) {
            backends["vulkan"] = {{"error", ex.what()}};
        }
    }
    std::vector<Bench> benches{{scalar.get(), o.scalar_budget_s, {}}};
    for (auto &eng : engines) benches.push_back({eng.get(), 1e9, {}});
    const auto one = batch_of(1, e);
    for (Bench &b : benches) {
        if (log) log(b.engine->name() + " on " + b.engine->device() + (b.engine == scalar.get() ? " (the scalar baseline)" : ""));
        b.j = {{"device", b.engine->device()}, {"batches", nlohmann::json::object()}, {"with_factors", nlohmann::json::object()}};
        auto t0 = clock_type::now();
        b.engine->simulate(L, one, nullptr);  // traces and uploads the layout
        b.j["first_call_s"] = since(t0);
        b.j["per_call_s_at_p1"] = time_batch(*b.engine, L, one);
    }
    for (int P : o.batches) bench_row(benches, L, e, P, nullptr, o.rounds, log);
    // The same batches with a fitted material's factor table (`with_factors`). The budget
    // goes on from the last rate, with the table once there is one.
    const FactorTable factors = bench_factors(L.cells());
    for (int P : o.factor_batches) bench_row(benches, L, e, P, &factors, o.rounds, log);
    Engine *fastest = nullptr;
    double fastest_rate = 0;
    for (Bench &b : benches) {
        double best = 0;
        for (auto &[p, r] : b.j["batches"].items()) best = std::max(best, double(r["rays_per_s"]));
        b.j["best_rays_per_s"] = best;
        b.j["rounds"] = o.rounds;
        backends[b.engine == scalar.get() ? std::string("scalar") : b.engine->name()] = b.j;
        if (b.engine != scalar.get() && best > fastest_rate) {
            fastest_rate = best;
            fastest = b.engine;
        }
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
