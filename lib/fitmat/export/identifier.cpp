#include <fitmat/export/identifier.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <string_view>

namespace fitmat {

namespace {
// Reserved words of MDL 1.x (keywords and reserved-for-future words, spec appendix).
constexpr std::array<std::string_view, 80> kReserved = {
    "annotation", "auto", "bool", "bool2", "bool3", "bool4", "break", "bsdf", "bsdf_measurement", "case", "cast",
    "color", "const", "continue", "default", "do", "double", "double2", "double3", "double4", "double2x2",
    "double3x3", "double4x4", "edf", "else", "enum", "export", "false", "float", "float2", "float3", "float4",
    "float2x2", "float3x3", "float4x4", "for", "hair_bsdf", "if", "import", "in", "int", "int2", "int3", "int4",
    "intensity_mode", "intensity_power", "intensity_radiant_exitance", "let", "light_profile", "material",
    "material_emission", "material_geometry", "material_surface", "material_volume", "mdl", "module", "package",
    "return", "string", "struct", "switch", "texture_2d", "texture_3d", "texture_cube", "texture_ptex", "true",
    "typedef", "uniform", "using", "varying", "vdf", "while", "catch", "char", "class", "const_cast", "delete",
    "dynamic_cast", "explicit", "extern"};
} // namespace

std::string mdl_identifier(const std::string &name) {
    std::string out;
    for (unsigned char c : name) out += (std::isalnum(c) && c < 128) || c == '_' ? char(c) : '_';
    // Runs of '_' from replaced characters read badly; "__" is also reserved-looking.
    out.erase(std::unique(out.begin(), out.end(), [](char a, char b) { return a == '_' && b == '_'; }), out.end());
    while (!out.empty() && out.back() == '_') out.pop_back();
    if (out.empty() || out == "_") out = "sample";
    if (std::isdigit(static_cast<unsigned char>(out[0]))) out = "m_" + out;
    if (std::find(kReserved.begin(), kReserved.end(), out) != kReserved.end()) out += "_sample";
    return out;
}

std::string mdl_string(const std::string &text) {
    std::string out;
    for (unsigned char c : text) {
        if (c == '"' || c == '\\') { out += '\\'; out += char(c); }
        else if (c >= 32 && c < 127) out += char(c);
        else out += '?';
    }
    return out;
}

std::string file_stem(const std::string &name) {
    std::string out;
    for (unsigned char c : name) out += (std::isalnum(c) && c < 128) || c == '_' || c == '-' ? char(c) : '_';
    if (out.empty() || out.find_first_not_of("_-") == std::string::npos) out = "sample";
    return out;
}

} // namespace fitmat
