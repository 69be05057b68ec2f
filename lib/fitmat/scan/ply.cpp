#include <fitmat/scan/ply.h>
#include <fitmat/core/error.h>
#include <fitmat/core/limits.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

namespace fs = std::filesystem;

namespace fitmat {

namespace {

enum class Type { i8, u8, i16, u16, i32, u32, f32, f64 };

int type_size(Type t) {
    switch (t) {
    case Type::i8: case Type::u8: return 1;
    case Type::i16: case Type::u16: return 2;
    case Type::i32: case Type::u32: case Type::f32: return 4;
    case Type::f64: return 8;
    }
    return 0;
}

bool parse_type(const std::string &s, Type &t) {
    static const std::pair<const char *, Type> names[] = {
        {"char", Type::i8}, {"int8", Type::i8}, {"uchar", Type::u8}, {"uint8", Type::u8},
        {"short", Type::i16}, {"int16", Type::i16}, {"ushort", Type::u16}, {"uint16", Type::u16},
        {"int", Type::i32}, {"int32", Type::i32}, {"uint", Type::u32}, {"uint32", Type::u32},
        {"float", Type::f32}, {"float32", Type::f32}, {"double", Type::f64}, {"float64", Type::f64}};
    for (auto &[n, ty] : names)
        if (s == n) { t = ty; return true; }
    return false;
}

struct Property {
    std::string name;
    Type type = Type::f32;
    bool is_list = false;
    Type count_type = Type::u8;
};

struct Element {
    std::string name;
    std::int64_t count = 0;
    std::vector<Property> props;
    bool fixed_size() const { return std::none_of(props.begin(), props.end(), [](auto &p) { return p.is_list; }); }
    std::int64_t stride() const {
        std::int64_t s = 0;
        for (auto &p : props) s += type_size(p.type);
        return s;
    }
};

struct Header {
    PlyFormat format = PlyFormat::ascii;
    std::vector<Element> elements;
    std::int64_t body_offset = 0;
};

Header parse_header(std::istream &in, const fs::path &file) {
    Header h;
    std::string line;
    bool have_format = false;
    std::int64_t consumed = 0;
    auto next = [&]() {
        if (!std::getline(in, line)) fail_input(file, "PLY header ends before 'end_header'");
        consumed += static_cast<std::int64_t>(line.size()) + 1;
        if (consumed > limits::max_ply_header_bytes) fail_input(file, "PLY header is longer than 64 KiB");
        if (!line.empty() && line.back() == '\r') line.pop_back();
    };
    next();
    if (line != "ply") fail_input(file, "not a PLY file (first line is not 'ply')");
    for (;;) {
        next();
        std::istringstream ls(line);
        std::string word;
        ls >> word;
        if (word.empty() || word == "comment" || word == "obj_info") continue;
        if (word == "end_header") break;
        if (word == "format") {
            std::string f, v;
            ls >> f >> v;
            if (f == "ascii") h.format = PlyFormat::ascii;
            else if (f == "binary_little_endian") h.format = PlyFormat::binary_little_endian;
            else if (f == "binary_big_endian") h.format = PlyFormat::binary_big_endian;
            else fail_input(file, "unknown PLY format '" + f + "'");
            if (v != "1.0") fail_input(file, "unsupported PLY version '" + v + "'");
            have_format = true;
        } else if (word == "element") {
            Element e;
            std::string count;
            ls >> e.name >> count;
            auto [p, ec] = std::from_chars(count.data(), count.data() + count.size(), e.count);
            if (ec != std::errc() || p != count.data() + count.size() || e.count < 0)
                fail_input(file, "PLY element '" + e.name + "' has an invalid count '" + count + "'");
            h.elements.push_back(std::move(e));
        } else if (word == "property") {
            if (h.elements.empty()) fail_input(file, "PLY property before any element");
            Property p;
            std::string t;
            ls >> t;
            if (t == "list") {
                std::string ct, vt;
                ls >> ct >> vt >> p.name;
                p.is_list = true;
                if (!parse_type(ct, p.count_type) || !parse_type(vt, p.type))
                    fail_input(file, "PLY list property '" + p.name + "' has an unknown type");
            } else {
                ls >> p.name;
                if (!parse_type(t, p.type)) fail_input(file, "PLY property '" + p.name + "' has unknown type '" + t + "'");
            }
            if (p.name.empty()) fail_input(file, "PLY property without a name");
            h.elements.back().props.push_back(p);
        } else {
            fail_input(file, "unexpected PLY header line '" + line + "'");
        }
    }
    if (!have_format) fail_input(file, "PLY header has no 'format' line");
    h.body_offset = consumed;
    return h;
}

template <class T> T load(const unsigned char *p, bool swap) {
    T v;
    if (swap) {
        unsigned char b[sizeof(T)];
        for (size_t i = 0; i < sizeof(T); ++i) b[i] = p[sizeof(T) - 1 - i];
        std::memcpy(&v, b, sizeof(T));
    } else {
        std::memcpy(&v, p, sizeof(T));
    }
    return v;
}

double decode(Type t, const unsigned char *p, bool swap) {
    switch (t) {
    case Type::i8: return load<std::int8_t>(p, false);
    case Type::u8: return load<std::uint8_t>(p, false);
    case Type::i16: return load<std::int16_t>(p, swap);
    case Type::u16: return load<std::uint16_t>(p, swap);
    case Type::i32: return load<std::int32_t>(p, swap);
    case Type::u32: return load<std::uint32_t>(p, swap);
    case Type::f32: return load<float>(p, swap);
    case Type::f64: return load<double>(p, swap);
    }
    return 0;
}

// Where x, y, z and intensity sit in a vertex.
struct VertexLayout {
    int index[4] = {-1, -1, -1, -1};
};

VertexLayout vertex_layout(const Element &e, const fs::path &file) {
    static const char *names[4] = {"x", "y", "z", "intensity"};
    VertexLayout l;
    for (int k = 0; k < 4; ++k) {
        for (size_t i = 0; i < e.props.size(); ++i)
            if (e.props[i].name == names[k]) {
                if (e.props[i].is_list) fail_input(file, std::string("PLY vertex property '") + names[k] + "' is a list");
                l.index[k] = static_cast<int>(i);
            }
        if (l.index[k] < 0) fail_input(file, std::string("PLY vertex element has no '") + names[k] + "' property");
    }
    return l;
}

void check_finite(const PlyVertex &v, std::int64_t i, const fs::path &file) {
    if (!std::isfinite(v.x) || !std::isfinite(v.y) || !std::isfinite(v.z))
        fail_input(file, "vertex " + std::to_string(i) + " has a NaN or infinite coordinate");
    if (!std::isfinite(v.intensity)) fail_input(file, "vertex " + std::to_string(i) + " has a NaN or infinite intensity");
}

constexpr std::int64_t kChunk = 1 << 16;

class BinaryBody {
public:
    BinaryBody(std::istream &in, const fs::path &file, bool swap, std::int64_t remaining)
        : in_(in), file_(file), swap_(swap), remaining_(remaining) {}

