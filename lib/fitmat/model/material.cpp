#include <fitmat/model/material.h>
#include <fitmat/core/error.h>

namespace fitmat {

Encoding parse_encoding(const std::string &name) {
    if (name == "u8") return Encoding::u8;
    if (name == "u16") return Encoding::u16;
    if (name == "float") return Encoding::floating;
    throw Error(ErrorKind::bad_input, "unknown encoding '" + name + "' (u8, u16, float)");
}

std::string encoding_name(Encoding e) { return e == Encoding::u8 ? "u8" : e == Encoding::u16 ? "u16" : "float"; }

ParamSet material_base(const Material &m) {
    ParamSet p = base_params(m.family, m.value, m.roughness, Experiment{});
    if (m.has_lobe()) {
        p.lobe_family = m.lobe_family;
        p.lobe_weight = m.lobe_weight;
        p.lobe_roughness = m.lobe_roughness;
        if (m.has_second_lobe()) {
            p.lobe2_weight = m.lobe2_weight;
            p.lobe2_roughness = m.lobe2_roughness;
        }
    }
    return p;
}

} // namespace fitmat
