// libFuzzer: the experiment.json reader (lib/fitmat/scan/experiment.cpp) on any text, and the
// formatter on what it accepts: what is read must format and read back.
#include "fuzz_input.h"

#include <fitmat/core/error.h>
#include <fitmat/scan/experiment.h>

#include <cstdlib>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t *data, std::size_t size) {
    const std::string text(reinterpret_cast<const char *>(data), size);
    fitmat::Experiment e;
    try {
        e = fitmat::parse_experiment(text, "experiment.json");
    } catch (const fitmat::Error &) {
        return 0;
    }
    // Accepted input formats into text the reader accepts again.
    try {
        fitmat::parse_experiment(fitmat::format_experiment(e), "experiment.json");
    } catch (const fitmat::Error &) {
        std::abort();
    }
    return 0;
}
