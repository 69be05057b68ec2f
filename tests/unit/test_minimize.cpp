#include <fitmat/core/error.h>
#include <fitmat/core/minimize.h>

#include <catch2/catch.hpp>

using namespace fitmat;

TEST_CASE("nelder_mead hands the objective's own exception to its caller with its kind", "[minimize]") {
    int calls = 0;
    auto f = [&](const std::vector<double> &x) {
        if (++calls == 3) throw Error(ErrorKind::device, "device lost in the objective");
        return (x[0] - 0.3) * (x[0] - 0.3);
    };
    try {
        nelder_mead(f, {0.9}, {0.0}, {1.0}, {0.1}, {1e-9}, 50);
        FAIL("no exception reached the caller");
    } catch (const Error &e) {
        CHECK(e.kind() == ErrorKind::device);
        CHECK_THAT(std::string(e.what()), Catch::Contains("device lost"));
    }
    CHECK(calls == 3);
}

TEST_CASE("nelder_mead without an exception still finds the minimum", "[minimize]") {
    auto f = [](const std::vector<double> &x) { return (x[0] - 0.3) * (x[0] - 0.3); };
    const Minimum m = nelder_mead(f, {0.9}, {0.0}, {1.0}, {0.1}, {1e-9}, 200);
    CHECK(m.x[0] == Approx(0.3).margin(1e-4));
}
