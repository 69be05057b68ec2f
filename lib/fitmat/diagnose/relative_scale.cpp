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

RelativeScale::Try fit_at(Problem &P, double scale) {
    PhysicalFitReport how;
    const PhysicalBase b = fit_physical_base(P, datasheet_model(P), PhysicalOptions{}, &how);
    RelativeScale::Try t;
    t.scale = scale;
    t.heldout_chi2 = how.two_lobes_kept ? how.heldout_chi2_with_two_lobes
                     : how.lobe_kept    ? how.heldout_chi2_with_lobe
                                        : how.heldout_chi2_without_lobe;
    t.at_bound = at_bound(b) || at_bound(how.with_lobe) || at_bound(how.without_lobe) || (how.two_lobes_tried && at_bound(how.with_two_lobes));
    return t;
}

std::string times(double s) {
    char b[48];
    std::snprintf(b, sizeof b, "%g-fold", s);
    return b;
}

} // namespace

ScaledScan scale_scan(const Dataset &d, int grid, Engine &engine, const SimOptions &simulation,
                      const std::function<void(const std::string &, double)> &progress) {
    ScaledScan out;
    out.problem = std::make_unique<Problem>(d, grid, engine, simulation);
    const auto t0 = std::chrono::steady_clock::now();   // the fits, not the grids the diagnosis needs anyway
    RelativeScale &rs = out.scale;
    rs.calibrated = d.experiment.sensor.radiometric_calibrated;
    rs.constant = d.experiment.sensor.radiometric_constant;
    if (rs.calibrated) return out;
    if (progress) progress("radiometric scale", 0);
    rs.tried.push_back(fit_at(*out.problem, 1));
    if (!rs.tried.back().at_bound) {
        rs.why = "the physical base stays within libbsdf's bound of 1 at the default K";
        rs.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        return out;
    }
    // While some weight sits at the bound, K rises; the K whose base predicts held-out steps
    // best is kept, where it gains kMinScaleGain over the default's.
    double best = rs.tried.front().heldout_chi2;
    for (double s = 4; s <= kMaxRelativeScale && rs.tried.back().at_bound; s *= 4) {
        auto scaled = std::make_unique<Dataset>(d);
        scaled->experiment.sensor.radiometric_constant *= s;
        auto P = std::make_unique<Problem>(*scaled, grid, engine, simulation);
        if (progress) progress("radiometric scale", std::log(s) / std::log(kMaxRelativeScale));
        rs.tried.push_back(fit_at(*P, s));
        const double chi2 = rs.tried.back().heldout_chi2;
        if (!(chi2 < best && chi2 < (1 - kMinScaleGain) * rs.tried.front().heldout_chi2)) continue;
        best = chi2;
        out.dataset = std::move(scaled);
        out.problem = std::move(P);
        rs.scale = s;
    }
    rs.constant = d.experiment.sensor.radiometric_constant * rs.scale;
    rs.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rs.why = rs.scale == 1 ? "the physical base sat at libbsdf's bound of 1 at the default K, and a larger K predicted held-out steps no better"
                           : "the physical base sat at libbsdf's bound of 1 at the default K; at K raised " + times(rs.scale) +
                                 " it predicts held-out steps better";
    return out;
}

} // namespace fitmat::diagnose
