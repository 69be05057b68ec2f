// The reference experiment of the paper (section 4.1): a turntable sweep of holder angles
// 0, 1, ... degrees at 1 m with the FORMAT.md frames, the paper's raster and an 8 cm ROI.
#pragma once

#include <fitmat/scan/experiment.h>

namespace fitmat {

// M -> S for a holder angle: FORMAT.md's base pose (u -> -y, v -> +z, n -> -x, sample
// centre `range_m` ahead) turned by `angle_deg` about the vertical axis through the
// sample centre, or about the horizontal one (+u at angle 0) when `horizontal`.
glm::dmat4 turntable_pose(double angle_deg, double range_m = 1.0, bool horizontal = false);

// `steps` steps at 1 degree, 12 s apart, clouds steps/NNN.ply.
Experiment turntable_experiment(int steps = 90, double range_m = 1.0, bool horizontal = false);

} // namespace fitmat
