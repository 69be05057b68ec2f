#include <fitmat/export/mdl_writer.h>
#include <fitmat/core/atomic_output.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>
#include <fitmat/export/identifier.h>
#include <fitmat/model/bsdf.h>

#include <OpenImageIO/imageio.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace fs = std::filesystem;

namespace fitmat {

namespace {

std::string num(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%.9g", v);
    std::string s = b;
    if (s.find_first_of(".eE") == std::string::npos) s += ".0";
    return s;
}

// A BSDF expression, named arguments only (MDL.md: from MDL 1.6 the fourth positional
// parameter of the glossy BSDFs is multiscatter_tint).
std::string bsdf_call(std::uint32_t family, double tint_value, double roughness) {
    const BsdfFamily &f = bsdf_family(family);
    std::string tint = "color(" + num(tint_value) + ")", r = num(roughness);
    if (!f.glossy) return f.mdl + "(tint: " + tint + ", roughness: " + r + ")";
    return f.mdl + "(roughness_u: " + r + ", roughness_v: " + r + ", tint: " + tint + ", mode: df::scatter_reflect)";
}
std::string base_bsdf(const Material &m) { return bsdf_call(m.family, m.value, m.roughness); }

// Cell c's base: the mix of body and lobes on tint-1 components, weighted cell_scale x
// (value, lobe_weight, lobe2_weight). Their sum stays at most 1 (the fit chooses the scales
// so), where df::normalized_mix is the plain sum (../shared/MDL.md).
std::string cell_base(const Material &m, int cell) {
    const double s = m.scale_of(cell);
    std::string out = "df::normalized_mix(components: df::bsdf_component[](df::bsdf_component(weight: " + num(s * m.value) + ", component: body)";
    if (m.has_lobe()) out += ", df::bsdf_component(weight: " + num(s * m.lobe_weight) + ", component: lobe)";
    if (m.has_second_lobe()) out += ", df::bsdf_component(weight: " + num(s * m.lobe2_weight) + ", component: lobe2)";
    return out + "))";
}

std::string generation(const Material &m) {
    if (m.family == kernel::FM_DIFFUSE_CLASSIC) return "classic Oren-Nayar (MDL SDK up to 2024.0)";
    if (m.family == kernel::FM_DIFFUSE_FUJII) return "Fujii Oren-Nayar (MDL SDK 2024.1 and later)";
    return "not a diffuse base";
}

void write_texture(const fs::path &file, const Material &m, int cell) {
    const int rows = m.factors.rows;
    auto out = OIIO::ImageOutput::create(file.string());
    if (!out) fail(ErrorKind::io, file, "no image writer: " + OIIO::geterror());
    // The texture holds the factor over the cell's mix scale (Material): the residual.
    std::vector<float> residual(m.factors.values.begin() + std::ptrdiff_t(cell) * rows, m.factors.values.begin() + std::ptrdiff_t(cell + 1) * rows);
    for (float &x : residual) x /= m.scale_of(cell);
    const float *col = residual.data();
    bool ok;
    // Row 0 of the curve is the image's bottom row (MDL.md): files run top-down.
    if (m.encoding == Encoding::floating) {
        std::vector<float> px(rows);
        for (int j = 0; j < rows; ++j) px[rows - 1 - j] = col[j];
        OIIO::ImageSpec spec(1, rows, 1, OIIO::TypeDesc::FLOAT);
        ok = out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::FLOAT, px.data());
    } else if (m.encoding == Encoding::u16) {
        std::vector<std::uint16_t> px(rows);
        for (int j = 0; j < rows; ++j) px[rows - 1 - j] = static_cast<std::uint16_t>(std::lround(std::clamp(col[j], 0.0f, 1.0f) * 65535));
        OIIO::ImageSpec spec(1, rows, 1, OIIO::TypeDesc::UINT16);
        ok = out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::UINT16, px.data());
    } else {
        std::vector<std::uint8_t> px(rows);
        for (int j = 0; j < rows; ++j) px[rows - 1 - j] = static_cast<std::uint8_t>(std::lround(std::clamp(col[j], 0.0f, 1.0f) * 255));
        OIIO::ImageSpec spec(1, rows, 1, OIIO::TypeDesc::UINT8);
        ok = out->open(file.string(), spec) && out->write_image(OIIO::TypeDesc::UINT8, px.data());
    }
    ok = out->close() && ok;
    if (!ok) fail(ErrorKind::io, file, "cannot write texture: " + out->geterror());
}

