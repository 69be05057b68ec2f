#include "helpers.h"

#include <fitmat/core/error.h>
#include <fitmat/scan/experiment.h>

#include <catch2/catch.hpp>

#include <nlohmann/json.hpp>

using namespace fitmat;
using namespace fitmat::test;

namespace {
// FORMAT.md's example experiment.json.
nlohmann::json example() {
    return nlohmann::json::parse(R"({
      "format": "fitmat-scan/1", "material": "kapton",
      "sensor": {"wavelength_nm": 1064, "power_from_digits": {"scale": 1.0042e-6, "base": 1.00422},
        "scan": {"azimuth_deg": {"min": -4.0, "max": 4.0, "step": 0.2292},
                 "elevation_deg": {"min": -4.0, "max": 4.0, "step": 0.2292}},
        "beam_divergence_mrad": 1.0, "range_noise_m": 0.002, "max_digits": 4095},
      "sample": {"roi": {"center_m": [0.0, 0.0], "size_m": [0.08, 0.08]}},
      "steps": [{"angle_deg": 0.0, "time_s": 0.0, "cloud": "steps/000.ply",
                 "sample_to_sensor": [[0,0,-1,1.0],[-1,0,0,0],[0,1,0,0],[0,0,0,1]]}]})");
}
std::string error_of(const nlohmann::json &j) {
    try {
        (void)parse_experiment(j.dump(), "x/experiment.json");
    } catch (const Error &e) {
        return e.what();
    }
    return "";
}
} // namespace

TEST_CASE("FORMAT.md's example experiment reads with its frames") {
    Experiment e = parse_experiment(example().dump(), "experiment.json");
    CHECK(e.material == "kapton");
    CHECK(e.sensor.azimuth.count() == 35);
    CHECK(e.sensor.power(0) == Approx(1.0042e-6));
    const glm::dmat4 &m = e.steps[0].sample_to_sensor;
    // +u -> -y, +v -> +z, +n -> -x, centre 1 m ahead (FORMAT.md).
    CHECK(m[0][1] == -1.0);
    CHECK(m[1][2] == 1.0);
    CHECK(m[2][0] == -1.0);
    CHECK(m[3][0] == 1.0);
    Experiment again = parse_experiment(format_experiment(e), "again");
    CHECK(again.steps[0].sample_to_sensor == e.steps[0].sample_to_sensor);
}

TEST_CASE("experiment.json that is not JSON or has a wrong format is rejected") {
    try {
        (void)parse_experiment("{\"format\": ", "x/experiment.json");
        FAIL("no error");
    } catch (const Error &e) {
        CHECK_THAT(e.what(), Catch::Contains("x/experiment.json") && Catch::Contains("not valid JSON"));
    }
    auto j = example();
    j["format"] = "fitmat-scan/2";
    CHECK_THAT(error_of(j), Catch::Contains("unsupported format"));
    // Found by fuzz_experiment: a number beyond a double escaped as nlohmann's out_of_range.
    CHECK_THROWS_WITH(parse_experiment("{\"format\": 1e999}", "x/experiment.json"),
                      Catch::Contains("x/experiment.json") && Catch::Contains("not valid JSON"));
}

TEST_CASE("a missing required key is named") {
    for (const char *key : {"material", "sensor", "steps"}) {
        auto j = example();
        j.erase(key);
        CHECK_THAT(error_of(j), Catch::Contains(std::string("'") + key + "'"));
    }
    auto j = example();
    j["steps"][0].erase("sample_to_sensor");
    CHECK_THAT(error_of(j), Catch::Contains("steps[0].sample_to_sensor"));
    j = example();
    j["sensor"]["scan"].erase("elevation_deg");
    CHECK_THAT(error_of(j), Catch::Contains("sensor.scan.elevation_deg"));
}

TEST_CASE("a pose that is not a rigid transform is rejected") {
    auto j = example();
    j["steps"][0]["sample_to_sensor"][0][0] = 0.5;  // shear
    CHECK_THAT(error_of(j), Catch::Contains("not a rigid transform"));
    j = example();
    j["steps"][0]["sample_to_sensor"][0][2] = 1;    // reflection: n -> +x
    CHECK_THAT(error_of(j), Catch::Contains("reflection"));
    j = example();
    j["steps"][0]["sample_to_sensor"][3][0] = 1;
    CHECK_THAT(error_of(j), Catch::Contains("last row"));
}

TEST_CASE("a cloud path that leaves the dataset folder is rejected") {
    for (const char *p : {"../x.ply", "steps/../../x.ply", "/etc/passwd"}) {
        auto j = example();
        j["steps"][0]["cloud"] = p;
        CHECK_THAT(error_of(j), Catch::Contains("leaves the dataset folder"));
    }
    auto j = example();
    j["steps"][0]["cloud"] = "steps/../steps/000.ply";
    CHECK(error_of(j).empty());
}

TEST_CASE("an ROI of zero size is rejected") {
    auto j = example();
    j["sample"]["roi"]["size_m"] = {0.0, 0.08};
    CHECK_THAT(error_of(j), Catch::Contains("zero or negative size"));
}

TEST_CASE("unknown keys are ignored") {
    auto j = example();
    j["future"] = {{"a", 1}};
    j["steps"][0]["extra"] = "x";
    CHECK(error_of(j).empty());
}
