#include <fitmat/fit/fit_scan.h>
#include <fitmat/diagnose/physical_base.h>

#include <algorithm>
#include <cstdio>
#include <memory>

namespace fitmat {

namespace {
std::string g4(double x) {
    char b[32];
    std::snprintf(b, sizeof b, "%.4g", x);
    return b;
}
} // namespace

FittedScan fit_scan(const Dataset &d, FitOptions f, bool run_diagnosis, bool correct, Engine &engine,
                    const std::function<void(const std::string &, double)> &progress) {
    auto say = [&](const std::string &prefix) {
        return [&progress, prefix](const std::string &s, double x) { if (progress) progress(prefix + s, x); };
    };
    FittedScan r;
    check_grid_against_beams(d.experiment, f.grid, d.folder);   // before minutes of diagnosis
    if (run_diagnosis) {
        r.diagnosis = diagnose::diagnose_for_fit(d, f.grid, engine, say("diagnose: "));
        if (correct) f.corrections = diagnose::corrections(r.diagnosis.diagnosis);
    }
    // The physical base fits the scan at the K its reflectances are relative to
    // (diagnose/relative_scale.h): the diagnosis's, chosen again under its corrections, or
    // chosen here without one. The paper's single base keeps the recorded K.
    const bool physical = f.base == BaseMode::physical;
    const SimOptions simulation = diagnose::Options::default_simulation();
    diagnose::PhysicalOptions po;
    po.classic_diffuse = f.classic_diffuse;
    po.folds = std::max(2, f.folds);
    diagnose::ScaledScan own;
    if (physical && !r.diagnosis.diagnosed()) own = diagnose::scale_scan(d, f.grid, engine, simulation, progress, po);
    const bool again = physical && r.diagnosis.diagnosed() && !f.corrections.effects.empty();
    if (again) own = diagnose::rescale_corrected(d, f.grid, engine, simulation, f.corrections, r.diagnosis.scaled, progress, po);
    // The scan and problem the fit reads: its own where it chose a K, else the diagnosis's;
    // the K's record, the diagnosis's tries and those under its corrections.
    const diagnose::ScaledScan &at = own.problem || !r.diagnosis.diagnosed() ? own : r.diagnosis.scaled;
    const diagnose::RelativeScale &scale = r.diagnosis.diagnosed() && !again ? r.diagnosis.diagnosis.radiometric : own.scale;
    const Dataset &scan = physical ? diagnose::scan_of(at, d) : d;
    if (physical) {
        // The sensor and geometry the physical model is fitted under: the diagnosis
        // baseline's (the datasheet's ceiling, the survivors' speckle bias), and the
        // corrections the fit applies. The K's choice fitted it so already where it ran
        // under those corrections (rescale_corrected's: the fit's; scale_scan's: none) and
        // these options.
        const auto &chosen = again || !r.diagnosis.diagnosed() ? own.fitted : r.diagnosis.scaled.fitted;
        if (chosen && chosen->options == po && (again || f.corrections.effects.empty())) {
            f.physical = chosen->base;
            f.physical_report = chosen->report;
        } else {
            diagnose::Model sensor = diagnose::datasheet_model(*at.problem);
            sensor.apply(f.corrections);
            if (progress) progress("physical base", 0);
            diagnose::PhysicalFitReport how;
            f.physical = diagnose::fit_physical_base(*at.problem, sensor, po, &how);
            f.physical_report = how;
        }
    }
    r.fit = fit_dataset(scan, f, engine, say(""));
    if (physical) r.fit.summary.radiometric = scale;
    if (physical && scale.scale > 1)
        r.fit.summary.warnings.push_back("no material reaches the scan's brightness within libbsdf's bound of 1 at the default "
                                         "radiometric constant: its reflectances are relative to K = " + g4(scale.constant) + " W m^2 sr, " +
                                         g4(scale.scale) + " times the default (fitmat calibrate measures the true K)");
    return r;
}

} // namespace fitmat
