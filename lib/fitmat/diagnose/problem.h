// The diagnosis's data, noise model and objective. The reference grids of a
// scan, the noise of every value estimated from the data, and the score of any batch of
// models: the noise-weighted residuals of the grids' power and missing fraction, with
// each cell's albedo profiled out (its least-squares best for the steps fitted). A beam
// sees the cells' albedos interpolated bilinearly between their centres (problem.cpp).
#pragma once

#include <fitmat/diagnose/model.h>
#include <fitmat/grid/intensity_grid.h>
#include <fitmat/scan/dataset.h>

#include <cmath>
#include <atomic>
#include <map>
#include <memory>
#include <mutex>
#include <tuple>
#include <vector>

namespace fitmat::diagnose {

// The noise of the reference grids, estimated from the data alone.
//   within:   the returns' relative spread in a window (pooled median of power_spread)
//             scaled by 1/sqrt(effective returns of eq. 3's weights) for the cell's mean;
//   across:   the same prediction checked against the second difference of every cell's
//             power across neighbouring steps, d2 = p_k - (p_k-1 + p_k+1)/2, whose
//             variance is sigma_k^2 + (sigma_k-1^2 + sigma_k+1^2)/4; the median of
//             d2^2 / predicted variance over 0.455 (the median of chi^2 with one degree
//             of freedom) scales the prediction.
struct NoiseModel {
    double return_spread = 0;      // relative 1 sigma of one return in a window
    double step_scale = 1;         // the across-step calibration factor
    std::vector<double> sigma;     // per (step, cell), W; NaN where the power is not used
    // The range noise per step, m (NaN: the step has no range terms): 1.4826 times the
    // median absolute residual, along the ray, of the step's returns about their own
    // least-squares plane n = a + b u + c v in the nominal sample frame, so that neither
    // a wrong pose nor a range bias enters it.
    std::vector<double> range_sigma;
    double range_sigma_median = kNoValue;
};

// Every return enters the windows of up to four grid positions (two per axis, FORMAT.md),
// so the grid terms carry about a quarter as many independent values as there are terms.
// A return's range term is one independent value, so it weighs as much as four grid
// terms in the likelihood (Score::chi2, Score::n, and the paired test's terms).
constexpr double kTermsPerIndependentValue = 4;

// A plane n = a + b u + c v in a step's nominal sample frame (m), and the noise of the
// returns about it along their rays (m).
struct RangePlane {
    double a = 0, b = 0, c = 0, sigma = 0;
    // A point's distance from the plane along its ray, its distance along n over cos(theta).
    double along_ray(const glm::dvec3 &x, double cos_t) const { return std::abs(x.z - a - b * x.x - c * x.y) / cos_t; }
};

struct Score {
    double chi2_power = 0, chi2_missing = 0, chi2_range = 0;
    long n_power = 0, n_missing = 0, n_range = 0;
    double rel_sq = 0;             // sum of ((M - S) / M)^2 over the power terms
    std::vector<float> albedo;     // the profiled albedo per cell (absolute)
    // With keep_terms: every squared normalised residual, in an order that depends on the
    // steps scored alone (the same for every model), for paired comparisons.
    // A range term enters kTermsPerIndependentValue times (copies), so that the paired
    // test's n / 4 counts it once.
    std::vector<float> terms;
    // The likelihood's sum and count: -2 ln L = chi2() / (kTermsPerIndependentValue phi).
    double chi2() const { return chi2_power + chi2_missing + kTermsPerIndependentValue * chi2_range; }
    double n() const { return double(n_power + n_missing) + kTermsPerIndependentValue * double(n_range); }
    // Every term alike, for the reported RMS and gains.
    double chi2_terms() const { return chi2_power + chi2_missing + chi2_range; }
    long n_terms() const { return n_power + n_missing + n_range; }
    double rms() const { return n_terms() > 0 ? std::sqrt(chi2_terms() / double(n_terms())) : 0.0; }
    double rel_rmse() const { return n_power > 0 ? std::sqrt(rel_sq / double(n_power)) : 0.0; }
};

// The base value and factor table that put a per-cell albedo (n x n, row-major, v rows by
// u columns) into the engine: the value returned is the tint, the mean albedo clamped to
// [1e-6, 1] (libbsdf clamps a tint at 1); the factors the rest, on material cells of k x k
// to a grid cell, each the bilinear interpolation of the cells' albedos at its centre,
// held at the outer centres' values beyond them (MDL's texture lookup between texel
// centres, ../shared/MDL.md). So tint x factor is the field.
float albedo_field(const std::vector<float> &albedo, int n, int k, FactorTable &table);

class Problem {
public:
    // The dataset and the engine must outlive the problem: it reads the dataset's returns
    // in place (a copy would double the memory of a scan near the caps, docs/limits.md).
    Problem(const Dataset &dataset, int grid, Engine &engine, SimOptions simulation);

