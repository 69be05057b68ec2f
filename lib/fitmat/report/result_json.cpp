#include <fitmat/report/result_json.h>

namespace fitmat::report {

nlohmann::json calibration_json(const Calibration &c) {
    return {{"schema", "fitmat-calibration/1"}, {"radiometric_constant", c.radiometric_constant}, {"uncertainty", c.uncertainty},
            {"units", "W m^2 sr"}, {"reference_reflectance", c.reference_reflectance}, {"steps_used", c.steps_used},
            {"values_used", c.values_used},
            {"method", "the panel simulated as a Lambertian of its reflectance with K = 1 under its own experiment (eqs. 2-3); K the "
                       "least-squares scale onto the measured grids within the step limit; 1 sigma by a bootstrap over whole steps"}};
}

nlohmann::json comparison_json(const Material &m, const GridMetrics &gm) {
    return {{"schema", "fitmat-comparison/1"}, {"grid", m.grid}, {"step_limit", gm.step_limit}, {"mre", gm.mean_mre},
            {"rmse_w", gm.mean_rmse}, {"mae_w", gm.mean_mae}, {"corrections", m.metadata.value("corrections", nlohmann::json::object())}};
}

} // namespace fitmat::report
