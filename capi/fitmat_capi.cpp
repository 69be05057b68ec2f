// The C API over the C++ core: handles, the one try/catch firewall, and the
// per-thread last error. Nothing here prints or exits.
#include <fitmat/fitmat.h>

#include <fitmat/batch/batch.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>
#include <fitmat/core/option_rules.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/engine/engine.h>
#include <fitmat/export/identifier.h>
#include <fitmat/export/mdl_writer.h>
#include <fitmat/grid/grid_spec.h>
#include <fitmat/simulate/evaluate_hits.h>
#include <fitmat/fit/fit.h>
#include <fitmat/fit/fit_scan.h>
#include <fitmat/fit/calibrate.h>
#include <fitmat/fit/base_problem.h>
#include <fitmat/simulate/scan_material.h>
#include <fitmat/grid/grid_json.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/grid/metrics.h>
#include <fitmat/model/bsdf.h>
#include <fitmat/report/diagnosis_json.h>
#include <fitmat/report/result_json.h>
#include <fitmat/report/diagnosis_report.h>
#include <fitmat/report/fit_json.h>
#include <fitmat/report/fit_report.h>
#include <fitmat/report/grid_figures.h>
#include <fitmat/scan/dataset.h>
#include <fitmat_version.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstddef>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <new>
#include <optional>
#include <string>
#include <unordered_set>

struct fm_context {
    std::unique_ptr<fitmat::Engine> engine;
    std::string backend, device;
    fm_log_fn log = nullptr;
    void *log_user = nullptr;
    fm_progress_fn progress = nullptr;
    void *progress_user = nullptr;
    void say(int level, const std::string &s) const {
        if (log) log(log_user, level, s.c_str());
    }
};

struct fm_scan {
    fitmat::Dataset dataset;
    // The last grids computed, so that the arrays, the JSON and the figures of one size
    // (as `fitmat grids --json --png` asks) grid the dataset once. A scan is used by one
    // thread at a time (fitmat.h).
    mutable std::optional<fitmat::GridSet> grids;
    const fitmat::GridSet &grids_at(int n) const {
        if (!grids || grids->spec.n != n) grids = fitmat::compute_grids(dataset, n);
        return *grids;
    }
};

struct fm_base_problem {
    fm_context *ctx;
    fitmat::BaseProblem problem;
};

struct fm_material {
    fitmat::Material material;
    // Unique per handle; its factors never change, so a device keeps them between
    // fm_material_evaluate calls on the same material.
    std::uint64_t id = next_id();
    static std::uint64_t next_id() {
        static std::atomic<std::uint64_t> n{0};
        return ++n;
    }
};

