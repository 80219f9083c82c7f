#include "core/config.h"

#include <catch2/catch.hpp>
#include <fstream>

using namespace needlepick;

namespace {

std::string field_of_error(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.field();
  }
  return "<no error>";
}

}  // namespace

TEST_CASE("ConfigReader reads typed fields and names bad ones", "[core][config]") {
  const nlohmann::json doc = nlohmann::json::parse(R"({
    "$schema": "schemas/thing.schema.json", "version": 1,
    "rate_hz": 25, "name": "x", "enabled": true, "gains": [1, 2, 3],
    "nested": {"depth_m": 0.08, "mode": "fast"},
    "list": [{"a": 1}, {"a": "two"}]
  })");
  ConfigReader r(doc, "thing.json");
  r.check_header("thing.schema.json", 1);
  CHECK(r.number("rate_hz", 1.0, 1000.0) == 25.0);
  CHECK(r.string("name") == "x");
  CHECK(r.boolean("enabled"));
  CHECK(r.numbers("gains", 3) == std::vector<double>{1, 2, 3});
  CHECK(r.number("absent", 4.5, 0.0, 10.0) == 4.5);
  ConfigReader n = r.object("nested");
  CHECK(n.number("depth_m", 0.0, 1.0) == 0.08);
  CHECK(n.choice("mode", {"fast", "slow"}) == "fast");
  n.finish();
  auto items = r.objects("list");
  CHECK(items[0].integer("a", 0, 10) == 1);
  CHECK(field_of_error([&] { items[1].integer("a", 0, 10); }) == "/list/1/a");
  r.finish();

  SECTION("out of range") {
    ConfigReader r2(doc, "thing.json");
    CHECK(field_of_error([&] { r2.number("rate_hz", 30.0, 60.0); }) == "/rate_hz");
  }
  SECTION("unknown field") {
    ConfigReader r2(doc, "thing.json");
    r2.check_header("thing.schema.json", 1);
    CHECK(field_of_error([&] { r2.finish(); }) == "/enabled");
  }
  SECTION("wrong count") {
    ConfigReader r2(doc, "thing.json");
    CHECK(field_of_error([&] { r2.numbers("gains", 2); }) == "/gains");
  }
  SECTION("missing required") {
    ConfigReader r2(doc, "thing.json");
    CHECK(field_of_error([&] { r2.string("absent"); }) == "/absent");
  }
  SECTION("bad choice") {
    ConfigReader n2 = ConfigReader(doc, "thing.json").object("nested");
    CHECK(field_of_error([&] { n2.choice("mode", {"slow"}); }) == "/nested/mode");
  }
  SECTION("wrong schema and version") {
    ConfigReader r2(doc, "thing.json");
    CHECK(field_of_error([&] { r2.check_header("other.schema.json", 1); }) == "/$schema");
    ConfigReader r3(doc, "thing.json");
    CHECK(field_of_error([&] { r3.check_header("thing.schema.json", 2); }) == "/version");
  }
}

TEST_CASE("load_json_file reports missing and corrupt files", "[core][config]") {
  const std::filesystem::path dir = std::filesystem::temp_directory_path();
  const std::filesystem::path corrupt = dir / "needlepick_config_test_corrupt.json";
  std::ofstream(corrupt) << "{\"a\": 1,, }";
  try {
    load_json_file(corrupt);
    FAIL("expected an error");
  } catch (const ConfigError& e) {
    CHECK(e.file() == corrupt.string());
    CHECK_THAT(std::string(e.what()), Catch::Contains("invalid JSON at byte"));
  }
  std::filesystem::remove(corrupt);
  try {
    load_json_file(dir / "needlepick_no_such_file.json");
    FAIL("expected an error");
  } catch (const ConfigError& e) {
    CHECK_THAT(std::string(e.what()), Catch::Contains("cannot open"));
  }
}

TEST_CASE("parse_json_text refuses what JSON cannot hold with a ConfigError", "[core][config]") {
  // Found while writing the config fuzz target, whose invariant it breaks (its corpus replays
  // it: regression_number_overflow): nlohmann reports a number that overflows a double as
  // out_of_range, not parse_error, and it escaped load_json_file.
  CHECK_THROWS_AS(parse_json_text(R"({"a": 1e999})", "big.json"), ConfigError);
  CHECK_THROWS_AS(parse_json_text(R"({"a": )", "cut.json"), ConfigError);
  CHECK(parse_json_text(R"({"a": 1})", "ok.json")["a"] == 1);
  try {
    parse_json_text("[-1e400]", "neg.json");
  } catch (const ConfigError& e) {
    CHECK(e.file() == "neg.json");
  }
}

TEST_CASE("ConfigReader::integer does not wrap integers above INT64_MAX", "[core][config]") {
  // 18446744073709551615 is stored unsigned; read as long long it became -1, inside [-1, 1023].
  const nlohmann::json doc = nlohmann::json::parse(
      R"({"cpu": 18446744073709551615, "big": 9223372036854775808, "ok": 7})");
  ConfigReader r(doc, "pipeline.json");
  CHECK(field_of_error([&] { r.integer("cpu", -1, 1023); }) == "/cpu");
  CHECK(field_of_error([&] { r.integer("big", -1, 1023); }) == "/big");
  CHECK(field_of_error([&] { r.integer("ok", -10, -1); }) == "/ok");
  CHECK(r.integer("ok", 0, 10) == 7);
}
