// holder_tilt: the sample is tilted about its own +u axis by tilt_deg
// (right-hand rule), applied in the sample frame M before the nominal pose.
#include <fitmat/diagnose/model.h>

namespace fitmat::diagnose {

Effect holder_tilt_effect() {
    Effect e;
    e.name = "holder_tilt";
    e.meaning = "the sample is tilted about its own +u axis by tilt_deg";
    e.parameters = {{"tilt_deg", "deg", -8, 8, "rotation about the sample's +u axis, right-hand rule"}};
    e.geometric = true;
    e.set = [](Model &m, std::span<const double> x) { m.tilt_deg = x[0]; };
    e.get = [](const Model &m) { return std::vector<double>{m.tilt_deg}; };
    e.correct = [](const Model &m, Corrections &c) { c.tilt_deg = m.tilt_deg; };
    e.active = [](const Model &m) { return m.tilt_deg != 0; };
    e.starts = [](const Evidence &, const Model &) {
        std::vector<std::vector<double>> s;
        for (double d = -6; d <= 6; d += 3) s.push_back({d});
        return s;
    };
    return e;
}

} // namespace fitmat::diagnose