namespace {

thread_local std::string last_error;

// Live handles, so that a destroyed one is reported rather than used.
std::mutex live_mutex;
std::unordered_set<const void *> live;

void track(const void *p) {
    std::lock_guard<std::mutex> l(live_mutex);
    live.insert(p);
}
bool untrack(const void *p) {
    std::lock_guard<std::mutex> l(live_mutex);
    return live.erase(p) > 0;
}
bool alive(const void *p) {
    std::lock_guard<std::mutex> l(live_mutex);
    return live.count(p) > 0;
}

struct ArgError {
    std::string message;
};

// Set on this thread when the host's progress callback asked the current call to stop;
// the firewall then reports FM_ERR_CANCELLED whatever the stop turned into on its way out
// (an optimizer's C core may turn it into its own exception).
thread_local bool cancel_requested = false;
struct Cancelled {};

// The core's progress callback for a long call on ctx: stage names to the log at level 0
// (prefixed), every point to the host's progress callback. A nonzero answer stops the call:
// by throwing Cancelled, or where the core polls a flag of its own (`flag`), by setting it.
std::function<void(const std::string &, double)> progress_of(const fm_context *ctx, std::string prefix,
                                                            std::atomic<bool> *flag = nullptr) {
    auto last = std::make_shared<std::string>();
    return [ctx, prefix = std::move(prefix), flag, last](const std::string &stage, double share) {
        if (stage != *last) ctx->say(0, prefix + stage);
        *last = stage;
        if (ctx->progress && ctx->progress(ctx->progress_user, stage.c_str(), share) != 0) {
            cancel_requested = true;
            if (flag) *flag = true;
            else throw Cancelled{};
        }
    };
}

// Copies a caller's versioned struct over the defaults: an older caller's struct is
// shorter, and the fields it lacks keep their defaults.
template <class T> T versioned(const T *given, T defaults) {
    if (given) std::memcpy(&defaults, given, std::min<std::size_t>(given->struct_size, sizeof defaults));
    return defaults;
}

// An enum field as the int a C caller may have stored in it: C allows any int there, while
// C++ may not load an enumerator outside the enum's range (UBSan's -fsanitize=enum).
template <class E> int raw_enum(const E &field) {
    static_assert(sizeof(E) == sizeof(int), "C enums are int-sized here");
    int v;
    std::memcpy(&v, &field, sizeof v);
    return v;
}

// Comma-separated names, empty entries skipped.
std::vector<std::string> split_names(const char *list) {
    std::vector<std::string> out;
    if (!list) return out;
    const std::string l = list;
    for (std::size_t a = 0; a <= l.size();) {
        const std::size_t b = std::min(l.find(',', a), l.size());
        if (b > a) out.push_back(l.substr(a, b - a));
        a = b + 1;
    }
    return out;
}

void need(bool ok, const char *what) {
    if (!ok) throw ArgError{what};
}
template <class T> void need_handle(const T *h, const char *name) {
    if (!h) throw ArgError{std::string(name) + " is NULL"};
    if (!alive(h)) throw ArgError{std::string(name) + " is not a live handle (destroyed, or never created)"};
}
template <class T> void need_options(const T *o, const char *name) {
    if (o && o->struct_size < sizeof(std::uint32_t)) throw ArgError{std::string(name) + ".struct_size is not set (use the _INIT macro)"};
}

fm_status code_of(fitmat::ErrorKind k) {
    switch (k) {
    case fitmat::ErrorKind::bad_input: return FM_ERR_BAD_INPUT;
    case fitmat::ErrorKind::io: return FM_ERR_IO;
    case fitmat::ErrorKind::limit: return FM_ERR_LIMIT;
    case fitmat::ErrorKind::device: return FM_ERR_DEVICE;
    case fitmat::ErrorKind::internal: return FM_ERR_INTERNAL;
    }
    return FM_ERR_INTERNAL;
}

// The status and message of the exception being handled.
fm_status failure(const char *function) {
    try {
        throw;
    } catch (const ArgError &e) {
        last_error = std::string(function) + ": " + e.message;
        return FM_ERR_INVALID_ARGUMENT;
    } catch (const fitmat::Error &e) {
        last_error = e.what();
        return code_of(e.kind());
    } catch (const std::bad_alloc &) {
        last_error = std::string(function) + ": out of memory";
        return FM_ERR_OUT_OF_MEMORY;
    } catch (const std::exception &e) {
        last_error = std::string(function) + ": internal error: " + e.what();
        return FM_ERR_INTERNAL;
    } catch (...) {
        last_error = std::string(function) + ": internal error";
        return FM_ERR_INTERNAL;
    }
}

// The firewall: every entry point runs its body here.
template <class F> fm_status guard(const char *function, F &&body) {
    last_error.clear();
    cancel_requested = false;
    try {
        body();
        return FM_OK;
    } catch (...) {
        if (!cancel_requested) return failure(function);
        last_error = std::string(function) + ": stopped by the progress callback; nothing was written";
        return FM_ERR_CANCELLED;
    }
}

// The core's fitting options from the C struct (NULL: the defaults).
fitmat::FitOptions fit_options(const fm_fit_options *options, bool *correct = nullptr) {
    const fm_fit_options o = versioned<fm_fit_options>(options, FM_FIT_OPTIONS_INIT);
    if (correct) *correct = o.correct != 0;
    if (!fitmat::valid_grid_size(o.grid)) throw ArgError{"options.grid must be " + fitmat::grid_size_range()};
    if (auto e = fitmat::rules::folds(o.folds, true); !e.empty()) throw ArgError{"options.folds " + e};
    if (auto e = fitmat::rules::smoothing_deg(o.smoothing_deg, o.folds); !e.empty()) throw ArgError{"options.smoothing_deg " + e};
    fitmat::FitOptions f;
    f.grid = o.grid;
    const int encoding = raw_enum(o.encoding);
    if (encoding != FM_ENCODING_FLOAT && encoding != FM_ENCODING_U8 && encoding != FM_ENCODING_U16)
        throw ArgError{"options.encoding is not an fm_encoding"};
    f.encoding = encoding == FM_ENCODING_U8 ? fitmat::Encoding::u8 : encoding == FM_ENCODING_U16 ? fitmat::Encoding::u16
                                                 : fitmat::Encoding::floating;
    if (o.optimizer) {
        fitmat::nlopt_algorithm(o.optimizer);
        f.optimizer = o.optimizer;
    }
    if (o.glossy) {
        if (!fitmat::bsdf_family(o.glossy).glossy) throw ArgError{"options.glossy must name a glossy family (simple_glossy, ggx, beckmann)"};
        f.glossy = o.glossy;
    }
    f.classic_diffuse = o.classic_diffuse != 0;
    f.folds = o.folds;
    f.smoothing_deg = o.smoothing_deg;
    f.base = o.single_base ? fitmat::BaseMode::single : fitmat::BaseMode::physical;
    return f;
}

void need_grid(int n) {
    if (!fitmat::valid_grid_size(n)) throw ArgError{"n must be " + fitmat::grid_size_range()};
}

// What fm_fit and fm_fit_folder run: with options.correct a diagnosis first, then the fit
// under the corrections it found.
using FitRun = fitmat::FittedScan;
FitRun run_fit(fm_context *ctx, const fm_scan *scan, const fm_fit_options *options) {
    bool correct = false;
    fitmat::FitOptions f = fit_options(options, &correct);
    return fitmat::fit_scan(scan->dataset, f, correct, correct, *ctx->engine, progress_of(ctx, ""));
}

char *copy_string(const std::string &s) {
    char *p = static_cast<char *>(std::malloc(s.size() + 1));
    if (!p) throw std::bad_alloc();
    std::memcpy(p, s.c_str(), s.size() + 1);
    return p;
}

template <class T> T *alloc_array(std::size_t n) {
    T *p = static_cast<T *>(std::malloc(std::max<std::size_t>(1, n) * sizeof(T)));
    if (!p) throw std::bad_alloc();
    return p;
}

} // namespace