    void read_exact(unsigned char *dst, std::int64_t n, const char *what) {
        if (n > remaining_) fail_input(file_, std::string("truncated PLY body: ") + what);
        in_.read(reinterpret_cast<char *>(dst), n);
        if (in_.gcount() != n) fail_input(file_, std::string("truncated PLY body: ") + what);
        remaining_ -= n;
    }
    std::int64_t remaining() const { return remaining_; }

    void skip_element(const Element &e) {
        if (e.fixed_size()) {
            std::int64_t n = e.count * e.stride();
            if (n > remaining_) fail_input(file_, "truncated PLY body in element '" + e.name + "'");
            in_.seekg(n, std::ios::cur);
            remaining_ -= n;
            return;
        }
        unsigned char buf[8];
        std::vector<unsigned char> skip;
        for (std::int64_t i = 0; i < e.count; ++i)
            for (const auto &p : e.props) {
                std::int64_t n = type_size(p.type);
                if (p.is_list) {
                    read_exact(buf, type_size(p.count_type), "list count");
                    double c = decode(p.count_type, buf, swap_);
                    // A float count may be NaN or fractional; the bytes it claims are checked
                    // against what is left before any allocation (both found by fuzz_ply).
                    if (!(c >= 0) || c != std::floor(c))
                        fail_input(file_, "list count in element '" + e.name + "' is not a non-negative integer");
                    if (!(c * double(n) <= double(remaining_))) fail_input(file_, "truncated PLY body: element data");
                    n *= static_cast<std::int64_t>(c);
                }
                skip.resize(static_cast<size_t>(n));
                read_exact(skip.data(), n, "element data");
            }
    }

