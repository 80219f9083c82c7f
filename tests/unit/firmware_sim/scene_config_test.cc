#include "firmware_sim/world/scene_config.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <functional>
#include <numbers>
#include <string>

#include "scene_test_support.h"
#include "support/shipped_config.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using needlepick::sim_world::testing::kDeg;

namespace {

// Parses `body` (the members of a scene file after the header) and returns the JSON pointer of
// the field the ConfigError names, or "<no error>".
std::string error_field(const std::string& body) {
  const nlohmann::json doc =
      nlohmann::json::parse(R"({"$schema": "../schemas/scene.schema.json", "version": 1)" +
                            std::string(body.empty() ? "" : ", ") + body + "}");
  try {
    ConfigReader root(doc, "scene.json");
    root.check_header("scene.schema.json", 1);
    parse_scene_config(root);
  } catch (const ConfigError& e) {
    CHECK(e.file() == "scene.json");
    return e.field();
  }
  return "<no error>";
}

SceneConfig parse_body(const std::string& body) {
  const nlohmann::json doc = nlohmann::json::parse("{" + body + "}");
  ConfigReader root(doc, "inline.json");
  return parse_scene_config(root);
}

}  // namespace

TEST_CASE("The shipped scene loads and matches the documented defaults",
          "[firmware_sim][scene][config]") {
  const SceneConfig c = load_scene_config(default_scene_config_path(shipped_config_dir()));
  const SceneConfig d;
  CHECK(c.X_RW.isApprox(d.X_RW, 1e-12));
  CHECK(c.camera.X_WE.isApprox(d.camera.X_WE, 1e-12));
  CHECK(c.camera.stereo_baseline_m == d.camera.stereo_baseline_m);
  CHECK(c.workspace.square_size_m == d.workspace.square_size_m);
  CHECK(c.workspace.extent_z_m == d.workspace.extent_z_m);
  CHECK(c.needle.arc_fraction == d.needle.arc_fraction);
  CHECK(c.needle.arc_length_m == d.needle.arc_length_m);
  CHECK(c.needle.wire_diameter_m == d.needle.wire_diameter_m);
  CHECK(c.needle.marker_fractions == d.needle.marker_fractions);
  CHECK(c.grasper.hold_fraction == d.grasper.hold_fraction);
  CHECK(c.grasper.approach_elevation_rad == Approx(d.grasper.approach_elevation_rad));
  CHECK(c.assistant.script == MotionScript::kWaypoints);
  CHECK(c.assistant.p_W_nominal == d.assistant.p_W_nominal);
  CHECK_FALSE(c.assistant.R_WN_nominal.has_value());
  CHECK(c.assistant.waypoints.max_tilt_rad == Approx(d.assistant.waypoints.max_tilt_rad));
  CHECK(c.assistant.waypoints.hold_max_s == d.assistant.waypoints.hold_max_s);
  CHECK(c.assistant.tremor.amplitude_m == d.assistant.tremor.amplitude_m);
  CHECK(c.instrument.jaw.length_m == d.instrument.jaw.length_m);
  CHECK(c.instrument.jaw.open_above_rad == d.instrument.jaw.open_above_rad);
  CHECK(c.instrument.jaw.contact_model);
  CHECK(c.instrument.jaw.friction_coefficient == d.instrument.jaw.friction_coefficient);
  CHECK(c.instrument.jaw.finger_thickness_m == d.instrument.jaw.finger_thickness_m);
  CHECK(c.grasper.translational_stiffness_n_per_m == d.grasper.translational_stiffness_n_per_m);
  CHECK(c.grasper.rotational_stiffness_nm_per_rad == d.grasper.rotational_stiffness_nm_per_rad);
  CHECK(c.grasper.grip_force_n == d.grasper.grip_force_n);
  CHECK(c.grasper.friction_coefficient == d.grasper.friction_coefficient);
  CHECK(c.outcome.suture_ready_plane_rad == Approx(d.outcome.suture_ready_plane_rad));
  CHECK(c.outcome.missed_near_m == d.outcome.missed_near_m);
  CHECK_NOTHROW(validate(c));
}

TEST_CASE("Defaults: camera 80 mm from the needle, needle 150 mm below the RCM",
          "[firmware_sim][scene][config]") {
  const SceneConfig c;
  const Vector3 p_W_needle = c.assistant.p_W_nominal;
  CHECK((c.camera.X_WE.translation() - p_W_needle).norm() == Approx(0.080).margin(0.001));
  const Vector3 p_E = c.camera.X_WE.inverse() * p_W_needle;
  CHECK(p_E.head<2>().norm() < 1e-9);  // on the optical axis
  CHECK(p_E.z() > 0.0);
  const Vector3 p_R = c.X_RW * p_W_needle;
  CHECK(p_R.isApprox(Vector3(-0.005, 0.005, -0.150), 1e-3));
  // The image's "up" is W's up: the camera's y (down) has a negative z_W component.
  CHECK(c.camera.X_WE.linear().col(1).z() < 0.0);
}