extern "C" {

void fm_version(int *major, int *minor, int *patch) {
    if (major) *major = FITMAT_VERSION_MAJOR;
    if (minor) *minor = FITMAT_VERSION_MINOR;
    if (patch) *patch = FITMAT_VERSION_PATCH;
}

const char *fm_version_string(void) { return FITMAT_VERSION_STRING; }

const char *fm_last_error(void) { return last_error.c_str(); }

void fm_free(void *p) { std::free(p); }

fm_status fm_context_create(fm_context **out, const fm_context_options *options) {
    return guard("fm_context_create", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need_options(options, "options");
        const fm_context_options o = versioned<fm_context_options>(options, FM_CONTEXT_OPTIONS_INIT);
        fitmat::Backend b;
        switch (raw_enum(o.backend)) {
        case FM_BACKEND_AUTO: b = fitmat::Backend::automatic; break;
        case FM_BACKEND_CPU: b = fitmat::Backend::cpu; break;
        case FM_BACKEND_VULKAN: b = fitmat::Backend::vulkan; break;
        default: throw ArgError{"options.backend is not an fm_backend"};
        }
        auto ctx = std::make_unique<fm_context>();
        ctx->log = o.log;
        ctx->log_user = o.log_user;
        ctx->progress = o.progress;
        ctx->progress_user = o.progress_user;
        std::string why;
        ctx->engine = fitmat::make_engine(b, &why, o.device_index);
        ctx->backend = ctx->engine->name();
        ctx->device = ctx->engine->device();
        ctx->say(1, "backend " + ctx->backend + " (" + why + ")");
        track(ctx.get());
        *out = ctx.release();
    });
}

