// libFuzzer: the C API's in-memory scan constructor (fm_scan_from_memory) and the grids of
// what it accepts. Part 1 is the experiment JSON; each further part ("---" lines between)
// is one step's points as raw float32 x, y, z, digits. Every call must return a status.
#include "fuzz_input.h"

#include <fitmat/fitmat.h>

#include <cstdlib>
#include <cstring>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t *data, std::size_t size) {
    static fm_context *ctx = [] {
        fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
        o.backend = FM_BACKEND_CPU;
        fm_context *c = nullptr;
        if (fm_context_create(&c, &o) != FM_OK) std::abort();
        return c;
    }();
    auto parts = fitmat::fuzz::split(data, size);
    const std::string json(parts[0]);
    std::vector<std::vector<float>> points(parts.size() - 1);
    std::vector<fm_step_points> steps(parts.size() - 1);
    for (std::size_t i = 1; i < parts.size(); ++i) {
        points[i - 1].resize(parts[i].size() / (4 * sizeof(float)) * 4);
        if (!points[i - 1].empty()) std::memcpy(points[i - 1].data(), parts[i].data(), points[i - 1].size() * sizeof(float));
        steps[i - 1] = {points[i - 1].data(), points[i - 1].size() / 4};
    }
    fm_scan *scan = nullptr;
    fm_status s = fm_scan_from_memory(&scan, ctx, json.c_str(), steps.data(), steps.size());
    if (s == FM_OK) {
        fm_grids g{};
        if (fm_scan_grids(&g, scan, 4, 1) == FM_OK) fm_grids_release(&g);
    } else if (scan != nullptr || fm_last_error()[0] == '\0') {
        std::abort();   // a failure must leave no handle and say why
    }
    fm_scan_destroy(scan);
    return 0;
}
