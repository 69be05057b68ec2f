// The sub-cell feature test (effects/subcell_feature.cpp): structure smaller
// than a grid cell, which a per-cell albedo averages away, found in the returns.
#pragma once

#include <fitmat/diagnose/findings.h>
#include <fitmat/diagnose/problem.h>

#include <vector>

namespace fitmat::diagnose {

// Tests the returns against the model's expected grids (with its albedo), k-fold over
// steps for the held-out gain.
Subcell find_subcell_feature(Problem &problem, const Model &model, const std::vector<float> &albedo, int folds);

} // namespace fitmat::diagnose