std::vector<float> read_texture(const fs::path &file, int rows) {
    auto in = OIIO::ImageInput::open(file.string());
    if (!in) fail_input(file, "cannot read texture: " + OIIO::geterror());
    const OIIO::ImageSpec &spec = in->spec();
    if (spec.width != 1 || spec.height != rows || spec.nchannels != 1)
        fail_input(file, "texture must be 1 x " + std::to_string(rows) + " grey, found " + std::to_string(spec.width) + " x " +
                         std::to_string(spec.height) + " x " + std::to_string(spec.nchannels));
    std::vector<float> px(rows), col(rows);
    if (!in->read_image(0, 0, 0, 1, OIIO::TypeDesc::FLOAT, px.data())) fail_input(file, "cannot read texture: " + in->geterror());
    for (int j = 0; j < rows; ++j) col[j] = px[rows - 1 - j];
    return col;
}

} // namespace

std::string texture_name(const Material &m, int i, int j) {
    return "textures/cell_" + std::to_string(i) + "_" + std::to_string(j) + (m.encoding == Encoding::floating ? ".exr" : ".png");
}

std::string mdl_module(const Material &m) {
    const std::string id = mdl_identifier(m.name);
    const int n = m.grid;
    std::ostringstream s;
    s << "mdl 1.6;\n\n"
      << "import ::df::*;\nimport ::tex::*;\nimport ::state::*;\nimport ::anno::*;\n\n"
      << "// Generated by fitmat from a LiDAR scan of \"" << mdl_string(m.name) << "\".\n"
      << "// 1.0 where texture coordinate 0 lies in cell (ix, iy) of an nx by ny grid, else 0.0\n"
      << "export float cell_weight(int ix, int iy, int nx, int ny)\n{\n"
      << "    float3 uv = state::texture_coordinate(0);\n"
      << "    int cx = int(uv.x * float(nx));\n    int cy = int(uv.y * float(ny));\n"
      << "    if (cx < 0) cx = 0;\n    if (cx > nx - 1) cx = nx - 1;\n"
      << "    if (cy < 0) cy = 0;\n    if (cy > ny - 1) cy = ny - 1;\n"
      << "    return (cx == ix && cy == iy) ? 1.0 : 0.0;\n}\n\n";
    std::string about = "fitmat " + bsdf_family(m.family).name + " base, value " + num(m.value) + ", roughness " + num(m.roughness);
    if (m.has_lobe())
        about += ", with a " + bsdf_family(m.lobe_family).name + " lobe of weight " + num(m.lobe_weight) + " and roughness " + num(m.lobe_roughness);
    if (m.has_second_lobe()) about += " and a second of weight " + num(m.lobe2_weight) + " and roughness " + num(m.lobe2_roughness);
    if (!m.cell_scale.empty()) about += ", per-cell albedo in the mix weights";
    about += ", " + encoding_name(m.encoding) + " factors, " + std::to_string(n) + "x" + std::to_string(n) + " cells, diffuse model: " + generation(m);
    if (m.metadata.contains("reflectance")) about += ", reflectance: " + m.metadata["reflectance"].get<std::string>();
    if (m.metadata.contains("metrics")) about += ", metrics: " + m.metadata["metrics"].dump();
    s << "export material " << id << "(\n";
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            s << "    uniform texture_2d cell_" << i << "_" << j << " = texture_2d(\"./" << texture_name(m, i, j)
              << "\", tex::gamma_linear),\n";
    s << "    uniform int grid = " << n << "\n)\n"
      << "[[\n    anno::display_name(\"" << mdl_string(m.name) << "\"),\n    anno::description(\"" << mdl_string(about) << "\")\n]]\n"
      << "= let {\n";
    if (m.is_mix()) {
        s << "    bsdf body = " << bsdf_call(m.family, 1.0, m.roughness) << ";\n";
        if (m.has_lobe()) s << "    bsdf lobe = " << bsdf_call(m.lobe_family, 1.0, m.lobe_roughness) << ";\n";
        if (m.has_second_lobe()) s << "    bsdf lobe2 = " << bsdf_call(m.lobe_family, 1.0, m.lobe2_roughness) << ";\n";
    } else {
        s << "    bsdf base = " << base_bsdf(m) << ";\n";
    }
    s << "    bsdf scattering = df::normalized_mix(\n        components: df::bsdf_component[](";
    // Cell (i, j): row i along v (texture y), column j along u (texture x).
    for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
            s << (i || j ? "," : "") << "\n            df::bsdf_component(weight: cell_weight(" << j << ", " << i << ", grid, grid),"
              << " component: df::measured_factor(values: cell_" << i << "_" << j
              << ", base: " << (m.is_mix() ? cell_base(m, i * n + j) : std::string("base")) << "))";
    s << "));\n} in material(surface: material_surface(scattering: scattering));\n";
    return s.str();
}