void fm_context_destroy(fm_context *ctx) {
    if (ctx && untrack(ctx)) delete ctx;
}

fm_status fm_context_device(const char **backend, const char **device, const fm_context *ctx) {
    return guard("fm_context_device", [&] {
        need_handle(ctx, "ctx");
        if (backend) *backend = ctx->backend.c_str();
        if (device) *device = ctx->device.c_str();
    });
}

fm_status fm_scan_open(fm_scan **out, fm_context *ctx, const char *folder) {
    return guard("fm_scan_open", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need_handle(ctx, "ctx");
        need(folder, "folder is NULL");
        auto s = std::make_unique<fm_scan>();
        s->dataset = fitmat::read_dataset(folder);
        for (const auto &w : s->dataset.warnings) ctx->say(2, w);
        track(s.get());
        *out = s.release();
    });
}

fm_status fm_scan_from_memory(fm_scan **out, fm_context *ctx, const char *experiment_json, const fm_step_points *steps,
                              size_t step_count) {
    return guard("fm_scan_from_memory", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need_handle(ctx, "ctx");
        need(experiment_json, "experiment_json is NULL");
        need(steps || step_count == 0, "steps is NULL");
        fitmat::Experiment e = fitmat::parse_experiment(experiment_json, "<experiment_json>");
        if (e.steps.size() != step_count)
            throw ArgError{"step_count is " + std::to_string(step_count) + " but experiment_json has " + std::to_string(e.steps.size()) +
                           " steps"};
        std::vector<std::vector<fitmat::PlyVertex>> clouds(step_count);
        for (size_t k = 0; k < step_count; ++k) {
            if (steps[k].count > fitmat::limits::max_points_per_cloud)
                throw fitmat::Error(fitmat::ErrorKind::limit, "<memory>: step " + std::to_string(k) + " has more than " +
                                                                  std::to_string(fitmat::limits::max_points_per_cloud) + " points");
            need(steps[k].xyzd || steps[k].count == 0, "a step's xyzd is NULL");
            clouds[k].reserve(steps[k].count);
            for (size_t i = 0; i < steps[k].count; ++i) {
                const float *p = steps[k].xyzd + 4 * i;
                clouds[k].push_back({p[0], p[1], p[2], p[3]});
            }
        }
        auto s = std::make_unique<fm_scan>();
        s->dataset = fitmat::make_dataset(std::move(e), clouds, "<memory>");
        for (const auto &w : s->dataset.warnings) ctx->say(2, w);
        track(s.get());
        *out = s.release();
    });
}

void fm_scan_destroy(fm_scan *scan) {
    if (scan && untrack(scan)) delete scan;
}

fm_status fm_scan_steps(size_t *steps, const fm_scan *scan) {
    return guard("fm_scan_steps", [&] {
        need(steps, "steps is NULL");
        need_handle(scan, "scan");
        *steps = scan->dataset.steps.size();
    });
}

fm_status fm_scan_material(const char **name, const fm_scan *scan) {
    return guard("fm_scan_material", [&] {
        need(name, "name is NULL");
        need_handle(scan, "scan");
        *name = scan->dataset.experiment.material.c_str();
    });
}

fm_status fm_scan_grids_json(char **grids_json, const fm_scan *scan, int n) {
    return guard("fm_scan_grids_json", [&] {
        need(grids_json, "grids_json is NULL");
        *grids_json = nullptr;
        need_handle(scan, "scan");
        need_grid(n);
        *grids_json = copy_string(fitmat::format_grids_json(scan->grids_at(n)));
    });
}

