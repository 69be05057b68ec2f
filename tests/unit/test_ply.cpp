#include "helpers.h"

#include <fitmat/core/error.h>
#include <fitmat/scan/ply.h>

#include <catch2/catch.hpp>

#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>

using namespace fitmat;
using namespace fitmat::test;

namespace {
void write_text(const std::filesystem::path &p, const std::string &s) {
    std::ofstream f(p, std::ios::binary);
    f << s;
}
template <class T> void put(std::string &s, T v, bool big = false) {
    char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    if (big) std::reverse(b, b + sizeof(T));
    s.append(b, sizeof(T));
}
std::string error_of(const std::filesystem::path &p) {
    try {
        (void)read_ply(p);
    } catch (const Error &e) {
        return e.what();
    }
    return "";
}
} // namespace

TEST_CASE("PLY round trips in ascii, little and big endian") {
    TempDir dir;
    std::vector<PlyVertex> v = {{1.0, -0.25, 0.125, 1234}, {0.5, 0.0, -1.5, 7}};
    for (auto fmt : {PlyFormat::ascii, PlyFormat::binary_little_endian, PlyFormat::binary_big_endian}) {
        auto p = dir / "c.ply";
        write_ply(p, v, fmt);
        auto r = read_ply(p);
        REQUIRE(r.size() == 2);
        CHECK(r[0].x == 1.0);
        CHECK(r[0].y == -0.25);
        CHECK(r[1].z == -1.5);
        CHECK(r[0].intensity == 1234);
        CHECK(r[1].intensity == 7);
    }
}

TEST_CASE("PLY accepts any numeric type, extra properties and other elements") {
    TempDir dir;
    std::string s = "ply\nformat binary_big_endian 1.0\ncomment made by hand\nelement camera 1\nproperty list uchar int ids\n"
                    "element vertex 2\nproperty uchar ring\nproperty double x\nproperty float y\nproperty double z\n"
                    "property int intensity\nproperty short extra\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n";
    put<std::uint8_t>(s, 2); put<std::int32_t>(s, 5, true); put<std::int32_t>(s, 6, true);
    for (int i = 0; i < 2; ++i) {
        put<std::uint8_t>(s, 3);
        put<double>(s, 1.0 + i, true);
        put<float>(s, 2.0f, true);
        put<double>(s, -3.0, true);
        put<std::int32_t>(s, 4000 + i, true);
        put<std::int16_t>(s, -1, true);
    }
    put<std::uint8_t>(s, 1); put<std::int32_t>(s, 0, true);
    write_text(dir / "c.ply", s);
    auto r = read_ply(dir / "c.ply");
    REQUIRE(r.size() == 2);
    CHECK(r[1].x == 2.0);
    CHECK(r[0].y == 2.0);
    CHECK(r[0].z == -3.0);
    CHECK(r[1].intensity == 4001);

    write_text(dir / "a.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              "property float z\nproperty uchar intensity\nproperty float nx\nend_header\n0.5 1 2 200 0.1\n");
    auto a = read_ply(dir / "a.ply");
    REQUIRE(a.size() == 1);
    CHECK(a[0].x == 0.5);
    CHECK(a[0].intensity == 200);
}

TEST_CASE("PLY with a truncated body is rejected") {
    TempDir dir;
    std::vector<PlyVertex> v(100, {1, 2, 3, 4});
    write_ply(dir / "c.ply", v);
    auto size = std::filesystem::file_size(dir / "c.ply");
    std::filesystem::resize_file(dir / "c.ply", size - 5);
    CHECK_THAT(error_of(dir / "c.ply"), Catch::Contains("c.ply") && Catch::Contains("truncated"));
    write_ply(dir / "a.ply", v, PlyFormat::ascii);
    std::string text;
    {
        std::ifstream f(dir / "a.ply");
        text.assign(std::istreambuf_iterator<char>(f), {});
    }
    write_text(dir / "a.ply", text.substr(0, text.size() - 40));
    CHECK_THAT(error_of(dir / "a.ply"), Catch::Contains("a.ply") && (Catch::Contains("truncated") || Catch::Contains("too few")));
}

TEST_CASE("PLY whose vertex count disagrees with the body or is absurd is rejected") {
    TempDir dir;
    std::string s = "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                    "property float z\nproperty float intensity\nend_header\n";
    std::string body;
    for (int i = 0; i < 8; ++i) put<float>(body, 1.0f);
    write_text(dir / "long.ply", s + body);
    CHECK_THAT(error_of(dir / "long.ply"), Catch::Contains("longer than"));
    std::string huge = "ply\nformat binary_little_endian 1.0\nelement vertex 999999999999\nproperty float x\nproperty float y\n"
                       "property float z\nproperty float intensity\nend_header\n";
    write_text(dir / "huge.ply", huge + body);
    CHECK_THAT(error_of(dir / "huge.ply"), Catch::Contains("cap"));
    std::string big = "ply\nformat binary_little_endian 1.0\nelement vertex 40000000\nproperty float x\nproperty float y\n"
                      "property float z\nproperty float intensity\nend_header\n";
    write_text(dir / "big.ply", big + body);
    CHECK_THAT(error_of(dir / "big.ply"), Catch::Contains("truncated"));
}

TEST_CASE("PLY without x, y, z or intensity is rejected, naming the property") {
    TempDir dir;
    write_text(dir / "c.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n");
    CHECK_THAT(error_of(dir / "c.ply"), Catch::Contains("'intensity'"));
    write_text(dir / "d.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float z\nproperty float intensity\nend_header\n1 2 3\n");
    CHECK_THAT(error_of(dir / "d.ply"), Catch::Contains("'y'"));
}

TEST_CASE("PLY with NaN or infinite coordinates is rejected") {
    TempDir dir;
    std::vector<PlyVertex> v = {{1, 2, 3, 4}, {std::numeric_limits<double>::quiet_NaN(), 0, 0, 1}};
    write_ply(dir / "c.ply", v);
    CHECK_THAT(error_of(dir / "c.ply"), Catch::Contains("vertex 1") && Catch::Contains("NaN"));
    v[1].x = 0;
    v[1].z = std::numeric_limits<double>::infinity();
    write_ply(dir / "d.ply", v);
    CHECK_THAT(error_of(dir / "d.ply"), Catch::Contains("infinite"));
}

TEST_CASE("a file that is not PLY, or missing, gets a clear error") {
    TempDir dir;
    write_text(dir / "c.ply", "hello\n");
    CHECK_THAT(error_of(dir / "c.ply"), Catch::Contains("not a PLY file"));
    CHECK_THAT(error_of(dir / "nope.ply"), Catch::Contains("nope.ply") && Catch::Contains("cannot open"));
}
