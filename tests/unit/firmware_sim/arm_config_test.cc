#include "firmware_sim/arm/arm_config.h"

#include <catch2/catch.hpp>
#include <numbers>

#include "arm_test_support.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::sim_arm;
using namespace needlepick::sim_arm::test;

namespace {

nlohmann::json shipped_doc() { return load_json_file(shipped_config_path()); }

std::string error_of(const nlohmann::json& doc) {
  try {
    parse_firmware_sim_config(doc, "fs.json", std::filesystem::path(NEEDLEPICK_CONFIG_DIR),
                              shipped_config_dir());
  } catch (const ConfigError& e) {
    return e.field() + " | " + e.what();
  }
  return "no error";
}

}  // namespace

TEST_CASE("The shipped firmware_sim file loads with the documented defaults",
          "[firmware_sim][config]") {
  const FirmwareSimConfig& cfg = shipped();
  const ArmConfig defaults;
  CHECK(cfg.arm.pid_rate_hz == 1500);
  CHECK(cfg.arm.watchdog_timeout_s == 0.030);
  CHECK(cfg.arm.home_joints == defaults.home_joints);
  CHECK(cfg.arm.kinematics_file.filename() == "psm_lnd400006.json");
  // The shipped arm is the realistic one: every error model on, with the header's defaults.
  const ArmErrorConfig& e = cfg.arm.error;
  const ArmErrorConfig& de = defaults.error;
  CHECK(e.joint_offsets.enabled);
  CHECK(e.backlash.enabled);
  CHECK(e.cable_stretch.enabled);
  CHECK(e.jaw_coupling.enabled);
  CHECK(e.arm_seed == de.arm_seed);
  CHECK(e.joint_offsets.std_dev == de.joint_offsets.std_dev);
  CHECK(e.joint_offsets.insertion_scale_std == de.joint_offsets.insertion_scale_std);
  CHECK(e.backlash.width == de.backlash.width);
  CHECK(e.cable_stretch.compliance == de.cable_stretch.compliance);
  CHECK(e.cable_stretch.gravity_load == de.cable_stretch.gravity_load);
  CHECK(e.cable_stretch.gravity_R == de.cable_stretch.gravity_R);
  CHECK(e.jaw_coupling.wrist_pitch_std == de.jaw_coupling.wrist_pitch_std);
  CHECK(e.jaw_coupling.wrist_yaw_std == de.jaw_coupling.wrist_yaw_std);
  // The file spells out every axis; it must agree with the struct defaults documented in the
  // header, so neither can drift from the other.
  for (int i = 0; i < kArmAxisCount; ++i) {
    INFO("axis " << kAxisNames[static_cast<std::size_t>(i)]);
    const AxisConfig& a = cfg.arm.axes[static_cast<std::size_t>(i)];
    const AxisConfig& d = defaults.axes[static_cast<std::size_t>(i)];
    CHECK(a.p_gain == d.p_gain);
    CHECK(a.d_gain == d.d_gain);
    CHECK(a.inertia == d.inertia);
    CHECK(a.viscous_friction == d.viscous_friction);
    CHECK(a.coulomb_friction == d.coulomb_friction);
    CHECK(a.effort_limit == d.effort_limit);
    CHECK(a.tracking_tolerance == d.tracking_tolerance);
    CHECK(a.encoder_resolution == d.encoder_resolution);
    CHECK(a.position_noise == d.position_noise);
    CHECK(a.velocity_noise == d.velocity_noise);
    CHECK(a.move_velocity_limit == Approx(d.move_velocity_limit));
    CHECK(a.move_acceleration_limit == Approx(d.move_acceleration_limit));
  }
  // dVRK gains and tolerances.
  CHECK(cfg.arm.axes[0].p_gain == 120.0);
  CHECK(cfg.arm.axes[1].d_gain == 5.0);
  CHECK(cfg.arm.axes[2].p_gain == 6000.0);
  CHECK(cfg.arm.axes[2].tracking_tolerance == 0.05);
  CHECK(cfg.arm.axes[5].d_gain == 0.09);
  CHECK(cfg.arm.axes[4].move_velocity_limit == Approx(1080.0 * std::numbers::pi / 180.0));
  CHECK(cfg.judge.workspace_planes.empty());
  CHECK(cfg.judge.velocity_limits == JudgeConfig{}.velocity_limits);
}

TEST_CASE("A minimal file and a file with a scene section load", "[firmware_sim][config]") {
  nlohmann::json doc = {{"$schema", "schemas/firmware_sim.schema.json"}, {"version", 1}};
  CHECK(error_of(doc) == "no error");
  doc["scene"] = {{"needle", {{"arc_m", 0.026}}}, {"anything", true}};
  CHECK(error_of(doc) == "no error");
  const FirmwareSimConfig cfg =
      parse_firmware_sim_config(doc, "fs.json", std::filesystem::path("."), shipped_config_dir());
  // No "kinematics": the shipped robot.
  CHECK(cfg.arm.kinematics_file == default_psm_kinematics_path(shipped_config_dir()));
  CHECK(cfg.arm.axes[2].p_gain == 6000.0);
}

