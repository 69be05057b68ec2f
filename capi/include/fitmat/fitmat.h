/* fitmat C API: LiDAR scans of material samples into simulated (MDL) materials.
 *
 * The one interface that sensor simulators embed, that the Python bindings wrap and
 * that the fitmat CLI is built on. Strict C99.
 *
 * Conventions
 * - Every function returns an fm_status: FM_OK (0) or a negative code below. On failure
 *   fm_last_error() says what went wrong, in one line naming the file or argument at
 *   fault; out-parameters are then left untouched (handles are set to NULL).
 * - Out-parameters come first. Handles are opaque; each has a create/destroy pair and
 *   destroy(NULL) does nothing. Destroying a handle twice is undefined, but a destroyed
 *   handle passed to any call is reported as FM_ERR_INVALID_ARGUMENT where the library
 *   can still tell (it keeps a tag in every live handle).
 * - Option structs are versioned: set struct_size (the _INIT macros do) so that a newer
 *   library accepts an older caller's struct.
 * - The library never prints and never exits, and no C++ exception crosses this boundary.
 *   Progress and log lines go to the callback a context was created with.
 *
 * Ownership: strings and arrays returned by the library are owned by the caller and are
 * released with fm_free(); handles are released with their destroy function. Arrays
 * passed in stay owned by the caller and are copied where the library keeps them.
 *
 * Threads: calls on different contexts, and on handles made from different contexts, may
 * run concurrently. A context and everything made from it are used by one thread at a
 * time. fm_version*, fm_last_error (per thread) and fm_free are thread-safe. */
#ifndef FITMAT_FITMAT_H
#define FITMAT_FITMAT_H

#include <stddef.h>
#include <stdint.h>

#if defined(_WIN32)
#define FM_API __declspec(dllexport)
#elif defined(__GNUC__)
#define FM_API __attribute__((visibility("default")))
#else
#define FM_API
#endif