    void read_vertices(const Element &e, const VertexLayout &l,
                       const std::function<void(std::span<const PlyVertex>)> &sink) {
        if (!e.fixed_size()) fail_input(file_, "PLY vertex element with list properties is not supported");
        std::int64_t stride = e.stride();
        if (e.count * stride > remaining_)
            fail_input(file_, "truncated PLY body: the header declares " + std::to_string(e.count) + " vertices (" +
                       std::to_string(e.count * stride) + " bytes) but only " + std::to_string(remaining_) + " bytes follow");
        std::vector<int> offset(e.props.size());
        for (size_t i = 1; i < e.props.size(); ++i) offset[i] = offset[i - 1] + type_size(e.props[i - 1].type);
        std::vector<unsigned char> raw;
        std::vector<PlyVertex> out;
        for (std::int64_t start = 0; start < e.count; start += kChunk) {
            std::int64_t n = std::min(kChunk, e.count - start);
            raw.resize(static_cast<size_t>(n * stride));
            read_exact(raw.data(), n * stride, "vertex data");
            out.resize(static_cast<size_t>(n));
            for (std::int64_t i = 0; i < n; ++i) {
                const unsigned char *v = raw.data() + i * stride;
                double f[4];
                for (int k = 0; k < 4; ++k) f[k] = decode(e.props[l.index[k]].type, v + offset[l.index[k]], swap_);
                out[i] = {f[0], f[1], f[2], f[3]};
                check_finite(out[i], start + i, file_);
            }
            sink(out);
        }
    }

private:
    std::istream &in_;
    const fs::path &file_;
    bool swap_;
    std::int64_t remaining_;
};

class AsciiBody {
public:
    AsciiBody(std::istream &in, const fs::path &file) : in_(in), file_(file) {}

    // Reads one element instance as numbers; false at end of file.
    bool record(const Element &e, std::vector<double> &values) {
        values.clear();
        std::string line;
        while (std::getline(in_, line)) {
            ++line_no_;
            if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
            const char *p = line.data(), *end = line.data() + line.size();
            auto next = [&](double &v) {
                while (p < end && (*p == ' ' || *p == '\t' || *p == '\r')) ++p;
                if (p == end) return false;
                auto [q, ec] = std::from_chars(p, end, v);
                if (ec != std::errc()) {
                    // from_chars rejects "nan"/"inf" spellings with a sign in some libstdc++ versions
                    fail_input(file_, "PLY body line " + std::to_string(line_no_) + " holds a value that is not a number");
                }
                p = q;
                return true;
            };
            for (const auto &prop : e.props) {
                double v;
                if (!next(v)) fail_input(file_, "PLY body line " + std::to_string(line_no_) + " has too few values");
                if (prop.is_list) {
                    // As in the binary body: a whole, non-negative count, and no more values
                    // than the line could hold, before it becomes an integer (found by fuzz_ply).
                    if (!(v >= 0) || v != std::floor(v))
                        fail_input(file_, "list count in element '" + e.name + "' is not a non-negative integer");
                    if (v > double(line.size())) fail_input(file_, "PLY body line " + std::to_string(line_no_) + " has too few list values");
                    values.push_back(v);
                    for (int k = 0; k < static_cast<int>(v); ++k) {
                        double w;
                        if (!next(w)) fail_input(file_, "PLY body line " + std::to_string(line_no_) + " has too few list values");
                    }
                } else {
                    values.push_back(v);
                }
            }
            double extra;
            if (next(extra)) fail_input(file_, "PLY body line " + std::to_string(line_no_) + " has more values than the header declares");
            return true;
        }
        return false;
    }