    // The reader's grids of the dataset, the mixed returns (mixed_beams) left out of their power.
    const GridSet &reference() const { return ref_; }
    // The dataset's experiment with the engine's exponential law as its sensor's
    // (Sensor::engine_sensor): every digit the diagnosis fits is in that law's digits.
    const Experiment &experiment() const { return experiment_; }
    // The sensor as the dataset gives it, for readings in its own digits.
    const Sensor &reading_sensor() const { return reading_sensor_; }
    const NoiseModel &noise() const { return noise_; }
    const Evidence &evidence() const { return evidence_; }
    // The dataset's returns per step, in the sample frame (for the sub-cell feature test).
    const std::vector<StepPoints> &returns() const { return returns_; }
    Engine &engine() { return engine_; }
    int cells() const { return ref_.cells(); }
    int steps() const { return ref_.steps(); }
    int step_limit() const { return ref_.step_limit; }
    long simulations() const { return simulations_; }
    // Whether independent evaluations may run on several threads at once (the engine's calls
    // may overlap); the geometry cache and the count of simulations are shared safely.
    bool concurrent() const { return engine_.concurrent(); }

    // Scores every model with `albedo` as its starting albedo: each is simulated (one
    // engine batch per geometry), then each cell's albedo is profiled on the steps where
    // fit_steps[k] is set, and the residuals are summed over the steps where
    // score_steps[k] is set (both every step when empty).
    std::vector<Score> evaluate(std::span<const Model> models, const std::vector<float> &albedo,
                                const std::vector<char> &fit_steps = {}, const std::vector<char> &score_steps = {},
                                bool keep_terms = false);
    // The model's sensor and geometry with a free angular shape in place of its BSDF:
    // a Lambertian base times one curve s(theta) shared by every cell, four values per
    // degree (360 texel rows, read as a measured_factor reads them, ../shared/MDL.md), times each
    // cell's albedo. Per fold f of `folds` (step k in fold k mod folds), s and the albedo
    // are fitted on the other steps under fold_models[f] (one model per fold, or one for
    // all) and scored on fold f's; the folds' terms are concatenated in fold order
    // (keep_terms), so that two models' results pair term by term. What a geometric or a
    // sensor effect gains here, no curve along the angle can give: its signature across
    // the plate (the incidence-angle map, the fold at normal incidence, the range terms,
    // a plateau at one reading whatever the cell's albedo).
    Score free_shape_heldout(std::span<const Model> fold_models, const std::vector<float> &albedo, int folds);
    // The same for one model, fold by fold: the free shape's score on the steps it was
    // fitted on (train) and on the fold's own (test, with its terms).
    struct ShapeFold { Score train, test; };
    std::vector<ShapeFold> free_shape_folds(const Model &model, const std::vector<float> &albedo, int folds);
    // The model's expected grids with this albedo.
    SimGrids simulate(const Model &model, const std::vector<float> &albedo);
    // The range terms' returns under the model's geometry: where each ray meets the nominal
    // plane (u, v in m), and its range residual (measured less the model's, less the step's
    // median, m).
    struct RangeResidual { float u, v, residual_m; };
    std::vector<RangeResidual> range_residuals(const Model &model);

private:
    Experiment experiment_;
    Sensor reading_sensor_;
    GridSet ref_;
    Engine &engine_;
    SimOptions simulation_;
    NoiseModel noise_;
    Evidence evidence_;
    const std::vector<StepPoints> &returns_;   // the dataset's
    // Per model geometry: its layout, and for the beams the reader counts in each window
    // (nominal_beam_), the cells their hits fall in under that geometry (-1: no return
    // within the ROI grown by a grid spacing, which the reader would count as missing), as
    // runs of consecutive beams in one cell (CSR over nominal_begin_'s windows): most of a
    // window's beams hit its own cell.
    struct Geometry {
        std::shared_ptr<Layout> layout;
        struct HitRun { std::int32_t cell, beams; };
        std::vector<HitRun> hit_runs;
        std::vector<std::uint32_t> run_begin;
        // Per return of range_x_, its range residual under this geometry, m, the step's
        // median residual taken off (a range bias per step).
        std::vector<float> range_residual;
        // Each one's range term, (residual / its step's range noise)^2 capped (score()),
        // and their sum per step, which every score of this geometry adds.
        std::vector<float> range_z2;
        std::vector<double> range_chi2_step;
    };
    // The returns that carry a range term, in S (from the nominal pose), by step (CSR),
    // and where their rays meet the nominal plane.
    std::vector<glm::vec3> range_x_;
    std::vector<glm::vec2> range_uv_;
    std::vector<std::uint32_t> range_begin_;
    std::map<std::tuple<double, double, double>, std::shared_ptr<const Geometry>> layouts_;
    std::vector<std::uint32_t> nominal_begin_;   // CSR over (step, cell)
    std::vector<std::int32_t> nominal_beam_;     // raster index
    std::vector<double> missing_;                // measured missing fraction of those beams, NaN: none
    // Per raster beam of step k, whether its echo is a mixed return, which every term
    // leaves out on both sides (the reference grids' power, the model's grids through its
    // layouts' left_out_beams, and the missing fractions): off the surface
    // (StepPoints::off_surface), or kept but further along its ray than kRangeOutlier of the
    // range noise from the plate's plane (plate_plane_) moved to the step's own offset along
    // n. A footprint that reaches past the plate's edge onto the holder behind it or the wall
    // beyond averages their ranges into its return's, and the return lands away from its
    // beam's window, where the model, which knows no mount, cannot put it.
    // A wide beam at grazing incidence moves whole columns of returns tens of mm out along u
    // and behind the plate; counted as missing, they look like a detection threshold. Left
    // in the model's grids, where the data has them elsewhere, they put the model's edge
    // column at grazing incidence below the data's, which reads as unexplained structure.
    // (Per step, they are simulation_.left_out_beams.)
    std::vector<char> mixed_beams(int k) const;