TEST_CASE("Empty and embedded sections", "[firmware_sim][scene][config]") {
  const SceneConfig empty = parse_body("");
  CHECK(empty.X_RW.isApprox(default_X_RW()));
  CHECK(empty.needle.arc_length_m == 0.026);

  const SceneConfig c = parse_body(R"(
    "X_RW": {"translation_m": [0.1, 0.2, -0.3],
             "rotation": [0, -1, 0, 1, 0, 0, 0, 0, 1]},
    "camera": {"X_WE": {"translation_m": [0, 0, 0.1], "rpy_deg": [180, 0, 0]}},
    "needle": {"arc_fraction": 0.375, "arc_length_m": 0.030},
    "assistant": {"script": "keyframes", "nominal": {"position_m": [0.04, 0.04, 0.04],
                  "rpy_deg": [0, 90, 0]},
                  "keyframes": [{"t_s": 0, "position_m": [0.04, 0.04, 0.04]},
                                {"t_s": 2, "position_m": [0.05, 0.04, 0.04],
                                 "rotation_deg": [0, 0, 10]}],
                  "tremor": {"enabled": false}},
    "grasp_outcome": {"suture_ready_plane_deg": 10})");
  CHECK(c.X_RW.translation().isApprox(Vector3(0.1, 0.2, -0.3)));
  CHECK((c.X_RW.linear() * Vector3::UnitX()).isApprox(Vector3::UnitY()));
  CHECK((c.camera.X_WE.linear() * Vector3::UnitZ()).isApprox(-Vector3::UnitZ()));
  CHECK(c.needle.arc_fraction == 0.375);
  CHECK(c.assistant.script == MotionScript::kKeyframes);
  REQUIRE(c.assistant.R_WN_nominal.has_value());
  CHECK((*c.assistant.R_WN_nominal * Vector3::UnitX()).isApprox(-Vector3::UnitZ()));
  REQUIRE(c.assistant.keyframes.size() == 2);
  CHECK(c.assistant.keyframes[1].rotation_N.z() == Approx(10 * kDeg));
  CHECK_FALSE(c.assistant.tremor.enabled);
  CHECK(c.outcome.suture_ready_plane_rad == Approx(10 * kDeg));

  // Embedded in another file: errors carry the section's pointer.
  const nlohmann::json doc =
      nlohmann::json::parse(R"({"scene": {"needle": {"arc_length_m": -1}}})");
  ConfigReader root(doc, "system.json");
  ConfigReader section = root.object("scene");
  try {
    parse_scene_config(section);
    FAIL("expected a ConfigError");
  } catch (const ConfigError& e) {
    CHECK(e.file() == "system.json");
    CHECK(e.field() == "/scene/needle/arc_length_m");
  }
}

