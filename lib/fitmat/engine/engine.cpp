#include <fitmat/engine/engine.h>
#include <fitmat/engine/vulkan/context.h>
#include <fitmat/core/error.h>
#include <fitmat/scan/turntable.h>

#include <chrono>
#include <cstdio>

namespace fitmat {

namespace {

// Seconds one engine takes for a small batch of the standard experiment (after a
// warm-up call that traces the layout).
double time_engine(Engine &engine) {
    Experiment e = turntable_experiment(30);
    Layout L = make_layout(e, make_grid_spec(e.roi, 8));
    std::vector<ParamSet> batch(256, base_params(kernel::FM_DIFFUSE_FUJII, 0.8f, 0.3f, e));
    engine.simulate(L, {batch.data(), 1}, nullptr);
    auto t0 = std::chrono::steady_clock::now();
    engine.simulate(L, batch, nullptr);
    return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string seconds(double s) {
    char b[32];
    std::snprintf(b, sizeof b, "%.1f ms", s * 1e3);
    return b;
}

} // namespace

std::unique_ptr<Engine> make_engine(Backend backend, std::string *why, int device_index) {
    auto say = [&](std::string s) { if (why) *why = std::move(s); };
    switch (backend) {
    case Backend::cpu: say("cpu backend as asked"); return make_cpu_engine();
    case Backend::scalar: say("scalar baseline as asked"); return make_scalar_engine();
    case Backend::vulkan: say("vulkan backend as asked"); return make_vulkan_engine(device_index);
    case Backend::automatic: break;
    }
    auto devices = vk::list_devices();
    for (size_t i = 0; i < devices.size(); ++i)
        if (devices[i].hardware()) {
            say("hardware GPU '" + devices[i].name + "' found");
            return make_vulkan_engine(static_cast<int>(i));
        }
    if (devices.empty()) {
        say("no Vulkan device (install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers, to use one): using the cpu backend");
        return make_cpu_engine();
    }
    std::unique_ptr<Engine> cpu = make_cpu_engine(), gpu;
    try {
        gpu = make_vulkan_engine(-1);
    } catch (const Error &e) {
        say(std::string("Vulkan device unusable (") + e.what() + "): using the cpu backend");
        return cpu;
    }
    double tc = time_engine(*cpu), tg = time_engine(*gpu);
    std::string timing = "cpu " + seconds(tc) + " vs vulkan on '" + gpu->device() + "' " + seconds(tg) + " for a test batch";
    if (tg < tc) {
        say("no hardware GPU; " + timing + ": using vulkan");
        return gpu;
    }
    say("no hardware GPU; " + timing + ": using cpu");
    return cpu;
}

} // namespace fitmat
