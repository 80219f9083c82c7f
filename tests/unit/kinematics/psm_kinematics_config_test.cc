#include "kinematics/psm_kinematics_config.h"

#include <catch2/catch.hpp>
#include <numbers>

#include "support/shipped_config.h"

using namespace needlepick;

namespace {

nlohmann::json shipped() {
  return load_json_file(default_psm_kinematics_path(shipped_config_dir()));
}

std::string error_of(const nlohmann::json& doc) {
  try {
    parse_psm_kinematics(doc, "psm.json");
  } catch (const ConfigError& e) {
    return e.field() + " | " + e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("The shipped PSM file holds the dVRK DH table with exact pi/2", "[kinematics][config]") {
  const PsmKinematicsConfig cfg =
      load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir()));
  CHECK(cfg.joints[0].alpha_rad == std::numbers::pi / 2);
  CHECK(cfg.joints[0].offset == std::numbers::pi / 2);
  CHECK(cfg.joints[2].type == JointType::kPrismatic);
  CHECK(cfg.joints[2].offset == -0.4318);
  CHECK(cfg.joints[3].d_m == 0.4162);
  CHECK(cfg.joints[5].a_m == 0.0091);
  CHECK(cfg.joints[1].upper == 0.925025);
  CHECK(cfg.jaw_tip_offset_m == 0.0102);
  CHECK(cfg.rcm.min_insertion_ik_m == 0.045);
}

TEST_CASE("Bad PSM files are refused naming the field", "[kinematics][config]") {
  nlohmann::json doc = shipped();
  SECTION("unknown field") {
    doc["joints"][1]["alhpa"] = 1.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/joints/1/alhpa | psm.json"));
  }
  SECTION("wrong type") {
    doc["joints"][2]["upper"] = "0.24";
    CHECK_THAT(error_of(doc), Catch::StartsWith("/joints/2/upper"));
  }
  SECTION("out of range") {
    doc["jaw_tip_offset_m"] = 0.5;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/jaw_tip_offset_m"));
  }
  SECTION("limits reversed") {
    doc["joints"][0]["upper"] = -2.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/joints/0/upper"));
  }
  SECTION("five joints") {
    doc["joints"].erase(5);
    CHECK_THAT(error_of(doc), Catch::StartsWith("/joints"));
  }
  SECTION("tooltip offset not a rotation") {
    doc["tooltip_offset"][0] = 2.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/tooltip_offset"));
  }
  SECTION("wrong version") {
    doc["version"] = 7;
    CHECK_THAT(error_of(doc), Catch::Contains("unsupported version 7"));
  }
  SECTION("missing schema") {
    doc.erase("$schema");
    CHECK_THAT(error_of(doc), Catch::StartsWith("/$schema"));
  }
}
