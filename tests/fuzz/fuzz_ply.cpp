// libFuzzer: the PLY reader (lib/fitmat/scan/ply.cpp) on any bytes. It must return vertices or
// throw fitmat::Error; anything else (a crash, a sanitizer report, another exception)
// is a finding.
#include "fuzz_input.h"

#include <fitmat/core/error.h>
#include <fitmat/scan/ply.h>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t *data, std::size_t size) {
    const auto file = fitmat::fuzz::scratch() / "cloud.ply";
    fitmat::fuzz::write(file, {reinterpret_cast<const char *>(data), size});
    try {
        std::size_t n = 0;
        fitmat::read_ply(file, [&](std::span<const fitmat::PlyVertex> chunk) { n += chunk.size(); });
    } catch (const fitmat::Error &) {
    }
    return 0;
}
