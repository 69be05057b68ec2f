// detection_threshold: returns below a threshold are lost. A reading d (digits,
// paper eq. 1 inverted) survives with probability Phi((d - threshold_digits) / noise_digits)
// (threshold noise and speckle together, 1 sigma in digits), so the survivors near it are
// biased high and the missing fraction follows the predicted power (fm/sensor.h).
#include <fitmat/diagnose/model.h>

namespace fitmat::diagnose {

Effect detection_threshold_effect() {
    Effect e;
    e.name = "detection_threshold";
    e.meaning = "returns below a threshold are lost: survivors near it are biased high, the missing fraction follows the predicted power";
    // The threshold's range ends at the datasheet's max_digits, the noise's is 1-80 digits of
    // the paper's law (0.0042-0.34 in ln P) in this law's digits (range below); the declared
    // ranges are only outer bounds.
    e.parameters = {{"threshold_digits", "digits", 0, 1e9, "the reading below which a return is lost"},
                    {"noise_digits", "digits", 0, 1e9, "1 sigma of the threshold's noise and the speckle"}};
    e.range = [](const Evidence &ev, const Parameter &p) {
        if (p.name == "threshold_digits") return std::pair<double, double>{0.0, ev.datasheet_max_digits};
        const double unit = ev.paper_digit();
        return std::pair<double, double>{1.0 * unit, 80.0 * unit};
    };
    e.set = [](Model &m, std::span<const double> x) {
        m.threshold_digits = x[0];
        m.noise_digits = x[1];
    };
    e.get = [](const Model &m) { return std::vector<double>{m.threshold_digits, m.noise_digits}; };
    e.correct = [](const Model &m, Corrections &c) {
        c.threshold_digits = m.threshold_digits;
        c.noise_digits = m.noise_digits;
        c.speckle_shift_digits = m.speckle_shift_digits;
    };
    e.active = [](const Model &m) { return m.has_threshold(); };
    // The dimmest surviving cell means sit just above the threshold.
    e.starts = [](const Evidence &ev, const Model &) {
        std::vector<std::vector<double>> s;
        const double unit = ev.paper_digit();   // a digit of the paper's law, in this law's
        for (double dt = -250; dt <= 50; dt += 37.5)
            for (double n : {6.0, 15.0, 30.0}) s.push_back({std::max(0.0, ev.min_digits + dt * unit), n * unit});
        return s;
    };
    return e;
}

} // namespace fitmat::diagnose