#ifdef __cplusplus
extern "C" {
#endif

/* Version this header belongs to; fm_version() gives the library's. */
#define FM_VERSION_MAJOR 0
#define FM_VERSION_MINOR 1
#define FM_VERSION_PATCH 0

/* Status codes. Their values are pinned. */
typedef enum fm_status {
    FM_OK = 0,
    FM_ERR_INVALID_ARGUMENT = -1, /* NULL where a value is needed, a wrong size, a dead handle */
    FM_ERR_BAD_INPUT = -2,        /* a file or an in-memory scan the library cannot accept */
    FM_ERR_IO = -3,               /* reading or writing failed */
    FM_ERR_LIMIT = -4,            /* a documented cap was passed (docs/limits.md) */
    FM_ERR_DEVICE = -5,           /* no usable Vulkan device, or the device failed */
    FM_ERR_OUT_OF_MEMORY = -6,
    FM_ERR_INTERNAL = -7,         /* a bug: please report it with fm_last_error() */
    FM_ERR_CANCELLED = -8         /* the progress callback asked the call to stop; it wrote nothing */
} fm_status;

/* Library version at run time. Any out-parameter may be NULL. */
FM_API void fm_version(int *major, int *minor, int *patch);
FM_API const char *fm_version_string(void);

/* The calling thread's last error message, "" when the last call succeeded. Valid until
 * the thread's next fitmat call. */
FM_API const char *fm_last_error(void);

/* Releases a string or array the library returned. fm_free(NULL) does nothing. */
FM_API void fm_free(void *p);

/* ---------------------------------------------------------------------------- */
/* Context: the compute device and the log callback.                            */

typedef struct fm_context fm_context;

typedef enum fm_backend { FM_BACKEND_AUTO = 0, FM_BACKEND_CPU = 1, FM_BACKEND_VULKAN = 2 } fm_backend;

/* level: 0 progress, 1 info, 2 warning. `message` is valid during the call only. */
typedef void (*fm_log_fn)(void *user, int level, const char *message);

/* Progress of the long calls (fm_fit, fm_fit_folder, fm_diagnose, fm_batch_fit): the stage
 * in words and the share of it done, 0..1, called on the calling thread as the work goes on.
 * Return 0 to go on, nonzero to stop: the call ends at its next progress point with
 * FM_ERR_CANCELLED (fm_batch_fit: FM_OK and the outcome "interrupted") and writes nothing.
 * `stage` is valid during the call only. */
typedef int (*fm_progress_fn)(void *user, const char *stage, double fraction);

typedef struct fm_context_options {
    uint32_t struct_size;
    fm_backend backend;   /* AUTO: a hardware GPU if there is one, else the faster of cpu and lavapipe */
    int device_index;     /* VULKAN: the physical device, -1 for the first */
    fm_log_fn log;        /* may be NULL */
    void *log_user;
    fm_progress_fn progress; /* may be NULL */
    void *progress_user;
} fm_context_options;
#define FM_CONTEXT_OPTIONS_INIT {sizeof(fm_context_options), FM_BACKEND_AUTO, -1, NULL, NULL, NULL, NULL}

/* `options` may be NULL (FM_CONTEXT_OPTIONS_INIT). */
FM_API fm_status fm_context_create(fm_context **out, const fm_context_options *options);
FM_API void fm_context_destroy(fm_context *ctx);
/* The backend in use ("cpu" or "vulkan") and the device, in words. Valid while ctx lives. */
FM_API fm_status fm_context_device(const char **backend, const char **device, const fm_context *ctx);

/* ---------------------------------------------------------------------------- */
/* Scans: a fitmat-scan/1 dataset, from a folder or from memory.                */

typedef struct fm_scan fm_scan;

/* One step's returns in the sensor frame S (FORMAT.md): x, y, z in m and the raw
 * reading in digits, `count` points of 4 floats each, interleaved. */
typedef struct fm_step_points {
    const float *xyzd;
    size_t count;
} fm_step_points;

FM_API fm_status fm_scan_open(fm_scan **out, fm_context *ctx, const char *folder);
/* `experiment_json` is the text of an experiment.json (FORMAT.md: sensor and raster,
 * ROI, and per step its angle, time and pose; the steps' "cloud" names are not read).
 * `steps` has one entry per step of it. */
FM_API fm_status fm_scan_from_memory(fm_scan **out, fm_context *ctx, const char *experiment_json, const fm_step_points *steps,
                                     size_t step_count);
FM_API void fm_scan_destroy(fm_scan *scan);
FM_API fm_status fm_scan_steps(size_t *steps, const fm_scan *scan);
/* The sample's name (experiment.json's "material"). Valid while scan lives. */
FM_API fm_status fm_scan_material(const char **name, const fm_scan *scan);

/* Intensity grids (paper section 4.1, eqs. 2-3) of n x n positions, each array
 * [steps][n][n] row-major with row i along +v: power in W, incidence angle in degrees,
 * missing fraction (NaN where nothing is defined) and returns per window. */
typedef struct fm_grids {
    size_t steps, n;
    double *power, *theta_deg, *missing_fraction;
    int32_t *hits;
    double *angle_deg; /* per step */
    int step_limit;    /* steps from this one on are ignored by every metric */
} fm_grids;

/* Caller-provided buffers: set steps and n to the scan's step count and the grid size,
 * and every pointer to an array of steps * n * n (angle_deg: steps) elements; a pointer
 * may be NULL to skip that array. Library-owned: pass `owned` = 1 and the library
 * allocates every array, to be released with fm_grids_release(). */
FM_API fm_status fm_scan_grids(fm_grids *grids, const fm_scan *scan, int n, int owned);
FM_API void fm_grids_release(fm_grids *grids);
/* The same grids as the JSON `fitmat grids --json` writes ({"grid", "step_limit", "steps":
 * [{"angle_deg", "time_s", "power", "theta_deg", "hits", "missing_fraction",
 * "roi_missing_fraction"}]}, null for no value), released with fm_free(). */
FM_API fm_status fm_scan_grids_json(char **grids_json, const fm_scan *scan, int n);
/* Writes heat maps and curves of the grids as PNG into `folder` (atomically, replaced whole). */
FM_API fm_status fm_scan_grid_figures(const fm_scan *scan, int n, const char *folder);

/* ---------------------------------------------------------------------------- */
/* Materials: base BSDF times per-cell, per-degree measured factors.            */

typedef struct fm_material fm_material;

typedef enum fm_encoding { FM_ENCODING_FLOAT = 0, FM_ENCODING_U8 = 1, FM_ENCODING_U16 = 2 } fm_encoding;

typedef struct fm_fit_options {
    uint32_t struct_size;
    int grid;                /* N, 1..64 */
    fm_encoding encoding;
    const char *optimizer;   /* "neldermead", "sbplx", "bobyqa", "cobyla", "direct", "crs2"; NULL: neldermead */
    int folds;               /* k-fold over steps for the held-out error, 0: skip */
    double smoothing_deg;    /* Gaussian smoothing of the factor curves; < 0: the held-out best */
    int correct;             /* 1: diagnose first and fit under the sensor and geometry corrections
                                found, as `fitmat fit` does (a minute or more); 0: not (the default here) */
    const char *glossy;      /* the glossy base family: "simple_glossy", "ggx", "beckmann"; NULL: simple_glossy */
    int classic_diffuse;     /* 1: fit for MDL SDKs up to 2024.0 (classic Oren-Nayar); 0: fujii (2024.1+) */
    int single_base;         /* 1: the paper's base, one family's (value, roughness); 0 (the default): the
                                sample's physical model (a body, GGX lobes where the data needs them, the
                                per-cell albedo in the mix weights), the factors its residual */
} fm_fit_options;
#define FM_FIT_OPTIONS_INIT {sizeof(fm_fit_options), 16, FM_ENCODING_FLOAT, NULL, 5, 0.0, 0, NULL, 0, 0}

/* Fits a material to the scan (paper sections 4.2-4.3), with options.correct under the
 * corrections of a diagnosis first. `report_json` (may be NULL) receives fit.json's text,
 * to be released with fm_free(). */
FM_API fm_status fm_fit(fm_material **out, char **report_json, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options);
/* Fits as fm_fit and writes what `fitmat fit` writes to `out_folder` (atomically, replaced
 * whole): the material folder of fm_material_save, fit.json, report.html and, with
 * options.correct, diagnosis.json and diagnosis/report.html. `report_json` as fm_fit's. */
FM_API fm_status fm_fit_folder(char **report_json, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options,
                               const char *out_folder);
/* The radiometric constant K of P = K f cos(theta) / R^2 (W m^2 sr) from a scan of a Lambertian
 * calibration panel (sample.reference_reflectance). `result_json` receives
 * {"radiometric_constant", "uncertainty" (1 sigma), "units", "reference_reflectance",
 * "steps_used", "values_used", "method"}, to be released with fm_free(). FM_ERR_BAD_INPUT
 * when the scan is no panel or has no usable value. */
FM_API fm_status fm_calibrate(char **result_json, fm_context *ctx, const fm_scan *panel);
/* Writes `k` into the dataset's experiment.json as sensor.radiometric_constant, keeping every
 * other key, atomically (replaced whole or not at all). */
FM_API fm_status fm_dataset_set_radiometric_constant(const char *dataset, double k);

/* The paper's choice of base parameters (section 4.3) as a function, for agents and
 * optimizers that drive it from outside: the reward of any base, 1 / mean RMSE (1/W) of
 * the material that base makes under options.encoding, exactly as `fitmat fit`'s grid
 * search scores it. Uses options.grid, encoding, glossy and classic_diffuse. `ctx` must
 * outlive the problem; a problem is used by one thread at a time. */
typedef struct fm_base_problem fm_base_problem;

typedef struct fm_base {
    int glossy;       /* 1: options.glossy's family; 0: the diffuse one */
    double value;     /* tint, [0, 1] */
    double roughness; /* [0, 1] */
} fm_base;

FM_API fm_status fm_base_problem_create(fm_base_problem **out, fm_context *ctx, const fm_scan *scan, const fm_fit_options *options);
FM_API void fm_base_problem_destroy(fm_base_problem *problem);
/* The grids' size: steps, n (n x n positions) and the step limit (steps from it on count
 * in no reward). */
FM_API fm_status fm_base_problem_shape(size_t *steps, int *n, int *step_limit, const fm_base_problem *problem);
/* The reference power, [steps][n][n] W, NaN where the scan has no value (as fm_scan_grids). */
FM_API fm_status fm_base_problem_reference(double *power, const fm_base_problem *problem);
/* rewards[k] of bases[k], in one batch. `power` (may be NULL): each base's simulated grids
 * before the factors, [count][steps][n][n] floats, W, NaN where no return is expected.
 * FM_ERR_BAD_INPUT for a value or roughness outside [0, 1]. */
FM_API fm_status fm_base_problem_evaluate(double *rewards, float *power, fm_base_problem *problem, const fm_base *bases,
                                          size_t count);

/* A material folder written by fm_material_save or `fitmat fit`. */
FM_API fm_status fm_material_load(fm_material **out, const char *folder);
/* Writes the folder atomically: <name>.mdl, textures/, material.json. */
FM_API fm_status fm_material_save(const fm_material *material, const char *folder);
/* The MDL module's source text, to be released with fm_free(). */
FM_API fm_status fm_material_mdl(char **mdl_source, const fm_material *material);
FM_API void fm_material_destroy(fm_material *material);
FM_API fm_status fm_material_grid(int *n, const fm_material *material);
/* The material's MDL name. Valid while material lives. */
FM_API fm_status fm_material_name(const char **name, const fm_material *material);

/* The per-frame call of an embedding simulator: the material's expected return for each
 * of `count` hits. Per hit: texture coordinates u, v in [0, 1] (the material's cells over
 * its ROI), incidence angle in degrees and range in m. Out: received power in W,
 * P = K f cos(theta) / R^2 (K the radiometric constant of the scan the material was
 * fitted on, f the BSDF value in retro-reflection times the measured factor, MDL.md's
 * bilinear lookup), and the reading in digits (paper eq. 1 inverted, clipped to
 * 0..max_digits). Either output may be NULL. It runs on the context's device: a
 * "vulkan" context (or "auto" that chose one) dispatches shaders/evaluate.comp, whose float
 * power agrees with the CPU path's to 1e-5 relative, and the device keeps the factor table of
 * the last material evaluated for the next call on it; a "cpu" context uses the CPU threads. */
FM_API fm_status fm_material_evaluate(float *power_w, float *digits, fm_context *ctx, const fm_material *material, const float *u,
                                      const float *v, const float *theta_deg, const float *range_m, size_t count);

typedef struct fm_simulate_options {
    uint32_t struct_size;
    int noise;                   /* 0: each return carries its expected value; 1: speckle and range noise */
    uint64_t seed;               /* for noise */
    double threshold_digits;     /* detection threshold in digits; < 0: every hit returns */
    const char *experiment_name; /* names experiment_json in error messages (its path); NULL: "<experiment_json>" */
} fm_simulate_options;
#define FM_SIMULATE_OPTIONS_INIT {sizeof(fm_simulate_options), 0, 1, -1.0, NULL}

/* Scans the material under `experiment_json`'s poses, raster and sensor and writes a
 * fitmat-scan/1 dataset to `out_folder` (atomically). An experiment without a calibrated
 * sensor.radiometric_constant is scanned at the K the material's reflectances are relative to. `returns` (may be NULL) receives the
 * number of returns written over all steps. `options` may be NULL (FM_SIMULATE_OPTIONS_INIT). */
FM_API fm_status fm_simulate(size_t *returns, fm_context *ctx, const fm_material *material, const char *experiment_json,
                             const char *out_folder, const fm_simulate_options *options);
/* How well a material's simulation predicts a measured scan of the same experiment: both
 * gridded alike (eqs. 2-3, the material's grid) and compared over the measured scan's step
 * limit. JSON {"grid", "step_limit", "mre", "rmse_w" (W), "mae_w" (W), "corrections" (the
 * material's)}, released with fm_free(). */
FM_API fm_status fm_compare(char **comparison_json, const fm_material *material, const fm_scan *measured, const fm_scan *simulated);

/* ---------------------------------------------------------------------------- */
/* Diagnosis: what the simulation gets wrong, named (docs/method.md).  */

typedef struct fm_diagnose_options {
    uint32_t struct_size;
    int grid;
    int folds;
    const char *effects;       /* comma-separated candidate effects to try; NULL: all */
    const char *families;      /* comma-separated base families the baseline tries; NULL: all five */
    double min_gain;           /* smallest held-out gain a finding needs, 0..1 */
    const char *report_folder; /* where to write report.html with residual plots (replaced whole); NULL: none */
} fm_diagnose_options;
#define FM_DIAGNOSE_OPTIONS_INIT {sizeof(fm_diagnose_options), 16, 5, NULL, NULL, 0.0, NULL}

/* The findings as the JSON `fitmat diagnose --json` writes, released with fm_free(). */
FM_API fm_status fm_diagnose(char **findings_json, fm_context *ctx, const fm_scan *scan, const fm_diagnose_options *options);
/* The candidate effects fm_diagnose knows: a JSON array of {"name", "meaning",
 * "parameters": [{"name", "unit"}]}, released with fm_free(). */
FM_API fm_status fm_diagnose_effects(char **effects_json);

/* ---------------------------------------------------------------------------- */
/* Batch fitting: what `fitmat batch` runs (docs/cli.md). A cluster   */
/* runs fm_batch_fit once per dataset, on any worker, and fm_batch_index once.   */

/* The output folder names of `count` dataset folders, as `fitmat batch` names them:
 * a JSON array of {"name", "dataset"} in the given order, released with fm_free(). */
FM_API fm_status fm_batch_plan(char **items_json, const char *const *datasets, size_t count);
/* Fits `dataset` into out_root/name (the material folder of `fitmat fit` plus report,
 * thumbnail, diagnosis when `diagnose` is nonzero, fitted under its corrections when
 * options->correct is also nonzero, and batch.json), unless its
 * batch.json records the same input hash. `outcome_json` receives {"name", "dataset",
 * "status" ("fitted", "skipped" or "failed"), "error", "seconds"}, released with
 * fm_free(). A dataset that cannot be fitted is an outcome, not an error: the call
 * returns FM_OK with status "failed". Safe to call from several threads with separate
 * contexts, on separate names. */
FM_API fm_status fm_batch_fit(char **outcome_json, fm_context *ctx, const char *dataset, const char *out_root, const char *name,
                              const fm_fit_options *options, int diagnose);
/* Writes out_root/index.html and out_root/summary.csv from a JSON array of the outcomes
 * fm_batch_fit returned, one row each in that order. */
FM_API fm_status fm_batch_index(const char *out_root, const char *outcomes_json);

#ifdef __cplusplus
}
#endif

#endif /* FITMAT_FITMAT_H */
