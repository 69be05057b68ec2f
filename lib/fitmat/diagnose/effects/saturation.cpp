// saturation: readings clip at ceiling_digits, possibly below the datasheet's
// max_digits; detection still sees the true reading (fm/sensor.h).
#include <fitmat/diagnose/model.h>

#include <algorithm>

namespace fitmat::diagnose {

namespace {
constexpr int kMinPlateau = 5;   // returns on the highest digit that a clipping sensor leaves (below)
} // namespace

Effect saturation_effect() {
    Effect e;
    e.name = "saturation";
    e.meaning = "readings clip at a ceiling, possibly below the datasheet's max_digits";
    // The range's upper end is the datasheet's max_digits (range below); the declared one
    // is only its outer bound.
    e.parameters = {{"ceiling_digits", "digits", 0, 1e9, "the highest reading the sensor records"}};
    e.set = [](Model &m, std::span<const double> x) { m.ceiling_digits = x[0]; };
    e.get = [](const Model &m) { return std::vector<double>{m.ceiling_digits}; };
    e.correct = [](const Model &m, Corrections &c) {
        c.ceiling_digits = m.ceiling_digits;
        c.speckle_shift_digits = m.speckle_shift_digits;
    };
    e.active = [](const Model &m) { return m.ceiling_digits < m.datasheet_ceiling_digits - 1e-9; };
    // A sensor that clips at C records no reading above C: the ceiling lies at or above the
    // highest single reading, less half a digit (readings are whole digits). Without this a
    // ceiling inside the spread of the readings could stand in for a misfit of the cell means
    // (silica black, whose readings sit just above the threshold: studies/false_alarms.sh).
    // And every reading above C reads C, so a ceiling that clips leaves a plateau: many
    // returns on the highest digit. With fewer than kMinPlateau there, nothing was clipped
    // and the range closes at the datasheet's max_digits. Unclipped speckled readings put
    // 5 or more returns on their top digit in 0.1 % of scans (rounded normal samples of
    // 1e3-2e5 returns with synth's 5 % speckle, 11.6 digits, 1000 draws each:
    // studies/plateau_chance.py); a clipped scan puts hundreds there. Without the rule, a
    // ceiling at a scan's one brightest return absorbs whatever misfit the model has there.
    e.range = [](const Evidence &ev, const Parameter &p) {
        const double hi = std::min(p.hi, ev.datasheet_max_digits);
        if (ev.max_return_count < kMinPlateau) return std::pair<double, double>{hi, hi};
        return std::pair<double, double>{std::clamp(ev.max_return_digits - ev.half_reading, p.lo, hi), hi};
    };
    // A clipped sensor's brightest cell means sit at or just below the ceiling.
    e.starts = [](const Evidence &ev, const Model &) {
        std::vector<std::vector<double>> s;
        // Steps of the paper's law's digits (ln 1.00422 in ln P each), in this law's.
        const double unit = ev.paper_digit();
        for (double dc : {-5.0, 0.0, 5.0, 10.0, 20.0, 40.0, 80.0, 160.0, 320.0})
            s.push_back({std::min(ev.datasheet_max_digits, ev.max_digits + dc * unit)});
        return s;
    };
    return e;
}

} // namespace fitmat::diagnose