    // The plate's plane: the median of the range terms' steps' own planes (a pose error is
    // one rigid motion of the sample, the same plane at every step); sigma 0: none.
    RangePlane plate_plane_;
    // Held by its users while the cache may drop it for another thread's geometry.
    std::shared_ptr<const Geometry> geometry(const Model &model);
    Geometry build_geometry(const Model &model) const;
    std::vector<std::tuple<double, double, double>> order_;   // least recently built first
    std::mutex layouts_mutex_;
    std::atomic<long> simulations_{0};

    // Each cell's least-squares albedo scale over the fitted steps where the receiver is
    // linear, from its own window: one step towards the field's joint least squares (a
    // cell's albedo reaches its neighbours' windows too), which the fits' rounds repeat.
    std::vector<double> profile(const SimGrids &g, int p, const Model &m, const std::vector<char> &fit) const;
    // The model's reading of a cell it expects no return in, from its neighbours.
    double neighbour_power(const SimGrids &g, int p, int k, int c, const std::vector<double> &scale) const;
    void score(const SimGrids &g, int p, const Geometry &geo, const std::vector<double> &scale, const std::vector<char> &use,
               bool keep_terms, Score &out) const;
    bool nonlinear(const Model &m) const;
    // Per (step, cell), the power-weighted mean incidence angle of the window's rays under
    // the model's geometry, deg (NaN where it expects no return).
    std::vector<float> mean_incidence(const Model &m);
    // The free shape's first simulation (a flat s, the albedo as given), the same for every
    // fold; none beside a threshold, where each fold starts with a linear receiver's rounds.
    SimGrids free_shape_start(const Model &m, const std::vector<float> &albedo);
    // The free shape's fit on the steps `fit` and its score on `use` (free_shape_heldout),
    // from its first simulation.
    void free_shape_fold(const Model &m, const std::vector<float> &theta, const std::vector<float> &albedo, const SimGrids &first,
                         const std::vector<char> &fit, const std::vector<char> &use, Score &out, Score *train = nullptr);
    // The range terms' returns (range_x_, range_uv_) and noise (NoiseModel::range_sigma).
    void range_terms();
};

} // namespace fitmat::diagnose
