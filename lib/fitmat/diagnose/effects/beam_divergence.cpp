// beam_divergence: the real beam is wider than the datasheet says. Its 1/e^2
// full angle is divergence_mrad; the engine's footprint is a fixed pattern of Gaussian
// sub-rays of sigma = divergence / 4 (lib/fitmat/engine/layout.cpp), each hitting the sample
// where it lands and taking that cell's albedo. A wider beam mixes neighbouring cells once
// the footprint, stretched by 1 / cos(theta) along the incidence plane, reaches a grid
// spacing, and at the ROI's edge mixes in the plate around it. It is measured on the plate's
// edges (knife_edge.h), never fitted to the grids (Selection::measure_beam), so it has no starts.
#include <fitmat/diagnose/model.h>

namespace fitmat::diagnose {

Effect beam_divergence_effect() {
    Effect e;
    e.name = "beam_divergence";
    e.meaning = "the beam is wider than the datasheet says: footprints mix neighbouring cells at grazing incidence";
    e.parameters = {{"divergence_mrad", "mrad", 0, 16, "1/e^2 full angle of the beam"}};
    e.geometric = true;
    e.set = [](Model &m, std::span<const double> x) { m.divergence_mrad = x[0]; };
    e.get = [](const Model &m) { return std::vector<double>{m.divergence_mrad}; };
    // Recorded, not applied to the factors (model/corrections.h).
    e.correct = [](const Model &m, Corrections &c) { c.measured_divergence_mrad = m.divergence_mrad; };
    e.active = [](const Model &m) { return m.divergence_mrad >= 0; };
    return e;
}

} // namespace fitmat::diagnose