TEST_CASE("Scene config errors name the bad field", "[firmware_sim][scene][config]") {
  CHECK(error_field("") == "<no error>");
  CHECK(error_field(R"("needle": {"arc_length_m": 0})") == "/needle/arc_length_m");
  CHECK(error_field(R"("needle": {"bogus": 1})") == "/needle/bogus");
  CHECK(error_field(R"("needle": {"marker_fractions": [0.2, 0.21, 0.8]})") ==
        "/needle/marker_fractions");
  CHECK(error_field(R"("needle": {"marker_fractions": [0.2, 0.5]})") == "/needle/marker_fractions");
  CHECK(error_field(R"("needle": {"wire_diameter_m": 0.009})") == "/needle/wire_diameter_m");
  CHECK(error_field(R"("workspace": {"extent_m": [0.125, 0.12, 0.1]})") == "/workspace/extent_m");
  CHECK(error_field(R"("workspace": {"floor": false, "wall_x": false, "wall_y": false})") ==
        "/workspace/floor");
  CHECK(
      error_field(R"("X_RW": {"translation_m": [0, 0, 0], "rotation": [1,0,0, 0,1,0, 0,0,-1]})") ==
      "/X_RW/rotation");
  CHECK(error_field(R"("X_RW": {"rpy_deg": [0, 0, 0]})") == "/X_RW/translation_m");
  CHECK(error_field(R"("X_RW": {"position_m": [0, 0, 0], "look_at_m": [1, 0, 0]})") ==
        "/X_RW/translation_m");
  CHECK(error_field(R"("camera": {"X_WE": {"position_m": [0, 0, 0], "look_at_m": [0, 0, 1]}})") ==
        "/camera/X_WE/up");
  CHECK(error_field(R"("camera": {"stereo_baseline_m": -0.005})") == "/camera/stereo_baseline_m");
  CHECK(error_field(R"("assistant": {"script": "dance"})") == "/assistant/script");
  CHECK(error_field(R"("assistant": {"script": "keyframes"})") == "/assistant/keyframes");
  CHECK(error_field(R"("assistant": {"keyframes": [{"t_s": 2, "position_m": [0, 0, 0]},
                                                   {"t_s": 1, "position_m": [0, 0, 0]}]})") ==
        "/assistant/keyframes/1/t_s");
  CHECK(error_field(R"("assistant": {"waypoints": {"box_min_m": [0.05, 0, 0],
                                                   "box_max_m": [0.04, 1, 1]}})") ==
        "/assistant/waypoints/box_max_m");
  CHECK(error_field(R"("assistant": {"waypoints": {"hold_s": [3, 1]}})") ==
        "/assistant/waypoints/hold_s");
  CHECK(error_field(R"("assistant": {"waypoints": {"max_tilt_deg": 95}})") ==
        "/assistant/waypoints/max_tilt_deg");
  CHECK(error_field(R"("assistant": {"nominal": {"rpy_deg": [0, 0, 0], "in_plane_deg": 5}})") ==
        "/assistant/nominal/in_plane_deg");
  CHECK(error_field(R"("assistant": {"tremor": {"band_hz": [12, 4]}})") ==
        "/assistant/tremor/band_hz");
  CHECK(error_field(R"("assistant": {"grasper": {"hold_fraction": 1.5}})") ==
        "/assistant/grasper/hold_fraction");
  CHECK(error_field(R"("instrument": {"jaw": {"closed_below_rad": 0.2, "open_above_rad": 0.1}})") ==
        "/instrument/jaw/open_above_rad");
  CHECK(error_field(R"("instrument": {"jaw": {"friction_coefficient": -0.1}})") ==
        "/instrument/jaw/friction_coefficient");
  CHECK(error_field(R"("instrument": {"jaw": {"contact_model": 1}})") ==
        "/instrument/jaw/contact_model");
  CHECK(error_field(R"("instrument": {"jaw": {"finger_thickness_m": 0}})") ==
        "/instrument/jaw/finger_thickness_m");
  CHECK(error_field(R"("assistant": {"grasper": {"grip_force_n": 0}})") ==
        "/assistant/grasper/grip_force_n");
  CHECK(error_field(R"("assistant": {"grasper": {"rotational_stiffness_nm_per_rad": -1}})") ==
        "/assistant/grasper/rotational_stiffness_nm_per_rad");
  CHECK(error_field(R"("grasp_outcome": {"missed_near_m": 0})") == "/grasp_outcome/missed_near_m");
  CHECK(error_field(R"("unknown_section": {})") == "/unknown_section");
}

TEST_CASE("Scene file header and file errors", "[firmware_sim][scene][config]") {
  const auto field_of = [](const nlohmann::json& doc) -> std::string {
    try {
      ConfigReader root(doc, "scene.json");
      root.check_header("scene.schema.json", 1);
      parse_scene_config(root);
    } catch (const ConfigError& e) {
      return e.field();
    }
    return "<no error>";
  };
  CHECK(field_of(nlohmann::json::parse(R"({"$schema": "x/scene.schema.json", "version": 2})")) ==
        "/version");
  CHECK(field_of(nlohmann::json::parse(R"({"$schema": "x/other.schema.json", "version": 1})")) ==
        "/$schema");
  try {
    load_scene_config("/nonexistent/scene.json");
    FAIL("expected a ConfigError");
  } catch (const ConfigError& e) {
    CHECK(e.file() == "/nonexistent/scene.json");
  }
}

TEST_CASE("The grasp contact keys parse, and contact_model false is the ideal capture",
          "[firmware_sim][scene][config][contact]") {
  const SceneConfig c = parse_body(
      R"("instrument": {"jaw": {"contact_model": false, "friction_coefficient": 0.3,
                                "finger_thickness_m": 0.001}},
         "assistant": {"grasper": {"translational_stiffness_n_per_m": 800,
                                   "rotational_stiffness_nm_per_rad": 0.05,
                                   "grip_force_n": 4.0, "friction_coefficient": 0.2}})");
  CHECK_FALSE(c.instrument.jaw.contact_model);
  CHECK(c.instrument.jaw.friction_coefficient == 0.3);
  CHECK(c.instrument.jaw.finger_thickness_m == 0.001);
  CHECK(c.grasper.translational_stiffness_n_per_m == 800.0);
  const NeedleAnchor a = needle_anchor(c.grasper, Needle(c.needle));
  CHECK(a.slip_force_n == Approx(2.0 * 0.2 * 4.0));
  CHECK(a.slip_torque_nm == Approx(0.5 * 0.2 * 4.0 * c.grasper.jaw_width_m));
  CHECK(a.p_N.isApprox(Needle(c.needle).point(0.25 * c.needle.arc_length_m), 1e-15));
}
