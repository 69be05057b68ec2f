#include "commands.h"

#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/bench/bench.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/simulate/evaluate_hits.h>
#include <fitmat/synth/synth.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <random>

namespace fitmat::cli {

namespace {
void print_table(const nlohmann::json &j) {
    std::printf("machine: %s\n", j["machine"].get<std::string>().c_str());
    std::printf("%-8s %8s %14s %10s %18s\n", "backend", "P", "M rays/s", "x scalar", "without grids");
    for (auto &[name, b] : j["backends"].items()) {
        if (!b.contains("batches")) {
            std::printf("%-8s unavailable: %s\n", name.c_str(), b.value("error", "").c_str());
            continue;
        }
        // JSON keeps its keys sorted as text; the table goes by batch size.
        auto by_size = [](const nlohmann::json &t) {
            std::vector<std::pair<int, std::string>> sizes;
            for (auto &[p, r] : t.items()) sizes.emplace_back(std::stoi(p), p);
            std::sort(sizes.begin(), sizes.end());
            return sizes;
        };
        for (auto &[n, p] : by_size(b["batches"])) {
            const auto &r = b["batches"][p];
            std::printf("%-8s %8s %14.1f %10.1f %18s\n", name.c_str(), p.c_str(), double(r["rays_per_s"]) / 1e6, double(r.value("ratio_to_scalar", 0.0)),
                        r.contains("beams_only_rays_per_s") ? std::to_string(int(double(r["beams_only_rays_per_s"]) / 1e6 + 0.5)).c_str() : "-");
        }
        // With a fitted material's factor table, against the scalar's own with it.
        if (b.contains("with_factors"))
            for (auto &[n, p] : by_size(b["with_factors"])) {
                const auto &r = b["with_factors"][p];
                std::printf("%-8s %8s %14.1f %10.1f %18s\n", name.c_str(), (p + "+f").c_str(), double(r["rays_per_s"]) / 1e6,
                            double(r.value("ratio_to_scalar", 0.0)), "-");
            }
        std::printf("%-8s first call %.3f s, per call at P=1 %.4f s (%s)\n", name.c_str(), double(b["first_call_s"]),
                    double(b["per_call_s_at_p1"]), b["device"].get<std::string>().c_str());
    }
    if (j.contains("grid_search_s"))
        std::printf("grid search 2 x 64 x 64 on %s: %.2f s\n", j["grid_search_backend"].get<std::string>().c_str(), double(j["grid_search_s"]));
}
} // namespace

Runner add_bench(CLI::App &app) {
    auto *cmd = app.add_subcommand("bench", "Time the forward model on the standard experiment (90 steps, 16 x 16 grid)");
    auto json = std::make_shared<std::string>();
    auto o = std::make_shared<BenchOptions>();
    cmd->add_option("--json", *json, "write the results as JSON to FILE");
    cmd->add_option("--scalar-budget", o->scalar_budget_s, "seconds one call of the scalar baseline may take; batches that would take longer are skipped")->capture_default_str();
    cmd->add_option("--rounds", o->rounds, "times each batch size is timed on every backend in turn; each keeps its fastest")
        ->capture_default_str()
        ->check(CLI::Range(1, 20));
    cmd->add_flag("--no-vulkan", [o](std::int64_t) { o->vulkan = false; }, "skip the Vulkan backend");
    cmd->add_flag("--no-grid-search", [o](std::int64_t) { o->grid_search = false; }, "skip timing the 2 x 64 x 64 grid search");
    auto diag = std::make_shared<bool>(true);
    cmd->add_flag("--no-diagnose", [diag](std::int64_t) { *diag = false; },
                  "skip timing the diagnoses (four synth scans, 90 steps, 16 x 16, cpu backend: white paint with a 2 deg offset;\n"
                  "real measured shapes: a null scan, a raised threshold, an offset beside a clipping ceiling)");
    cmd->footer("Batches P = 1, 64, 1024, 8192 on each backend; the scalar baseline is a single-thread, unvectorised build\n"
                "of the same kernels, measured in the same run: each batch size is timed on the backends in turn, --rounds\n"
                "times, and each backend's fastest round counts, so that a ratio compares rates taken seconds apart on a\n"
                "machine whose load varies. One ray evaluation is one sub-ray, grid accumulation included;\n"
                "'without grids' times every beam's expected return alone (up to P = 1024), to show what the grids cost.\n"
                "Rows 'P+f' repeat P = 64 and 1024 with a fitted material's factor table (256 cells x 360 rows), each\n"
                "against the scalar baseline's own rate with the table.");
    return [json, o, diag]() {
        nlohmann::json j = run_bench(*o, [](const std::string &s) { std::cerr << s << "\n"; });
        {
            // The per-frame call (fm_material_evaluate): a 16 x 16 material with 360-row
            // factor curves, hits spread over it, on the CPU path.
            Material m;
            m.grid = 16;
            m.value = 0.8f;
            m.roughness = 0.3f;
            m.factors = bench_factors(256);
            std::mt19937 rng(1);
            std::uniform_real_distribution<float> U(0, 1);
            std::unique_ptr<Engine> gpu;
            if (o->vulkan) {
                try {
                    gpu = make_vulkan_engine(-1);
                } catch (const std::exception &) {
                    // no device: the backends' section above already says why
                }
            }
            nlohmann::json evaluate = nlohmann::json::object();
            for (Engine *engine : {static_cast<Engine *>(nullptr), gpu.get()}) {
                if (engine == nullptr && !evaluate.empty()) break;  // no Vulkan device
                const std::string where = engine ? "vulkan" : "cpu";
                nlohmann::json ev;
                for (std::size_t n : {std::size_t(1000), std::size_t(10000), std::size_t(100000), std::size_t(1000000)}) {
                    std::vector<float> u(n), v(n), th(n), r(n), p(n), d(n);
                    for (std::size_t i = 0; i < n; ++i) u[i] = U(rng), v[i] = U(rng), th[i] = 89 * U(rng), r[i] = 0.5f + U(rng);
                    auto run = [&] {
                        if (engine) evaluate_hits(*engine, m, u.data(), v.data(), th.data(), r.data(), n, p.data(), d.data(), 1);  // one material: its factors stay on the device
                        else evaluate_hits(m, u.data(), v.data(), th.data(), r.data(), n, p.data(), d.data());
                    };
                    run();  // the device's first call builds its pipeline
                    int reps = int(std::max<std::size_t>(1, 2000000 / n));
                    auto t0 = std::chrono::steady_clock::now();
                    for (int k = 0; k < reps; ++k) run();
                    double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / reps;
                    ev[std::to_string(n)] = {{"seconds", s}, {"hits_per_s", double(n) / s}};
                    std::printf("evaluate %-6s %8zu hits: %7.1f M hits/s\n", where.c_str(), n, double(n) / s / 1e6);
                }
                if (engine) ev["device"] = engine->device();
                evaluate[where] = ev;
            }
            j["evaluate"] = evaluate;
        }
        if (*diag) {
            // The first is fitmat's own forms; the others real measured shapes (synth's
            // measured:NAME), whose misfit of every family makes each stage work harder, and
            // a ceiling whose clipped readings the beam's measurement treats as censored.
            struct Case { const char *name, *material; std::vector<std::string> effects; };
            const Case cases[] = {
                {"white paint, 2 deg offset", "white_paint", {"angle_offset=2"}},
                {"MERL white fabric, null", "measured:merl/white-fabric2", {}},
                {"MERL white fabric, 1700-digit threshold", "measured:merl/white-fabric2", {"detection_threshold=1700"}},
                {"MERL green metallic paint, 0.7 deg offset, 2212-digit ceiling", "measured:merl/green-metallic-paint",
                 {"angle_offset=0.7", "saturation=2211.8"}},
            };
            auto engine = make_cpu_engine();
            nlohmann::json all = nlohmann::json::array();
            for (const Case &c : cases) {
                std::cerr << "diagnosis of a synth scan (" << c.name << ", seed 1) on cpu\n";
                synth::Options so;
                so.material = c.material;
                for (const auto &e : c.effects) synth::add_effect(so, e);
                synth::Scan scan = synth::synthesize(so);
                Dataset d = make_dataset(scan.experiment, scan.clouds, std::string("synth ") + c.material);
                diagnose::Options dopt;
                auto r = diagnose::diagnose(d, dopt, *engine);
                nlohmann::json t = report::diagnosis_json(r)["timing"];
                t["scan"] = c.name;
                if (all.empty()) j["diagnose"] = t;
                all.push_back(t);
                std::printf("diagnose %s\n", c.name);
                for (const auto &st : r.timing) std::printf("  %-26s %6.1f s\n", st.stage.c_str(), st.seconds);
                std::printf("  total %26.1f s (%ld simulations)\n", r.seconds_with_grids.value_or(r.seconds), r.simulations);
            }
            j["diagnoses"] = all;
        }
        print_table(j);
        if (!json->empty()) {
            write_file_atomically(*json, j.dump(2) + "\n");
        }
        return kExitOk;
    };
}

} // namespace fitmat::cli