fm_status fm_scan_grid_figures(const fm_scan *scan, int n, const char *folder) {
    return guard("fm_scan_grid_figures", [&] {
        need_handle(scan, "scan");
        need_grid(n);
        need(folder, "folder is NULL");
        const fitmat::GridSet &g = scan->grids_at(n);
        fitmat::AtomicOutput out(folder, true);
        fitmat::report::write_grid_figures(out.path(), g, scan->dataset.experiment.material);
        out.commit();
    });
}

fm_status fm_scan_grids(fm_grids *grids, const fm_scan *scan, int n, int owned) {
    return guard("fm_scan_grids", [&] {
        need(grids, "grids is NULL");
        need_handle(scan, "scan");
        need_grid(n);
        const size_t S = scan->dataset.steps.size(), cells = size_t(n) * size_t(n);
        if (!owned && (grids->steps != S || grids->n != size_t(n)))
            throw ArgError{"grids->steps and grids->n must be " + std::to_string(S) + " and " + std::to_string(n) +
                           " for caller-provided buffers"};
        const fitmat::GridSet &g = scan->grids_at(n);
        if (owned) {
            fm_grids o{};
            o.power = alloc_array<double>(S * cells);
            o.theta_deg = alloc_array<double>(S * cells);
            o.missing_fraction = alloc_array<double>(S * cells);
            o.hits = alloc_array<int32_t>(S * cells);
            o.angle_deg = alloc_array<double>(S);
            *grids = o;
        }
        grids->steps = S;
        grids->n = size_t(n);
        grids->step_limit = g.step_limit;
        if (grids->power) std::copy(g.power.begin(), g.power.end(), grids->power);
        if (grids->theta_deg) std::copy(g.theta_deg.begin(), g.theta_deg.end(), grids->theta_deg);
        if (grids->missing_fraction) std::copy(g.missing_fraction.begin(), g.missing_fraction.end(), grids->missing_fraction);
        if (grids->hits) std::copy(g.hits.begin(), g.hits.end(), grids->hits);
        if (grids->angle_deg) std::copy(g.angle_deg.begin(), g.angle_deg.end(), grids->angle_deg);
    });
}

void fm_grids_release(fm_grids *grids) {
    if (!grids) return;
    std::free(grids->power);
    std::free(grids->theta_deg);
    std::free(grids->missing_fraction);
    std::free(grids->hits);
    std::free(grids->angle_deg);
    *grids = fm_grids{};
}

fm_status fm_fit(fm_material **out, char **report_json, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options) {
    return guard("fm_fit", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need_handle(ctx, "ctx");
        need_handle(scan, "scan");
        need_options(options, "options");
        FitRun r = run_fit(ctx, scan, options);
        char *text = report_json ? copy_string(fitmat::report::fit_json(r.fit).dump(1)) : nullptr;
        auto m = std::make_unique<fm_material>();
        m->material = std::move(r.fit.material);
        track(m.get());
        *out = m.release();
        if (report_json) *report_json = text;
    });
}

fm_status fm_fit_folder(char **report_json, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options, const char *out_folder) {
    return guard("fm_fit_folder", [&] {
        if (report_json) *report_json = nullptr;
        need_handle(ctx, "ctx");
        need_handle(scan, "scan");
        need_options(options, "options");
        need(out_folder, "out_folder is NULL");
        const FitRun r = run_fit(ctx, scan, options);
        char *text = report_json ? copy_string(fitmat::report::fit_json(r.fit).dump(1)) : nullptr;
        try {
            fitmat::report::write_fit_folder(out_folder, r.fit, &r.diagnosis);
        } catch (...) {
            std::free(text);
            throw;
        }
        if (report_json) *report_json = text;
    });
}