    bool at_end() {
        std::string line;
        while (std::getline(in_, line))
            if (line.find_first_not_of(" \t\r") != std::string::npos) return false;
        return true;
    }

private:
    std::istream &in_;
    const fs::path &file_;
    int line_no_ = 0;
};

} // namespace

void read_ply(const fs::path &file, const std::function<void(std::span<const PlyVertex>)> &sink) {
    std::ifstream in(file, std::ios::binary);
    if (!in) fail_input(file, "cannot open file");
    std::error_code ec;
    auto file_size = static_cast<std::int64_t>(fs::file_size(file, ec));
    if (ec) fail_input(file, "cannot read file size: " + ec.message());

    Header h = parse_header(in, file);
    int vertex = -1;
    for (size_t i = 0; i < h.elements.size(); ++i)
        if (h.elements[i].name == "vertex") vertex = static_cast<int>(i);
    if (vertex < 0) fail_input(file, "PLY file has no 'vertex' element");
    const Element &ve = h.elements[vertex];
    if (ve.count > limits::max_points_per_cloud)
        fail(ErrorKind::limit, file, "PLY vertex count " + std::to_string(ve.count) + " is over the cap of " +
             std::to_string(limits::max_points_per_cloud) + " points per cloud");
    VertexLayout layout = vertex_layout(ve, file);

    if (h.format == PlyFormat::ascii) {
        AsciiBody body(in, file);
        std::vector<double> values;
        std::vector<PlyVertex> out;
        for (const auto &e : h.elements)
            for (std::int64_t i = 0; i < e.count; ++i) {
                if (!body.record(e, values))
                    fail_input(file, "truncated PLY body: element '" + e.name + "' declares " + std::to_string(e.count) +
                               " entries but the file ends after " + std::to_string(i));
                if (&e != &ve) continue;
                PlyVertex v{values[layout.index[0]], values[layout.index[1]], values[layout.index[2]], values[layout.index[3]]};
                check_finite(v, i, file);
                out.push_back(v);
                if (static_cast<std::int64_t>(out.size()) == kChunk) { sink(out); out.clear(); }
            }
        if (!out.empty()) sink(out);
        if (!body.at_end()) fail_input(file, "PLY body has more data than the header's element counts declare");
        return;
    }

    bool swap = (h.format == PlyFormat::binary_big_endian) != (std::endian::native == std::endian::big);
    BinaryBody body(in, file, swap, file_size - h.body_offset);
    for (size_t i = 0; i < h.elements.size(); ++i) {
        if (static_cast<int>(i) == vertex) body.read_vertices(ve, layout, sink);
        else body.skip_element(h.elements[i]);
    }
    if (body.remaining() != 0)
        fail_input(file, "PLY body is " + std::to_string(body.remaining()) +
                   " bytes longer than the header's element counts declare (vertex count disagrees with the body)");
}

std::vector<PlyVertex> read_ply(const fs::path &file) {
    std::vector<PlyVertex> all;
    read_ply(file, [&](std::span<const PlyVertex> c) { all.insert(all.end(), c.begin(), c.end()); });
    return all;
}

void write_ply(const fs::path &file, std::span<const PlyVertex> vertices, PlyFormat format) {
    std::ofstream out(file, std::ios::binary);
    if (!out) fail(ErrorKind::io, file, "cannot open for writing");
    const char *fmt = format == PlyFormat::ascii ? "ascii"
                    : format == PlyFormat::binary_little_endian ? "binary_little_endian" : "binary_big_endian";
    out << "ply\nformat " << fmt << " 1.0\ncomment fitmat-scan step\nelement vertex " << vertices.size()
        << "\nproperty float x\nproperty float y\nproperty float z\nproperty ushort intensity\nend_header\n";
    out.precision(9); // float round-trips through 9 significant digits
    bool swap = (format == PlyFormat::binary_big_endian) != (std::endian::native == std::endian::big);
    auto put = [&](const auto &value) {
        unsigned char b[sizeof(value)];
        std::memcpy(b, &value, sizeof(value));
        if (swap) std::reverse(b, b + sizeof(value));
        out.write(reinterpret_cast<const char *>(b), sizeof(value));
    };
    for (const auto &v : vertices) {
        auto d = static_cast<std::uint16_t>(std::clamp(std::lround(v.intensity), 0l, 65535l));
        if (format == PlyFormat::ascii) {
            out << static_cast<float>(v.x) << ' ' << static_cast<float>(v.y) << ' ' << static_cast<float>(v.z) << ' ' << d << '\n';
        } else {
            put(static_cast<float>(v.x)); put(static_cast<float>(v.y)); put(static_cast<float>(v.z)); put(d);
        }
    }
    out.flush();
    if (!out) fail(ErrorKind::io, file, "write failed");
}

} // namespace fitmat
