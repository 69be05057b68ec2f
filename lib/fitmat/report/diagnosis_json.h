// diagnosis.json (schema fitmat-diagnosis/1, docs/schemas/diagnosis.schema.json) of a
// diagnosis's records, and its parts.
#pragma once

#include <fitmat/diagnose/diagnose.h>
#include <fitmat/diagnose/knife_edge.h>
#include <fitmat/diagnose/unexplained.h>

#include <nlohmann/json.hpp>

namespace fitmat::report {

nlohmann::json diagnosis_json(const diagnose::Diagnosis &diagnosis);
// "beam_width": the beam measured on the plate's edges, or why not.
nlohmann::json knife_edge_json(const diagnose::KnifeEdge &edge);
// "radiometric_constant": the K the model's reflectances are relative to, and how it was chosen.
nlohmann::json radiometric_json(const diagnose::RelativeScale &scale);
// One entry of "covariate_tests".
nlohmann::json covariate_json(const diagnose::CovariateTest &test);

} // namespace fitmat::report