fm_status fm_calibrate(char **result_json, fm_context *ctx, const fm_scan *panel) {
    return guard("fm_calibrate", [&] {
        need(result_json, "result_json is NULL");
        *result_json = nullptr;
        need_handle(ctx, "ctx");
        need_handle(panel, "panel");
        *result_json = copy_string(fitmat::report::calibration_json(fitmat::calibrate(panel->dataset, *ctx->engine)).dump(1));
    });
}

fm_status fm_dataset_set_radiometric_constant(const char *dataset, double k) {
    return guard("fm_dataset_set_radiometric_constant", [&] {
        need(dataset, "dataset is NULL");
        if (!(k > 0 && std::isfinite(k))) throw ArgError{"k must be positive and finite"};
        fitmat::write_radiometric_constant(dataset, k);
    });
}

fm_status fm_material_load(fm_material **out, const char *folder) {
    return guard("fm_material_load", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need(folder, "folder is NULL");
        auto m = std::make_unique<fm_material>();
        m->material = fitmat::read_material(folder);
        track(m.get());
        *out = m.release();
    });
}

fm_status fm_material_save(const fm_material *material, const char *folder) {
    return guard("fm_material_save", [&] {
        need_handle(material, "material");
        need(folder, "folder is NULL");
        fitmat::write_material(folder, material->material);
    });
}

fm_status fm_material_mdl(char **mdl_source, const fm_material *material) {
    return guard("fm_material_mdl", [&] {
        need(mdl_source, "mdl_source is NULL");
        need_handle(material, "material");
        *mdl_source = copy_string(fitmat::mdl_module(material->material));
    });
}

fm_status fm_base_problem_create(fm_base_problem **out, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options) {
    return guard("fm_base_problem_create", [&] {
        need(out, "out is NULL");
        *out = nullptr;
        need_handle(ctx, "ctx");
        need_handle(scan, "scan");
        need_options(options, "options");
        auto p = std::unique_ptr<fm_base_problem>(new fm_base_problem{ctx, fitmat::BaseProblem(scan->dataset, fit_options(options), *ctx->engine)});
        track(p.get());
        *out = p.release();
    });
}

void fm_base_problem_destroy(fm_base_problem *problem) {
    if (problem && untrack(problem)) delete problem;
}

fm_status fm_base_problem_shape(size_t *steps, int *n, int *step_limit, const fm_base_problem *problem) {
    return guard("fm_base_problem_shape", [&] {
        need_handle(problem, "problem");
        const fitmat::GridSet &g = problem->problem.reference();
        if (steps) *steps = size_t(g.steps());
        if (n) *n = g.spec.n;
        if (step_limit) *step_limit = g.step_limit;
    });
}

fm_status fm_base_problem_reference(double *power, const fm_base_problem *problem) {
    return guard("fm_base_problem_reference", [&] {
        need(power, "power is NULL");
        need_handle(problem, "problem");
        const fitmat::GridSet &g = problem->problem.reference();
        std::copy(g.power.begin(), g.power.end(), power);
    });
}

fm_status fm_base_problem_evaluate(double *rewards, float *power, fm_base_problem *problem, const fm_base *bases, size_t count) {
    return guard("fm_base_problem_evaluate", [&] {
        need_handle(problem, "problem");
        need_handle(problem->ctx, "the problem's ctx");
        need(count == 0 || (rewards && bases), "rewards and bases must not be NULL");
        std::vector<fitmat::BaseChoice> choices(count);
        for (size_t k = 0; k < count; ++k) choices[k] = {bases[k].glossy != 0, bases[k].value, bases[k].roughness};
        std::vector<float> sim;
        problem->problem.evaluate(choices, {rewards, count}, power ? &sim : nullptr);
        if (power) std::copy(sim.begin(), sim.end(), power);
    });
}

void fm_material_destroy(fm_material *material) {
    if (material && untrack(material)) delete material;
}

fm_status fm_material_grid(int *n, const fm_material *material) {
    return guard("fm_material_grid", [&] {
        need(n, "n is NULL");
        need_handle(material, "material");
        *n = material->material.grid;
    });
}

