#include <fitmat/diagnose/relative_scale.h>
#include <fitmat/diagnose/diagnose.h>
#include <fitmat/diagnose/physical_base.h>

#include <chrono>
#include <cmath>
#include <cstdio>

namespace fitmat::diagnose {

namespace {

// libbsdf clamps each tint at 1 (../shared/MDL.md): a body or lobe held there cannot take
// the share of the shape it needs. Weights that sum past 1 are not: the export scales a
// cell's mix down as a whole (normalized_mix) and its factors take the scale, the shape kept.
bool at_bound(const PhysicalBase &b) {
    constexpr double kBound = 0.999;
    return b.value >= kBound || (b.lobe_family != kernel::FM_NO_LOBE && (b.lobe_weight >= kBound || b.lobe2_weight >= kBound));
}

RelativeScale::Try fit_at(Problem &P, double scale, const Corrections *corrections, const PhysicalOptions &options, ScaledScan::Fitted &fitted) {
    Model sensor = datasheet_model(P);
    if (corrections) sensor.apply(*corrections);
    PhysicalFitReport &how = fitted.report;
    fitted.options = options;
    const PhysicalBase b = fitted.base = fit_physical_base(P, sensor, options, &how);
    RelativeScale::Try t;
    t.scale = scale;
    t.heldout_chi2 = how.two_lobes_kept ? how.heldout_chi2_with_two_lobes
                     : how.lobe_kept    ? how.heldout_chi2_with_lobe
                                        : how.heldout_chi2_without_lobe;
    t.at_bound = at_bound(b) || at_bound(how.with_lobe) || at_bound(how.without_lobe) || (how.two_lobes_tried && at_bound(how.with_two_lobes));
    t.corrected = corrections != nullptr;
    return t;
}

enum class Raised { no, better, unbound };

std::string times(double s) {
    char b[48];
    std::snprintf(b, sizeof b, "%g-fold", s);
    return b;
}

// While the last try sits at the bound, K rises fourfold from its scale. Kept in `out`: the K
// whose base predicts held-out steps best, where it gains kMinScaleGain over the reference
// try's; failing that, the first K at which no tint sits at the bound, where it predicts
// held-out steps as well (within kMinScaleGain): where the shape does not depend on K (no lobe
// kept) held-out scores tie, and a base clamped at 1 would leave its factors to pass float's
// cap. Returns how it chose.
// `out.fitted` holds the reference try's fit on entry, and the kept K's on return.
Raised raise(const Dataset &d, int grid, Engine &engine, const SimOptions &simulation, const Corrections *corrections,
             const PhysicalOptions &options, const RelativeScale::Try reference, ScaledScan &out,
             const std::function<void(const std::string &, double)> &progress) {
    RelativeScale &rs = out.scale;
    double best = reference.heldout_chi2;
    Raised how = Raised::no;
    std::unique_ptr<Dataset> last_scan;
    std::unique_ptr<Problem> last_problem;
    ScaledScan::Fitted last_fitted;
    for (double s = 4 * reference.scale; s <= kMaxRelativeScale && rs.tried.back().at_bound; s *= 4) {
        auto scaled = std::make_unique<Dataset>(d);
        scaled->experiment.sensor.radiometric_constant *= s;
        auto P = std::make_unique<Problem>(*scaled, grid, engine, simulation);
        if (progress) progress("radiometric scale", std::log(s) / std::log(kMaxRelativeScale));
        ScaledScan::Fitted fitted;
        rs.tried.push_back(fit_at(*P, s, corrections, options, fitted));
        const double chi2 = rs.tried.back().heldout_chi2;
        if (!(chi2 < best && chi2 < (1 - kMinScaleGain) * reference.heldout_chi2)) {
            last_scan = std::move(scaled);
            last_problem = std::move(P);
            last_fitted = std::move(fitted);
            continue;
        }
        best = chi2;
        out.dataset = std::move(scaled);
        out.problem = std::move(P);
        out.fitted = std::move(fitted);
        rs.scale = s;
        how = Raised::better;
    }
    const RelativeScale::Try &last = rs.tried.back();
    if (how == Raised::no && last_problem && !last.at_bound && last.heldout_chi2 <= (1 + kMinScaleGain) * reference.heldout_chi2) {
        out.dataset = std::move(last_scan);
        out.problem = std::move(last_problem);
        out.fitted = std::move(last_fitted);
        rs.scale = last.scale;
        how = Raised::unbound;
    }
    rs.constant = d.experiment.sensor.radiometric_constant * rs.scale;
    return how;
}

std::string raised_why(Raised how, double scale) {
    if (how == Raised::better) return "at K raised " + times(scale) + " it predicts held-out steps better";
    if (how == Raised::unbound) return "at K raised " + times(scale) + " no tint sits at the bound and it predicts held-out steps as well";
    return "a larger K predicted held-out steps no better and every one that did as well kept a tint at the bound";
}

double since(std::chrono::steady_clock::time_point t0) { return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); }

} // namespace

ScaledScan scale_scan(const Dataset &d, int grid, Engine &engine, const SimOptions &simulation,
                      const std::function<void(const std::string &, double)> &progress, const PhysicalOptions &physical) {
    ScaledScan out;
    out.problem = std::make_unique<Problem>(d, grid, engine, simulation);
    const auto t0 = std::chrono::steady_clock::now();   // the fits, not the grids the diagnosis needs anyway
    RelativeScale &rs = out.scale;
    rs.calibrated = d.experiment.sensor.radiometric_calibrated;
    rs.constant = d.experiment.sensor.radiometric_constant;
    if (rs.calibrated) return out;
    if (progress) progress("radiometric scale", 0);
    out.fitted.emplace();
    rs.tried.push_back(fit_at(*out.problem, 1, nullptr, physical, *out.fitted));
    if (!rs.tried.back().at_bound) {
        rs.why = "the physical base stays within libbsdf's bound of 1 at the default K";
        rs.seconds = since(t0);
        return out;
    }
    const Raised how = raise(d, grid, engine, simulation, nullptr, physical, rs.tried.front(), out, progress);
    rs.seconds = since(t0);
    rs.why = "the physical base sat at libbsdf's bound of 1 at the default K; " + raised_why(how, rs.scale);
    return out;
}

ScaledScan rescale_corrected(const Dataset &d, int grid, Engine &engine, const SimOptions &simulation, const Corrections &corrections,
                             const ScaledScan &from, const std::function<void(const std::string &, double)> &progress,
                             const PhysicalOptions &physical) {
    ScaledScan out;
    out.scale = from.scale;
    RelativeScale &rs = out.scale;
    if (rs.calibrated || corrections.effects.empty()) return out;
    const auto t0 = std::chrono::steady_clock::now();
    if (progress) progress("radiometric scale under the corrections", 0);
    out.fitted.emplace();
    rs.tried.push_back(fit_at(*from.problem, rs.scale, &corrections, physical, *out.fitted));
    const RelativeScale::Try reference = rs.tried.back();
    if (!reference.at_bound) {
        rs.why += "; under the diagnosis's corrections the base stays within the bound";
    } else {
        const Raised how = raise(d, grid, engine, simulation, &corrections, physical, reference, out, progress);
        rs.why += "; under the diagnosis's corrections the base sat at the bound again, and " + raised_why(how, rs.scale);
    }
    rs.seconds += since(t0);
    return out;
}

} // namespace fitmat::diagnose
