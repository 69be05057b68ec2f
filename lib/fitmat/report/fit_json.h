// fit.json (schema fitmat-fit/1, docs/schemas/fit.schema.json) of a fit's summary.
#pragma once

#include <fitmat/fit/fit.h>

#include <nlohmann/json.hpp>

namespace fitmat::report {

nlohmann::json fit_json(const FitResult &fit);

} // namespace fitmat::report
