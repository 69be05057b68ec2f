// The beam's width measured where the plate ends (beam_divergence): the
// knife-edge method of beam profiling (ISO 11146-3's moving knife edge). A footprint that
// straddles the plate's edge returns the plate's power times the share of the beam on the
// plate plus the holder's behind it times the rest; as the holder turns, the footprints
// cross the edge at many offsets, and the shape of that crossing is the beam's profile,
// whatever the sample's texture. The grids cannot tell a wider beam from texture at the
// grid's spacing (docs/limits.md); the edge can. Readings clipped at a
// ceiling are censored readings there, and a side of the crossing whose beams were all lost
// under the detection threshold has its level tied to the other's, so the crossing is read
// beside either sensor effect too.
#pragma once

#include <fitmat/scan/dataset.h>

#include <glm/mat4x4.hpp>

#include <limits>
#include <string>
#include <vector>

namespace fitmat::diagnose {

struct KnifeEdgeSide {
    std::string axis;             // "u" or "v": the coordinate the edge is a constant of
    int side = 0;                 // +1: beyond the ROI's high end, -1: its low end
    double position_m = 0;        // the edge, m in M
    double contrast = 0;          // median |plate - beyond| / (plate + beyond) * 2 over its steps
    int steps = 0;                // steps with returns on both sides in its window
    long returns = 0;             // read, in its steps' windows
    long lost = 0, clipped = 0;   // beams there lost under the threshold, readings clipped at the ceiling (censored)
    double explained = 0;         // share of its windows' variance the edge explains
};

struct KnifeEdge {
    bool measured = false;
    std::string reason;                   // why not, where not measured
    std::vector<KnifeEdgeSide> edges;     // the edges used
    double datasheet_mrad = 0;
    double divergence_mrad = 0;           // 1/e^2 full angle, as beam_divergence's
    double lo_mrad = 0, hi_mrad = 0;      // 95% interval, block bootstrap over steps
    double offset_deg = 0, tilt_deg = 0;  // turntable offset and holder tilt fitted with it (nuisances), deg
    // Held-out (steps k-fold, interleaved) RMS relative residual of the edge windows'
    // returns (a censored one's -2 ln P sigma^2 in place of its square), with the datasheet's
    // beam and with the measured one; each held-out step keeps its own plate and beyond
    // levels (two numbers of that step), the edge and the beam come from the others.
    double heldout_rmse_datasheet = 0, heldout_rmse_measured = 0, gain = 0;
    long returns = 0;
    // The ceiling the clipped readings were censored at (digits), NaN where none.
    double ceiling_digits = std::numeric_limits<double>::quiet_NaN();
    // Where a step's side reads nothing (all lost or clipped), its level tied to the other's:
    // beyond over plate = ratio exp(ln_slope (angle - mean angle) / 45 deg), fitted.
    struct Tie { bool used = false; double ratio = 0, ln_slope = 0; } tie;
    // The crossing itself, for plots: the returns' mean share of the plate at the fit, in bins
    // of their offset beyond the edge in sigmas of the datasheet's footprint there.
    std::vector<double> profile_z, profile_share;
    // Wider than the datasheet: the interval's low end above kWiderThanDatasheet times it,
    // and the measured beam predicts held-out steps better.
    bool wider() const;
};

struct KnifeEdgeOptions {
    double angle_offset_deg = 0;          // the model's poses: turntable offset, deg
    double tilt_deg = 0;                  // and holder tilt about the sample's +u axis, deg
    bool fit_pose = true;                 // search both around them (nuisances)
    int folds = 5;
};

// 1.5: a beam within half of the datasheet's value again is taken as the datasheet's. A
// simulated footprint is a finite pattern of rays (the engine's 8, synth's 16, each a fixed
// seeded draw), and the spread of n of them along one axis has a relative standard error
// of 1 / sqrt(2 n): 18% at 16, 25% at 8. 1.5 is 2.8 of them at 16; and a datasheet's
// divergence is itself a nominal figure.
inline constexpr double kWiderThanDatasheet = 1.5;

KnifeEdge measure_knife_edge(const Experiment &experiment, const std::vector<StepPoints> &returns, const KnifeEdgeOptions &options = {});

} // namespace fitmat::diagnose
