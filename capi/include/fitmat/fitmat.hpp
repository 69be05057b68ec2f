// fitmat C++ wrapper: header-only RAII classes over the C API (fitmat.h), C++17.
//
// Each handle becomes a move-only class that destroys it; a failed call throws fm::Error
// with its fm_status and fm_last_error()'s message; strings the library returns become
// std::string (released with fm_free at once). The fitmat CLI is built on this header,
// so every command goes through the C API. Nothing here adds to what the C API does:
// ownership, threading and each call's meaning are as fitmat.h states them.
#pragma once

#include <fitmat/fitmat.h>

#include <cstddef>
#include <exception>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace fm {

// A failed call: its status (fm_status, pinned values) and the library's message.
class Error : public std::runtime_error {
public:
    Error(fm_status status, const std::string &message) : std::runtime_error(message), status_(status) {}
    fm_status status() const noexcept { return status_; }

private:
    fm_status status_;
};

namespace detail {

inline void check(fm_status s) {
    if (s != FM_OK) throw Error(s, fm_last_error());
}

// A string the library returned, as std::string; releases it.
inline std::string take(char *p) {
    std::unique_ptr<char, void (*)(void *)> owner(p, fm_free);
    return p ? std::string(p) : std::string();
}

template <class T, void (*Destroy)(T *)> struct Deleter {
    void operator()(T *p) const noexcept { Destroy(p); }
};
template <class T, void (*Destroy)(T *)> using Handle = std::unique_ptr<T, Deleter<T, Destroy>>;

} // namespace detail

inline std::string version() { return fm_version_string(); }

// The compute device, and the host's log and progress callbacks. A callback that throws
// stops the call it came from (progress) or not (log); the call then rethrows it.
class Context {
public:
    using Log = std::function<void(int level, const std::string &message)>;
    // Returns false to stop the call (it then throws fm::Error with FM_ERR_CANCELLED).
    using Progress = std::function<bool(const std::string &stage, double fraction)>;

    explicit Context(fm_backend backend = FM_BACKEND_AUTO, int device_index = -1, Log log = {}, Progress progress = {})
        : callbacks_(new Callbacks{std::move(log), std::move(progress), nullptr}) {
        fm_context_options o = FM_CONTEXT_OPTIONS_INIT;
        o.backend = backend;
        o.device_index = device_index;
        if (callbacks_->log) {
            o.log = &Context::on_log;
            o.log_user = callbacks_.get();
        }
        if (callbacks_->progress) {
            o.progress = &Context::on_progress;
            o.progress_user = callbacks_.get();
        }
        fm_context *c = nullptr;
        const fm_status s = fm_context_create(&c, &o);
        handle_.reset(c);
        check(s);
    }

    fm_context *get() const noexcept { return handle_.get(); }
    std::string backend() const { return device_info().first; }
    std::string device() const { return device_info().second; }

    // The status of a call made on this context, after what a callback threw during it.
    void check(fm_status s) const {
        if (callbacks_->pending) std::rethrow_exception(std::exchange(callbacks_->pending, nullptr));
        detail::check(s);
    }

private:
    struct Callbacks {
        Log log;
        Progress progress;
        std::exception_ptr pending;
    };
    static void on_log(void *user, int level, const char *message) noexcept {
        auto *c = static_cast<Callbacks *>(user);
        try {
            c->log(level, message);
        } catch (...) {
            if (!c->pending) c->pending = std::current_exception();
        }
    }
    static int on_progress(void *user, const char *stage, double fraction) noexcept {
        auto *c = static_cast<Callbacks *>(user);
        try {
            return c->progress(stage, fraction) ? 0 : 1;
        } catch (...) {
            if (!c->pending) c->pending = std::current_exception();
            return 1;
        }
    }
    std::pair<std::string, std::string> device_info() const {
        const char *b = nullptr, *d = nullptr;
        detail::check(fm_context_device(&b, &d, get()));
        return {b, d};
    }

    std::unique_ptr<Callbacks> callbacks_;   // outlives handle_ (declared first)
    detail::Handle<fm_context, fm_context_destroy> handle_;
};

