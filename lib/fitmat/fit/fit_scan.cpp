#include <fitmat/fit/fit_scan.h>
#include <fitmat/diagnose/physical_base.h>

#include <algorithm>
#include <memory>

namespace fitmat {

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
    if (f.base == BaseMode::physical) {
        using diagnose::Problem;
        std::unique_ptr<Problem> own;
        if (!r.diagnosis.problem) own = std::make_unique<Problem>(d, f.grid, engine, diagnose::Options::default_simulation());
        Problem &P = r.diagnosis.problem ? *r.diagnosis.problem : *own;
        // The sensor and geometry the physical model is fitted under: the diagnosis
        // baseline's (the datasheet's ceiling, the survivors' speckle bias), and the
        // corrections the fit applies.
        diagnose::Model sensor = diagnose::datasheet_model(P);
        sensor.apply(f.corrections);
        if (progress) progress("physical base", 0);
        diagnose::PhysicalOptions po;
        po.classic_diffuse = f.classic_diffuse;
        po.folds = std::max(2, f.folds);
        diagnose::PhysicalFitReport how;
        f.physical = diagnose::fit_physical_base(P, sensor, po, &how);
        f.physical_report = how;
    }
    r.fit = fit_dataset(d, f, engine, say(""));
    return r;
}

} // namespace fitmat