fm_status fm_material_name(const char **name, const fm_material *material) {
    return guard("fm_material_name", [&] {
        need(name, "name is NULL");
        need_handle(material, "material");
        *name = material->material.name.c_str();
    });
}

fm_status fm_material_evaluate(float *power_w, float *digits, fm_context *ctx, const fm_material *material, const float *u,
                               const float *v, const float *theta_deg, const float *range_m, size_t count) {
    return guard("fm_material_evaluate", [&] {
        need_handle(ctx, "ctx");
        need_handle(material, "material");
        need(count == 0 || (u && v && theta_deg && range_m), "u, v, theta_deg and range_m must not be NULL");
        if (count > fitmat::limits::max_beams_per_step)
            throw fitmat::Error(fitmat::ErrorKind::limit, "fm_material_evaluate: more than " +
                                                              std::to_string(fitmat::limits::max_beams_per_step) + " hits in one call");
        fitmat::evaluate_hits(*ctx->engine, material->material, u, v, theta_deg, range_m, count, power_w, digits, material->id);
    });
}

fm_status fm_simulate(size_t *returns, fm_context *ctx, const fm_material *material, const char *experiment_json,
                      const char *out_folder, const fm_simulate_options *options) {
    return guard("fm_simulate", [&] {
        need_handle(ctx, "ctx");
        need_handle(material, "material");
        need(experiment_json, "experiment_json is NULL");
        need(out_folder, "out_folder is NULL");
        need_options(options, "options");
        const fm_simulate_options so = versioned<fm_simulate_options>(options, FM_SIMULATE_OPTIONS_INIT);
        need(so.noise == 0 || so.noise == 1, "options.noise must be 0 or 1");
        need(!std::isnan(so.threshold_digits), "options.threshold_digits is NaN (< 0: every hit returns)");
        fitmat::Experiment e =
            fitmat::parse_experiment(experiment_json, so.experiment_name ? so.experiment_name : "<experiment_json>");
        fitmat::ScanOptions o;
        o.noise = so.noise == 1;
        o.seed = so.seed;
        if (so.threshold_digits >= 0) o.threshold_digits = so.threshold_digits;
        auto clouds = fitmat::scan_material(*ctx->engine, material->material, e, o);
        fitmat::write_dataset(out_folder, e, clouds);
        if (returns) {
            size_t n = 0;
            for (const auto &c : clouds) n += c.size();
            *returns = n;
        }
    });
}

fm_status fm_compare(char **comparison_json, const fm_material *material, const fm_scan *measured, const fm_scan *simulated) {
    return guard("fm_compare", [&] {
        need(comparison_json, "comparison_json is NULL");
        *comparison_json = nullptr;
        need_handle(material, "material");
        need_handle(measured, "measured");
        need_handle(simulated, "simulated");
        *comparison_json = copy_string(
            fitmat::report::comparison_json(material->material, fitmat::compare_scans(material->material, measured->dataset, simulated->dataset))
                .dump(1));
    });
}

