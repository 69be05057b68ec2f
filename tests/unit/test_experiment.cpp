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

TEST_CASE("the linear and the table laws read as FORMAT.md gives them, and round-trip") {
    auto j = example();
    j["sensor"]["power_from_digits"] = {{"law", "linear"}, {"scale", 2e-6}};
    Experiment e = parse_experiment(j.dump(), "experiment.json");
    CHECK(e.sensor.law == DigitsLaw::linear);
    CHECK(e.sensor.power(1000) == Approx(2e-3));
    CHECK(e.sensor.digits(2e-3) == Approx(1000));
    CHECK(parse_experiment(format_experiment(e), "again").sensor.power(1000) == Approx(2e-3));

    // Linear in ln P between entries: halfway between 1e-4 W and 1e-2 W in digits is 1e-3 W.
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 100, 300}}, {"power_w", {1e-5, 1e-4, 1e-2}}};
    e = parse_experiment(j.dump(), "experiment.json");
    CHECK(e.sensor.law == DigitsLaw::table);
    CHECK(e.sensor.power(200) == Approx(1e-3));
    CHECK(e.sensor.power(50) == Approx(std::sqrt(1e-5 * 1e-4)));
    CHECK(e.sensor.digits(1e-3) == Approx(200));
    CHECK(e.sensor.reads(300));
    CHECK_FALSE(e.sensor.reads(301));
    CHECK_FALSE(e.sensor.reads(-1));
    const Experiment again = parse_experiment(format_experiment(e), "again");
    CHECK(again.sensor.table_digits == e.sensor.table_digits);
    CHECK(again.sensor.power(200) == Approx(1e-3));
}

TEST_CASE("the engine's digits are the readings for the paper's law and follow ln P for the others") {
    Sensor paper;
    CHECK(paper.engine_digits(1300) == 1300);
    CHECK(paper.engine_sensor().power(1300) == paper.power(1300));
    Sensor lin;
    lin.law = DigitsLaw::linear;
    lin.power_scale = 1e-6;
    lin.max_digits = 65535;
    // Through P(1) and P(max_digits): those two readings keep their power.
    const Sensor e = lin.engine_sensor();
    CHECK(e.law == DigitsLaw::exponential);
    CHECK(e.power(lin.engine_digits(1)) == Approx(lin.power(1)));
    CHECK(e.power(e.max_digits) == Approx(lin.power(65535)));
    CHECK(e.power(lin.engine_digits(1234)) == Approx(lin.power(1234)));
    CHECK(lin.digits_from_engine(lin.engine_digits(1234)) == Approx(1234));
    // A noise of 5 % in power at reading 1000 is 50 readings.
    const double sigma_engine = 0.05 / std::log(e.power_base);
    CHECK(lin.digits_noise_from_engine(sigma_engine, 1000) == Approx(50).epsilon(0.01));
}

TEST_CASE("a law that is not one of the three, or a table that is not increasing, is named") {
    auto j = example();
    j["sensor"]["power_from_digits"] = {{"law", "logarithmic"}, {"scale", 1}};
    CHECK_THAT(error_of(j), Catch::Contains("x/experiment.json") && Catch::Contains("'logarithmic'") &&
                                Catch::Contains("exponential, linear or table"));
    j["sensor"]["power_from_digits"] = {{"law", "linear"}, {"scale", -1}};
    CHECK_THAT(error_of(j), Catch::Contains("scale > 0"));
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 100, 100}}, {"power_w", {1e-5, 1e-4, 1e-3}}};
    CHECK_THAT(error_of(j), Catch::Contains("power_from_digits.digits") && Catch::Contains("not strictly increasing") &&
                                Catch::Contains("entry 2"));
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 100, 200}}, {"power_w", {1e-5, 1e-6, 1e-3}}};
    CHECK_THAT(error_of(j), Catch::Contains("power_from_digits.power_w") && Catch::Contains("not strictly increasing"));
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 100}}, {"power_w", {1e-5, 1e-4, 1e-3}}};
    CHECK_THAT(error_of(j), Catch::Contains("2 digits but 3 power_w"));
    j["sensor"]["power_from_digits"] = {{"law", "table"}, {"digits", {0, 100}}, {"power_w", {0, 1e-4}}};
    CHECK_THAT(error_of(j), Catch::Contains("must be positive"));
}