void write_material(const fs::path &dir, const Material &m, const std::vector<std::pair<std::string, std::string>> &extra,
                    const std::function<void(const fs::path &)> &also) {
    if (m.grid < 1 || m.grid > limits::max_grid || m.factors.cells != m.grid * m.grid)
        throw Error(ErrorKind::bad_input, "material: factor table does not match a " + std::to_string(m.grid) + " x " +
                                          std::to_string(m.grid) + " grid");
    AtomicOutput out(dir, true);
    fs::create_directories(out.path() / "textures");
    for (int i = 0; i < m.grid; ++i)
        for (int j = 0; j < m.grid; ++j) write_texture(out.path() / texture_name(m, i, j), m, i * m.grid + j);
    const std::string id = mdl_identifier(m.name);
    {
        std::ofstream f(out.path() / (id + ".mdl"));
        f << mdl_module(m);
        if (!f) fail(ErrorKind::io, dir / (id + ".mdl"), "write failed");
    }
    nlohmann::json j = {{"format", "fitmat-material/1"}, {"name", m.name}, {"module", id + ".mdl"}, {"grid", m.grid},
                        {"family", bsdf_family(m.family).name}, {"value", m.value}, {"roughness", m.roughness},
                        {"encoding", encoding_name(m.encoding)}, {"texture_rows", m.factors.rows}, {"metadata", m.metadata}};
    if (m.has_lobe())
        j["lobe"] = {{"family", bsdf_family(m.lobe_family).name}, {"weight", m.lobe_weight}, {"roughness", m.lobe_roughness}};
    if (m.has_second_lobe()) j["lobe2"] = {{"weight", m.lobe2_weight}, {"roughness", m.lobe2_roughness}};
    if (!m.cell_scale.empty()) j["cell_scale"] = m.cell_scale;
    {
        std::ofstream f(out.path() / "material.json");
        f << j.dump(1) << "\n";
        if (!f) fail(ErrorKind::io, dir / "material.json", "write failed");
    }
    for (const auto &[name, text] : extra) {
        if (file_stem(fs::path(name).stem().string()) != fs::path(name).stem().string() || fs::path(name).has_parent_path())
            throw Error(ErrorKind::internal, "material: unsafe extra file name '" + name + "'");
        std::ofstream f(out.path() / name);
        f << text;
        if (!f) fail(ErrorKind::io, dir / name, "write failed");
    }
    if (also) also(out.path());
    out.commit();
}