fm_status fm_diagnose(char **findings_json, fm_context *ctx, const fm_scan *scan, const fm_diagnose_options *options) {
    return guard("fm_diagnose", [&] {
        need(findings_json, "findings_json is NULL");
        *findings_json = nullptr;
        need_handle(ctx, "ctx");
        need_handle(scan, "scan");
        need_options(options, "options");
        const fm_diagnose_options o = versioned<fm_diagnose_options>(options, FM_DIAGNOSE_OPTIONS_INIT);
        if (!fitmat::valid_grid_size(o.grid)) throw ArgError{"options.grid must be " + fitmat::grid_size_range()};
        if (auto e = fitmat::rules::folds(o.folds, false); !e.empty()) throw ArgError{"options.folds " + e};
        if (auto e = fitmat::rules::min_gain(o.min_gain); !e.empty()) throw ArgError{"options.min_gain " + e};
        fitmat::diagnose::Options d;
        d.grid = o.grid;
        d.folds = o.folds;
        d.min_gain = o.min_gain;
        for (const auto &name : split_names(o.effects))
            d.candidates.push_back(fitmat::diagnose::find_returns_effect(name) ? name : fitmat::diagnose::find_effect(name).name);
        for (const auto &name : split_names(o.families)) d.families.push_back(fitmat::bsdf_family(name).id);
        // At the K the scan's reflectances are relative to (diagnose/relative_scale.h).
        fitmat::diagnose::ScaledScan scaled = fitmat::diagnose::scale_scan(scan->dataset, d.grid, *ctx->engine, d.simulation, progress_of(ctx, ""));
        const auto r = fitmat::diagnose::diagnose(scaled, d, progress_of(ctx, ""));
        std::string text = fitmat::report::diagnosis_json(r).dump(1);
        if (o.report_folder) fitmat::report::write_diagnosis_report(o.report_folder, *scaled.problem, r);
        *findings_json = copy_string(text);
    });
}

fm_status fm_diagnose_effects(char **effects_json) {
    return guard("fm_diagnose_effects", [&] {
        need(effects_json, "effects_json is NULL");
        *effects_json = nullptr;
        const nlohmann::json list = fitmat::diagnose::effects_json();
        *effects_json = copy_string(list.dump());
    });
}

fm_status fm_batch_plan(char **items_json, const char *const *datasets, size_t count) {
    return guard("fm_batch_plan", [&] {
        need(items_json, "items_json is NULL");
        *items_json = nullptr;
        need(datasets || count == 0, "datasets is NULL");
        std::vector<std::filesystem::path> paths;
        for (size_t i = 0; i < count; ++i) {
            need(datasets[i], "a dataset path is NULL");
            paths.emplace_back(datasets[i]);
        }
        nlohmann::json items = nlohmann::json::array();
        for (const auto &it : fitmat::batch::plan(paths)) items.push_back({{"name", it.name}, {"dataset", it.dataset.string()}});
        *items_json = copy_string(items.dump());
    });
}

fm_status fm_batch_fit(char **outcome_json, fm_context *ctx, const char *dataset, const char *out_root, const char *name,
                       const fm_fit_options *options, int diagnose) {
    return guard("fm_batch_fit", [&] {
        need(outcome_json, "outcome_json is NULL");
        *outcome_json = nullptr;
        need_handle(ctx, "ctx");
        need(dataset && out_root && name, "dataset, out_root and name must not be NULL");
        need(*name && fitmat::file_stem(name) == name, "name must be a plain folder name ([A-Za-z0-9_-]), as fm_batch_plan gives");
        need_options(options, "options");
        fitmat::batch::Options o;
        bool correct = false;
        o.fit = fit_options(options, &correct);
        o.diagnose = diagnose != 0;
        o.correct = correct;
        std::atomic<bool> stop{false};
        auto r = fitmat::batch::fit_one({name, dataset}, out_root, o, *ctx->engine, progress_of(ctx, std::string(name) + ": ", &stop), &stop);
        cancel_requested = false;   // an interrupted fit is an outcome, not a failed call
        *outcome_json = copy_string(fitmat::batch::outcome_json(r).dump());
    });
}

fm_status fm_batch_index(const char *out_root, const char *outcomes_json) {
    return guard("fm_batch_index", [&] {
        need(out_root && outcomes_json, "out_root and outcomes_json must not be NULL");
        nlohmann::json j = nlohmann::json::parse(outcomes_json, nullptr, false);
        if (j.is_discarded() || !j.is_array()) throw fitmat::Error(fitmat::ErrorKind::bad_input, "outcomes_json: not a JSON array");
        std::vector<fitmat::batch::Outcome> outcomes;
        for (const auto &x : j) outcomes.push_back(fitmat::batch::outcome_from_json(x));
        fitmat::batch::write_index(out_root, outcomes);
    });
}

} // extern "C"