// Grids the library allocated (fm_scan_grids with owned = 1), released on destruction.
class Grids {
public:
    Grids() = default;
    Grids(const Grids &) = delete;
    Grids &operator=(const Grids &) = delete;
    Grids(Grids &&o) noexcept : g_(std::exchange(o.g_, fm_grids{})) {}
    Grids &operator=(Grids &&o) noexcept {
        fm_grids_release(&g_);
        g_ = std::exchange(o.g_, fm_grids{});
        return *this;
    }
    ~Grids() { fm_grids_release(&g_); }
    const fm_grids &operator*() const noexcept { return g_; }
    const fm_grids *operator->() const noexcept { return &g_; }
    fm_grids *out() noexcept { return &g_; }

private:
    fm_grids g_{};
};

class Scan {
public:
    static Scan open(const Context &ctx, const std::string &folder) {
        fm_scan *s = nullptr;
        ctx.check(fm_scan_open(&s, ctx.get(), folder.c_str()));
        return Scan(s);
    }
    static Scan from_memory(const Context &ctx, const std::string &experiment_json, const std::vector<fm_step_points> &steps) {
        fm_scan *s = nullptr;
        ctx.check(fm_scan_from_memory(&s, ctx.get(), experiment_json.c_str(), steps.data(), steps.size()));
        return Scan(s);
    }

    const fm_scan *get() const noexcept { return handle_.get(); }
    std::size_t steps() const {
        std::size_t n = 0;
        detail::check(fm_scan_steps(&n, get()));
        return n;
    }
    std::string material() const {
        const char *name = nullptr;
        detail::check(fm_scan_material(&name, get()));
        return name;
    }
    Grids grids(int n) const {
        Grids g;
        detail::check(fm_scan_grids(g.out(), get(), n, 1));
        return g;
    }
    std::string grids_json(int n) const {
        char *text = nullptr;
        detail::check(fm_scan_grids_json(&text, get(), n));
        return detail::take(text);
    }
    void grid_figures(int n, const std::string &folder) const { detail::check(fm_scan_grid_figures(get(), n, folder.c_str())); }

private:
    explicit Scan(fm_scan *s) : handle_(s) {}
    detail::Handle<fm_scan, fm_scan_destroy> handle_;
};

class Material {
public:
    static Material load(const std::string &folder) {
        fm_material *m = nullptr;
        detail::check(fm_material_load(&m, folder.c_str()));
        return Material(m);
    }
    // Takes ownership of a handle the C API made.
    explicit Material(fm_material *m) : handle_(m) {}

    const fm_material *get() const noexcept { return handle_.get(); }
    void save(const std::string &folder) const { detail::check(fm_material_save(get(), folder.c_str())); }
    std::string mdl() const {
        char *text = nullptr;
        detail::check(fm_material_mdl(&text, get()));
        return detail::take(text);
    }
    int grid() const {
        int n = 0;
        detail::check(fm_material_grid(&n, get()));
        return n;
    }
    std::string name() const {
        const char *n = nullptr;
        detail::check(fm_material_name(&n, get()));
        return n;
    }
    // fm_material_evaluate: `count` hits in; power_w and digits (either may be NULL) out.
    void evaluate(const Context &ctx, const float *u, const float *v, const float *theta_deg, const float *range_m, std::size_t count,
                  float *power_w, float *digits) const {
        ctx.check(fm_material_evaluate(power_w, digits, ctx.get(), get(), u, v, theta_deg, range_m, count));
    }

private:
    detail::Handle<fm_material, fm_material_destroy> handle_;
};