Material read_material(const fs::path &dir) {
    fs::path file = dir / "material.json";
    std::ifstream f(file);
    if (!f) fail_input(file, "cannot open file (not a material folder?)");
    nlohmann::json j = nlohmann::json::parse(f, nullptr, false);
    if (j.is_discarded() || !j.is_object()) fail_input(file, "not valid JSON");
    if (!j.contains("format") || j["format"] != "fitmat-material/1") fail_input(file, "unsupported format (expected 'fitmat-material/1')");
    Material m;
    try {
        m.name = j.at("name").get<std::string>();
        m.grid = j.at("grid").get<int>();
        m.family = bsdf_family(j.at("family").get<std::string>()).id;
        m.value = j.at("value").get<float>();
        m.roughness = j.at("roughness").get<float>();
        m.encoding = parse_encoding(j.at("encoding").get<std::string>());
        m.factors.rows = j.at("texture_rows").get<int>();
        m.metadata = j.value("metadata", nlohmann::json::object());
        // Materials without these keys (the single base) read as before.
        if (j.contains("lobe")) {
            const auto &l = j.at("lobe");
            m.lobe_family = bsdf_family(l.at("family").get<std::string>()).id;
            if (!bsdf_family(m.lobe_family).glossy) fail_input(file, "lobe.family must be a glossy family");
            m.lobe_weight = l.at("weight").get<float>();
            m.lobe_roughness = l.at("roughness").get<float>();
            if (!(m.lobe_weight >= 0 && m.lobe_weight <= 1) || !(m.lobe_roughness > 0 && m.lobe_roughness <= 1))
                fail_input(file, "lobe.weight must be 0..1 and lobe.roughness in (0, 1]");
        }
        if (j.contains("lobe2")) {
            if (!j.contains("lobe")) fail_input(file, "lobe2 (a second lobe of lobe's family) needs a lobe");
            const auto &l = j.at("lobe2");
            m.lobe2_weight = l.at("weight").get<float>();
            m.lobe2_roughness = l.at("roughness").get<float>();
            if (!(m.lobe2_weight >= 0 && m.lobe2_weight <= 1) || !(m.lobe2_roughness > 0 && m.lobe2_roughness <= 1))
                fail_input(file, "lobe2.weight must be 0..1 and lobe2.roughness in (0, 1]");
        }
        if (j.contains("cell_scale")) m.cell_scale = j.at("cell_scale").get<std::vector<float>>();
    } catch (const nlohmann::json::exception &e) {
        fail_input(file, std::string("missing or mistyped key: ") + e.what());
    } catch (const Error &e) {
        fail_input(file, e.what());
    }
    if (m.grid < 1 || m.grid > limits::max_grid) fail_input(file, "grid must be 1.." + std::to_string(limits::max_grid));
    if (m.factors.rows < 2 || m.factors.rows > 4096) fail_input(file, "texture_rows must be 2..4096");
    m.factors.cells = m.grid * m.grid;
    if (!m.cell_scale.empty()) {
        if (int(m.cell_scale.size()) != m.factors.cells)
            fail_input(file, "cell_scale has " + std::to_string(m.cell_scale.size()) + " entries, the grid " + std::to_string(m.factors.cells) + " cells");
        for (float x : m.cell_scale)
            if (!(x > 0 && std::isfinite(x))) fail_input(file, "cell_scale entries must be positive and finite");
    }
    m.factors.values.resize(std::size_t(m.factors.cells) * m.factors.rows);
    for (int i = 0; i < m.grid; ++i)
        for (int k = 0; k < m.grid; ++k) {
            std::vector<float> col = read_texture(dir / texture_name(m, i, k), m.factors.rows);
            for (float &x : col) x *= m.scale_of(i * m.grid + k);
            std::copy(col.begin(), col.end(), m.factors.values.begin() + std::size_t(i * m.grid + k) * m.factors.rows);
        }
    return m;
}

} // namespace fitmat
