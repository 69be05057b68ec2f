// `fitmat batch`: fit a library of datasets into one output folder, one
// material folder per dataset, skip the ones whose inputs and options are unchanged,
// and end with a browsable index. The CLI's threads and the Python Dask tasks both call
// fit_one() per dataset and write_index() once, so their outputs are the same.
//
// Layout of DIR:
//   DIR/<name>/            the material folder of `fitmat fit`, plus thumbnail.png,
//                          diagnosis.json and diagnosis/ (unless diagnosis is off) and
//                          batch.json (input hash, options, timing), written last
//                          inside the atomic folder: its presence means the folder is whole
//   DIR/index.html         one row per dataset, linking each report.html
//   DIR/summary.csv        the same numbers, one row per dataset
#pragma once

#include <fitmat/engine/engine.h>
#include <fitmat/fit/fit.h>

#include <nlohmann/json.hpp>

#include <atomic>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

namespace fitmat::batch {

struct Options {
    FitOptions fit;
    bool diagnose = true;   // run the diagnosis too; its findings go into the index
    bool correct = true;    // and fit under its sensor and geometry corrections
};

// The options that change a material, as the JSON recorded in batch.json and hashed.
nlohmann::json options_json(const Options &options);

struct Item {
    std::string name;                 // output folder name under DIR
    std::filesystem::path dataset;
};

// One item per dataset, named by its folder's name made safe for a file name; a repeated
// name gets _2, _3, ... in the order given. Throws fitmat::Error when there are none.
std::vector<Item> plan(const std::vector<std::filesystem::path> &datasets);

// SHA-256 (hex) of fitmat's version, the options and every file of the dataset folder
// (relative path, size and content, in path order). Throws fitmat::Error naming the
// dataset when it cannot be read.
std::string input_hash(const std::filesystem::path &dataset, const nlohmann::json &options);

enum class Status { fitted, skipped, failed, interrupted };
const char *status_name(Status s);

struct Outcome {
    Item item;
    Status status = Status::failed;
    std::string error;                // for failed and interrupted
    double seconds = 0;               // this run's time on it (0 when skipped)
};

// {"name", "dataset", "status", "error", "seconds"}: what the C API hands out and takes back.
nlohmann::json outcome_json(const Outcome &o);
// Throws fitmat::Error (bad_input) naming the field at fault.
Outcome outcome_from_json(const nlohmann::json &j);

using Progress = std::function<void(const std::string &stage, double share)>;

// Fits `item` into out_root/<name> unless its batch.json records the same input hash.
// Never throws for a bad dataset: a failure is an outcome. When `cancel` becomes true
// the fit stops at its next progress point and nothing is written (status interrupted).
Outcome fit_one(const Item &item, const std::filesystem::path &out_root, const Options &options, Engine &engine,
                const Progress &progress = {}, const std::atomic<bool> *cancel = nullptr);

// The numbers of one material folder that the index shows (from fit.json, diagnosis.json
// and batch.json); null when the folder has no complete material.
nlohmann::json summarize(const std::filesystem::path &material_folder);

// Writes out_root/index.html and out_root/summary.csv (each atomically) with one row per
// outcome, in the given order.
void write_index(const std::filesystem::path &out_root, const std::vector<Outcome> &outcomes);

} // namespace fitmat::batch