// fm_base_problem: the reward of any base as the fit's grid search scores it. `ctx` must
// outlive the problem.
class BaseProblem {
public:
    BaseProblem(const Context &ctx, const Scan &scan, const fm_fit_options &options) {
        fm_base_problem *p = nullptr;
        ctx.check(fm_base_problem_create(&p, ctx.get(), scan.get(), &options));
        handle_.reset(p);
        detail::check(fm_base_problem_shape(&steps_, &n_, &step_limit_, handle_.get()));
    }
    std::size_t steps() const noexcept { return steps_; }
    int n() const noexcept { return n_; }
    int step_limit() const noexcept { return step_limit_; }
    // [steps][n][n] W, NaN where the scan has no value.
    std::vector<double> reference() const {
        std::vector<double> r(steps_ * std::size_t(n_) * std::size_t(n_));
        detail::check(fm_base_problem_reference(r.data(), handle_.get()));
        return r;
    }
    // One reward per base; `power` (may be null) receives [bases][steps][n][n] floats.
    std::vector<double> evaluate(const std::vector<fm_base> &bases, std::vector<float> *power = nullptr) {
        std::vector<double> rewards(bases.size());
        if (power) power->resize(bases.size() * steps_ * std::size_t(n_) * std::size_t(n_));
        detail::check(fm_base_problem_evaluate(rewards.data(), power ? power->data() : nullptr, handle_.get(), bases.data(), bases.size()));
        return rewards;
    }

private:
    detail::Handle<fm_base_problem, fm_base_problem_destroy> handle_;
    std::size_t steps_ = 0;
    int n_ = 0, step_limit_ = 0;
};

// fm_fit: the material, and fit.json's text in *report when report is not null.
inline Material fit(const Context &ctx, const Scan &scan, const fm_fit_options &options, std::string *report = nullptr) {
    fm_material *m = nullptr;
    char *text = nullptr;
    const fm_status s = fm_fit(&m, report ? &text : nullptr, ctx.get(), scan.get(), &options);
    Material material(m);
    std::string r = detail::take(text);
    ctx.check(s);
    if (report) *report = std::move(r);
    return material;
}

// fm_fit_folder: fit.json's text.
inline std::string fit_folder(const Context &ctx, const Scan &scan, const fm_fit_options &options, const std::string &out_folder) {
    char *text = nullptr;
    const fm_status s = fm_fit_folder(&text, ctx.get(), scan.get(), &options, out_folder.c_str());
    std::string r = detail::take(text);
    ctx.check(s);
    return r;
}

// fm_calibrate: the calibration's JSON text.
inline std::string calibrate(const Context &ctx, const Scan &panel) {
    char *text = nullptr;
    const fm_status s = fm_calibrate(&text, ctx.get(), panel.get());
    std::string r = detail::take(text);
    ctx.check(s);
    return r;
}

inline void set_radiometric_constant(const std::string &dataset, double k) {
    detail::check(fm_dataset_set_radiometric_constant(dataset.c_str(), k));
}

// fm_simulate: the number of returns written.
inline std::size_t simulate(const Context &ctx, const Material &material, const std::string &experiment_json, const std::string &out_folder,
                            const fm_simulate_options &options) {
    std::size_t returns = 0;
    ctx.check(fm_simulate(&returns, ctx.get(), material.get(), experiment_json.c_str(), out_folder.c_str(), &options));
    return returns;
}

inline std::string compare(const Material &material, const Scan &measured, const Scan &simulated) {
    char *text = nullptr;
    detail::check(fm_compare(&text, material.get(), measured.get(), simulated.get()));
    return detail::take(text);
}

inline std::string diagnose(const Context &ctx, const Scan &scan, const fm_diagnose_options &options) {
    char *text = nullptr;
    const fm_status s = fm_diagnose(&text, ctx.get(), scan.get(), &options);
    std::string r = detail::take(text);
    ctx.check(s);
    return r;
}

inline std::string diagnose_effects() {
    char *text = nullptr;
    detail::check(fm_diagnose_effects(&text));
    return detail::take(text);
}

inline std::string batch_plan(const std::vector<std::string> &datasets) {
    std::vector<const char *> paths;
    paths.reserve(datasets.size());
    for (const auto &d : datasets) paths.push_back(d.c_str());
    char *text = nullptr;
    detail::check(fm_batch_plan(&text, paths.data(), paths.size()));
    return detail::take(text);
}

inline std::string batch_fit(const Context &ctx, const std::string &dataset, const std::string &out_root, const std::string &name,
                             const fm_fit_options &options, bool diagnose) {
    char *text = nullptr;
    const fm_status s = fm_batch_fit(&text, ctx.get(), dataset.c_str(), out_root.c_str(), name.c_str(), &options, diagnose ? 1 : 0);
    std::string r = detail::take(text);
    ctx.check(s);
    return r;
}

inline void batch_index(const std::string &out_root, const std::string &outcomes_json) {
    detail::check(fm_batch_index(out_root.c_str(), outcomes_json.c_str()));
}

} // namespace fm
