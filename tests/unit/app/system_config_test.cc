// The system file loader: the shipped files load, and hostile values are ConfigErrors naming the
// field (never another exception).
#include "app/system_config.h"

#include <catch2/catch.hpp>
#include <string>

using namespace needlepick;
using namespace needlepick::app;

namespace {

const std::filesystem::path kPath = std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "test.json";

nlohmann::json shipped() { return load_json_file(default_system_config_path()); }

std::string field_of_error(const nlohmann::json& doc) {
  try {
    (void)parse_system_config(doc, kPath);
  } catch (const ConfigError& e) {
    return e.field();
  }
  return "<no error>";
}

}  // namespace

TEST_CASE("system config: the shipped files load", "[app][config]") {
  const SystemConfig c = parse_system_config(shipped(), kPath);
  CHECK(c.robot_io.backend == "sim");
  CHECK(c.kinematics_file == kPath.parent_path() / "robot/psm_lnd400006.json");
  CHECK(load_system_config(std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "system.dvrk.json")
            .robot_io.backend == "dvrk");
}

TEST_CASE("system config: a file name the file system refuses is a ConfigError", "[app][config]") {
  // Found while writing the config fuzz target (corpus regression_*name_too_long):
  // std::filesystem::exists threw filesystem_error (ENAMETOOLONG) out of the loader.
  nlohmann::json doc = shipped();
  doc["robot"]["kinematics"] = std::string(300, 'a');
  CHECK(field_of_error(doc) == "/robot/kinematics");
  doc = shipped();
  doc["robot_io"]["sim"]["config"] = std::string(300, 'b');
  CHECK(field_of_error(doc) == "/robot_io/sim");
}

TEST_CASE("system config: integers above INT64_MAX are out of range", "[app][config]") {
  nlohmann::json doc = shipped();
  doc["pipeline"] = {{"control_cpu", 18446744073709551615ULL}};
  CHECK(field_of_error(doc) == "/pipeline/control_cpu");
}
