// libFuzzer: the material-folder loader (lib/fitmat/export/mdl_writer.cpp read_material) on a
// folder made from the input: part 1 is material.json, part 2 the texture of cell (0, 0)
// (written under both of its possible names), parts separated by a "---" line.
#include "fuzz_input.h"

#include <fitmat/core/error.h>
#include <fitmat/export/mdl_writer.h>

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t *data, std::size_t size) {
    const auto dir = fitmat::fuzz::scratch() / "material";
    auto parts = fitmat::fuzz::split(data, size);
    fitmat::fuzz::write(dir / "material.json", parts[0]);
    if (parts.size() > 1) {
        fitmat::fuzz::write(dir / "textures" / "cell_0_0.png", parts[1]);
        fitmat::fuzz::write(dir / "textures" / "cell_0_0.exr", parts[1]);
    }
    try {
        fitmat::Material m = fitmat::read_material(dir);
        (void)fitmat::mdl_module(m);   // what was accepted must export
    } catch (const fitmat::Error &) {
    }
    return 0;
}
