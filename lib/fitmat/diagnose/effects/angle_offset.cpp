// angle_offset: the turntable's zero is off. Each step's true pose is its
// nominal pose turned by offset_deg about the turntable axis, which is estimated from the
// nominal poses (turned_pose in lib/fitmat/engine/layout.h), in the sense in which angle_deg grows.
#include <fitmat/diagnose/model.h>

namespace fitmat::diagnose {

Effect angle_offset_effect() {
    Effect e;
    e.name = "angle_offset";
    e.meaning = "the turntable's zero is off: every step is turned by offset_deg about the turntable axis";
    e.parameters = {{"offset_deg", "deg", -6, 6, "added to every step's holder angle"}};
    e.geometric = true;
    e.set = [](Model &m, std::span<const double> x) { m.offset_deg = x[0]; };
    e.get = [](const Model &m) { return std::vector<double>{m.offset_deg}; };
    e.correct = [](const Model &m, Corrections &c) { c.offset_deg = m.offset_deg; };
    e.active = [](const Model &m) { return m.offset_deg != 0; };
    e.starts = [](const Evidence &, const Model &) {
        std::vector<std::vector<double>> s;
        for (double d = -4; d <= 4; d += 2) s.push_back({d});
        return s;
    };
    return e;
}

} // namespace fitmat::diagnose