TEST_CASE("Bad firmware_sim files are refused naming the file and the field",
          "[firmware_sim][config]") {
  nlohmann::json doc = shipped_doc();
  SECTION("unknown field") {
    doc["arm"]["pid_rate"] = 1000;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/pid_rate | fs.json"));
  }
  SECTION("unknown section") {
    doc["scenery"] = nlohmann::json::object();
    CHECK_THAT(error_of(doc), Catch::StartsWith("/scenery | "));
  }
  SECTION("wrong type") {
    doc["arm"]["axes"][2]["p_gain"] = "6000";
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/axes/2/p_gain | "));
  }
  SECTION("out of range") {
    doc["arm"]["watchdog_timeout_s"] = 100.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/watchdog_timeout_s | "));
  }
  SECTION("unknown axis field") {
    doc["arm"]["axes"][6]["stiffness"] = 1.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/axes/6/stiffness | "));
  }
  SECTION("axes out of order") {
    doc["arm"]["axes"][1]["name"] = "yaw";
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/axes/1/name | "));
  }
  SECTION("six axes") {
    doc["arm"]["axes"].erase(6);
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/axes | "));
  }
  SECTION("five home joints") {
    doc["arm"]["home_joints"] = {0, 0, 0.05, 0, 0};
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/home_joints | "));
  }
  SECTION("negative offset std") {
    doc["arm"]["error"]["joint_offsets"]["std"][3] = -0.1;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/joint_offsets/std/3 | "));
  }
  SECTION("backlash wider than the range") {
    doc["arm"]["error"]["backlash"]["width"][0] = 0.5;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/backlash/width/0 | "));
  }
  SECTION("five backlash widths") {
    doc["arm"]["error"]["backlash"]["width"] = {0.001, 0.001, 0.001, 0.001, 0.001};
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/backlash/width | "));
  }
  SECTION("negative cable compliance") {
    doc["arm"]["error"]["cable_stretch"]["compliance"][2] = -1e-5;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/cable_stretch/compliance/2 | "));
  }
  SECTION("zero gravity direction") {
    doc["arm"]["error"]["cable_stretch"]["gravity_R"] = {0.0, 0.0, 0.0};
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/cable_stretch/gravity_R | "));
  }
  SECTION("negative arm seed") {
    doc["arm"]["error"]["arm_seed"] = -1;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/arm_seed | "));
  }
  SECTION("coupling out of range") {
    doc["arm"]["error"]["jaw_coupling"]["wrist_yaw_std"] = 2.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/jaw_coupling/wrist_yaw_std | "));
  }
  SECTION("unknown error model") {
    doc["arm"]["error"]["thermal"] = nlohmann::json::object();
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/error/thermal | "));
  }
  SECTION("old kinematic_error section") {
    doc["arm"]["kinematic_error"] = {{"enabled", true}};
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/kinematic_error | "));
  }
  SECTION("kinematics file missing") {
    doc["arm"]["kinematics"] = "robot/nope.json";
    CHECK_THAT(error_of(doc), Catch::StartsWith("/arm/kinematics | "));
  }
  SECTION("zero plane normal") {
    doc["judge"]["workspace_planes"] = {{{"point", {0, 0, -0.1}}, {"normal", {0, 0, 0}}}};
    CHECK_THAT(error_of(doc), Catch::StartsWith("/judge/workspace_planes/0/normal | "));
  }
  SECTION("non-positive velocity limit") {
    doc["judge"]["velocity_limits"][2] = 0.0;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/judge/velocity_limits/2 | "));
  }
  SECTION("wrong version") {
    doc["version"] = 2;
    CHECK_THAT(error_of(doc), Catch::StartsWith("/version | "));
  }
  SECTION("wrong schema") {
    doc["$schema"] = "schemas/system.schema.json";
    CHECK_THAT(error_of(doc), Catch::StartsWith("/$schema | "));
  }
}

TEST_CASE("Workspace planes are read in frame R with unit normals", "[firmware_sim][config]") {
  nlohmann::json doc = shipped_doc();
  doc["judge"]["workspace_planes"] = {{{"point", {0.01, 0.0, -0.12}}, {"normal", {0, 0, 2}}}};
  const FirmwareSimConfig cfg =
      parse_firmware_sim_config(doc, "fs.json", NEEDLEPICK_CONFIG_DIR, shipped_config_dir());
  REQUIRE(cfg.judge.workspace_planes.size() == 1);
  CHECK(cfg.judge.workspace_planes[0].n_R_outward == Vector3::UnitZ());
  CHECK(cfg.judge.workspace_planes[0].p_R_point.z() == -0.12);
}

TEST_CASE("Initial and home joints are checked against the kinematic limits",
          "[firmware_sim][config]") {
  ArmConfig arm = shipped().arm;
  const PsmKinematicsConfig kinematics = load_arm_kinematics(arm);
  CHECK_NOTHROW(check_arm_against_kinematics(arm, kinematics, "fs.json"));
  arm.home_joints[2] = 0.3;
  try {
    check_arm_against_kinematics(arm, kinematics, "fs.json");
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.field() == "/arm/home_joints/2");
    CHECK(e.file() == "fs.json");
  }
  arm = shipped().arm;
  arm.initial_jaw_rad = 2.0;
  CHECK_THROWS_AS(check_arm_against_kinematics(arm, kinematics, "fs.json"), ConfigError);
}
