// `fitmat bench`: times the forward model on the standard experiment (90 steps,
// 16 x 16 grid, the paper's raster, default sub-rays) for batches of 1 to 8192
// parameter sets on every backend, against a single-thread scalar build of the same
// C++ measured in the same run.
#pragma once

#include <fitmat/engine/engine.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace fitmat {

struct BenchOptions {
    std::vector<int> batches = {1, 64, 1024, 8192};
    std::vector<int> factor_batches = {64, 1024};   // timed again with a fitted material's factor table
    double scalar_budget_s = 20;   // the scalar baseline skips batches whose one call would take longer
    int rounds = 3;                // each row is timed on every backend in turn this often; the fastest counts
    bool vulkan = true;
    bool grid_search = true;
};

// A fitted material's factor table for `cells` cells: 360 rows as `fitmat fit` writes
// them, values 0.9-1.1 that vary by cell and row, so that neighbouring lookups differ.
// The bench's `with_factors` rows and its per-hit evaluation both read it.
FactorTable bench_factors(int cells);

// Returns the bench's JSON: {"machine", "experiment", "backends": {"scalar", "cpu",
// "vulkan": {"device", "batches": {...}, "with_factors": {...}, "best_rays_per_s", ...}},
// "grid_search_s", ...}.
nlohmann::json run_bench(const BenchOptions &options, const std::function<void(const std::string &)> &log = {});

} // namespace fitmat
