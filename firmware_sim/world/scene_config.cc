#include "firmware_sim/world/scene_config.h"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

namespace needlepick::sim_world {
namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;
constexpr double kMaxLength_m = 10.0;  // generous sanity bound on any length or position

Vector3 vec3(ConfigReader& r, std::string_view key) {
  const auto a = r.fixed_numbers<3>(key);
  return {a[0], a[1], a[2]};
}

Vector3 vec3(ConfigReader& r, std::string_view key, const Vector3& fallback) {
  return r.has(key) ? vec3(r, key) : fallback;
}

// Runs a validator and turns its complaint into a ConfigError naming `key` of `r`.
template <typename F>
void check(const ConfigReader& r, std::string_view key, const F& validator) {
  try {
    validator();
  } catch (const std::invalid_argument& e) {
    r.fail(key, e.what());
  }
}

Pose parse_pose(ConfigReader& r, bool allow_look_at) {
  if (allow_look_at && r.has("look_at_m")) {
    const Vector3 eye = vec3(r, "position_m");
    const Vector3 target = vec3(r, "look_at_m");
    const Vector3 up = vec3(r, "up", Vector3::UnitZ());
    if ((target - eye).norm() < 1e-6) r.fail("look_at_m", "must differ from position_m");
    if (up.norm() < 1e-9 || up.normalized().cross((target - eye).normalized()).norm() < 1e-6) {
      r.fail("up", "must be non-zero and not parallel to the viewing direction");
    }
    r.finish();
    return look_at(eye, target, up);
  }
  Pose X = Pose::Identity();
  X.translation() = vec3(r, "translation_m");
  if (X.translation().norm() > kMaxLength_m) r.fail("translation_m", "is implausibly far (> 10 m)");
  if (r.has("rotation")) {
    const std::vector<double> m = r.numbers("rotation", 9);
    Rotation R;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j) R(i, j) = m[static_cast<std::size_t>(3 * i + j)];
    }
    if (!is_rotation(R, 1e-6)) r.fail("rotation", "must be a proper rotation matrix (row-major)");
    // Re-orthonormalise so that 6-digit numbers in a file still make an exact rotation.
    X.linear() = Eigen::Quaterniond(R).normalized().toRotationMatrix();
  } else {
    X.linear() = rotation_from_rpy(vec3(r, "rpy_deg", Vector3::Zero()) * kDegToRad);
  }
  r.finish();
  return X;
}

WorkspaceConfig parse_workspace(ConfigReader& r) {
  WorkspaceConfig c;
  c.square_size_m = r.number("square_size_m", c.square_size_m, 1e-4, 1.0);
  const Vector3 extent = vec3(r, "extent_m", Vector3(c.extent_x_m, c.extent_y_m, c.extent_z_m));
  c.extent_x_m = extent.x();
  c.extent_y_m = extent.y();
  c.extent_z_m = extent.z();
  c.floor = r.boolean("floor", c.floor);
  c.wall_x = r.boolean("wall_x", c.wall_x);
  c.wall_y = r.boolean("wall_y", c.wall_y);
  if (!c.floor && !c.wall_x && !c.wall_y) r.fail("floor", "at least one board must be enabled");
  check(r, "extent_m", [&] { validate(c); });
  r.finish();
  return c;
}

NeedleConfig parse_needle(ConfigReader& r) {
  NeedleConfig c;
  c.arc_fraction = r.number("arc_fraction", c.arc_fraction, 1e-3, 1.0);
  c.arc_length_m = r.number("arc_length_m", c.arc_length_m, 1e-4, 1.0);
  c.wire_diameter_m = r.number("wire_diameter_m", c.wire_diameter_m, 1e-6, 0.01);
  if (r.has("marker_fractions"))
    c.marker_fractions = r.fixed_numbers<kMarkerCount>("marker_fractions");
  c.marker_band_length_m = r.number("marker_band_length_m", c.marker_band_length_m, 1e-5, 0.1);
  const double radius = c.arc_length_m / (2.0 * std::numbers::pi * c.arc_fraction);
  if (!(c.wire_diameter_m < radius)) {
    r.fail("wire_diameter_m",
           "must be smaller than the arc radius (" + std::to_string(radius) + " m)");
  }
  check(r, "marker_fractions", [&] { validate(c); });
  r.finish();
  return c;
}

AssistantGrasperConfig parse_grasper(ConfigReader& r) {
  AssistantGrasperConfig c;
  c.hold_fraction = r.number("hold_fraction", c.hold_fraction, 0.0, 1.0);
  c.approach_azimuth_rad =
      r.number("approach_azimuth_deg", c.approach_azimuth_rad / kDegToRad, -180.0, 180.0) *
      kDegToRad;
  c.approach_elevation_rad =
      r.number("approach_elevation_deg", c.approach_elevation_rad / kDegToRad, -90.0, 90.0) *
      kDegToRad;
  c.jaw_length_m = r.number("jaw_length_m", c.jaw_length_m, 1e-4, 0.1);
  c.jaw_width_m = r.number("jaw_width_m", c.jaw_width_m, 1e-4, 0.05);
  c.shaft_radius_m = r.number("shaft_radius_m", c.shaft_radius_m, 1e-4, 0.05);
  c.shaft_length_m = r.number("shaft_length_m", c.shaft_length_m, 0.0, 1.0);
  c.translational_stiffness_n_per_m =
      r.number("translational_stiffness_n_per_m", c.translational_stiffness_n_per_m, 1e-3, 1e9);
  c.rotational_stiffness_nm_per_rad =
      r.number("rotational_stiffness_nm_per_rad", c.rotational_stiffness_nm_per_rad, 1e-9, 1e6);
  c.grip_force_n = r.number("grip_force_n", c.grip_force_n, 1e-6, 1e3);
  c.friction_coefficient = r.number("friction_coefficient", c.friction_coefficient, 1e-6, 10.0);
  c.releases_on_psm_grasp = r.boolean("releases_on_psm_grasp", c.releases_on_psm_grasp);
  r.finish();
  return c;
}

TremorConfig parse_tremor(ConfigReader& r) {
  TremorConfig c;
  c.enabled = r.boolean("enabled", c.enabled);
  c.amplitude_m = r.number("amplitude_m", c.amplitude_m, 0.0, 0.01);
  if (r.has("band_hz")) {
    const auto band = r.fixed_numbers<2>("band_hz");
    if (!(band[0] > 0.0 && band[1] >= band[0] && band[1] <= 1000.0)) {
      r.fail("band_hz", "must be [low, high] with 0 < low <= high <= 1000");
    }
    c.min_frequency_hz = band[0];
    c.max_frequency_hz = band[1];
  }
  c.components = r.integer("components", c.components, 1, 64);
  r.finish();
  return c;
}

// An optional [min, max] hold time range; left as it is when absent.
void hold_range(ConfigReader& r, std::string_view key, double& min_s, double& max_s) {
  if (!r.has(key)) return;
  const auto hold = r.fixed_numbers<2>(key);
  if (!(hold[0] >= 0.0 && hold[1] >= hold[0] && hold[1] <= 1e6)) {
    r.fail(key, "must be [min, max] with 0 <= min <= max");
  }
  min_s = hold[0];
  max_s = hold[1];
}

WaypointConfig parse_waypoints(ConfigReader& r) {
  WaypointConfig c;
  c.box_min_W = vec3(r, "box_min_m", c.box_min_W);
  c.box_max_W = vec3(r, "box_max_m", c.box_max_W);
  if (!(c.box_min_W.array() < c.box_max_W.array()).all()) {
    r.fail("box_max_m", "must exceed box_min_m on every axis");
  }
  c.speed_m_s = r.number("speed_m_s", c.speed_m_s, 1e-5, 1.0);
  c.angular_speed_rad_s = r.number("angular_speed_rad_s", c.angular_speed_rad_s, 1e-4, 20.0);
  c.min_move_s = r.number("min_move_s", c.min_move_s, 1e-3, 1000.0);
  hold_range(r, "hold_s", c.hold_min_s, c.hold_max_s);
  hold_range(r, "first_hold_s", c.first_hold_min_s, c.first_hold_max_s);
  c.initial_hold_s = r.number("initial_hold_s", c.initial_hold_s, 0.0, 1e6);
  c.max_tilt_rad = r.number("max_tilt_deg", c.max_tilt_rad / kDegToRad, 0.0, 90.0) * kDegToRad;
  c.max_in_plane_rad =
      r.number("max_in_plane_deg", c.max_in_plane_rad / kDegToRad, 0.0, 180.0) * kDegToRad;
  r.finish();
  return c;
}

void parse_assistant(ConfigReader& r, SceneConfig& scene) {
  ConfigReader grasper = r.optional_object("grasper");
  scene.grasper = parse_grasper(grasper);

  AssistantMotionConfig& c = scene.assistant;
  const std::string script =
      r.choice("script", {"hold", "waypoints", "keyframes"}, std::string("waypoints"));
  c.script = script == "hold"        ? MotionScript::kHold
             : script == "keyframes" ? MotionScript::kKeyframes
                                     : MotionScript::kWaypoints;

  ConfigReader nominal = r.optional_object("nominal");
  c.p_W_nominal = vec3(nominal, "position_m", c.p_W_nominal);
  if (nominal.has("rpy_deg")) {
    if (nominal.has("in_plane_deg")) {
      nominal.fail("in_plane_deg", "give either rpy_deg (absolute) or in_plane_deg (facing)");
    }
    c.R_WN_nominal = rotation_from_rpy(vec3(nominal, "rpy_deg") * kDegToRad);
  } else {
    c.in_plane_rad = nominal.number("in_plane_deg", 0.0, -180.0, 180.0) * kDegToRad;
  }
  nominal.finish();

  ConfigReader waypoints = r.optional_object("waypoints");
  c.waypoints = parse_waypoints(waypoints);

  if (r.has("keyframes")) {
    std::vector<ConfigReader> keys = r.objects("keyframes");
    for (std::size_t i = 0; i < keys.size(); ++i) {
      ConfigReader& k = keys[i];
      Keyframe key;
      key.t_s = k.number("t_s", 0.0, 1e6);
      key.p_W = vec3(k, "position_m");
      key.rotation_N = vec3(k, "rotation_deg", Vector3::Zero()) * kDegToRad;
      if (i > 0 && !(key.t_s > c.keyframes.back().t_s)) {
        k.fail("t_s", "must be later than the previous keyframe's");
      }
      k.finish();
      c.keyframes.push_back(key);
    }
  }
  if (c.script == MotionScript::kKeyframes && c.keyframes.empty()) {
    r.fail("keyframes", "the keyframes script needs at least one keyframe");
  }

  ConfigReader tremor = r.optional_object("tremor");
  c.tremor = parse_tremor(tremor);
  check(r, "script", [&] { validate(c); });
  r.finish();
}

InstrumentConfig parse_instrument(ConfigReader& r) {
  InstrumentConfig c;
  ConfigReader jaw = r.optional_object("jaw");
  c.jaw.length_m = jaw.number("length_m", c.jaw.length_m, 1e-4, 0.1);
  c.jaw.width_m = jaw.number("width_m", c.jaw.width_m, 1e-4, 0.05);
  c.jaw.closed_below_rad = jaw.number("closed_below_rad", c.jaw.closed_below_rad, -1.0, 1.5);
  c.jaw.open_above_rad = jaw.number("open_above_rad", c.jaw.open_above_rad, -1.0, 1.5);
  if (!(c.jaw.open_above_rad > c.jaw.closed_below_rad)) {
    jaw.fail("open_above_rad", "must be greater than closed_below_rad");
  }
  c.jaw.finger_thickness_m = jaw.number("finger_thickness_m", c.jaw.finger_thickness_m, 1e-5, 0.02);
  c.jaw.contact_model = jaw.boolean("contact_model", c.jaw.contact_model);
  c.jaw.friction_coefficient =
      jaw.number("friction_coefficient", c.jaw.friction_coefficient, 0.0, 10.0);
  jaw.finish();
  c.shaft_radius_m = r.number("shaft_radius_m", c.shaft_radius_m, 1e-4, 0.05);
  r.finish();
  return c;
}

OutcomeThresholds parse_outcome(ConfigReader& r) {
  OutcomeThresholds c;
  c.suture_ready_arc_m = r.number("suture_ready_arc_m", c.suture_ready_arc_m, 1e-6, 1.0);
  c.suture_ready_plane_rad =
      r.number("suture_ready_plane_deg", c.suture_ready_plane_rad / kDegToRad, 1e-3, 180.0) *
      kDegToRad;
  c.missed_near_m = r.number("missed_near_m", c.missed_near_m, 1e-6, 1.0);
  r.finish();
  return c;
}

}  // namespace

Pose look_at(const Vector3& p_W_eye, const Vector3& p_W_target, const Vector3& up_W) {
  const Vector3 z = (p_W_target - p_W_eye).normalized();
  const Vector3 x = z.cross(up_W).normalized();  // image right; up_W x z would be left
  Pose X = Pose::Identity();
  X.linear().col(0) = x;
  X.linear().col(1) = z.cross(x);  // image down
  X.linear().col(2) = z;
  X.translation() = p_W_eye;
  return X;
}

Rotation rotation_from_rpy(const Vector3& rpy_rad) {
  return (Eigen::AngleAxisd(rpy_rad.z(), Vector3::UnitZ()) *
          Eigen::AngleAxisd(rpy_rad.y(), Vector3::UnitY()) *
          Eigen::AngleAxisd(rpy_rad.x(), Vector3::UnitX()))
      .toRotationMatrix();
}

Pose default_X_RW() {
  Pose X = Pose::Identity();
  X.linear() = rotation_from_rpy(Vector3(0.0, 0.0, 30.0 * kDegToRad));
  X.translation() = Vector3(-0.0233, -0.0633, -0.185);
  return X;
}

Pose default_X_WE() {
  return look_at(Vector3(0.0992, 0.0992, 0.0744), Vector3(0.05, 0.05, 0.035), Vector3::UnitZ());
}

void validate(const SceneConfig& c) {
  validate(c.workspace);
  validate(c.needle);
  validate(c.assistant);
  validate(c.instrument.jaw);
  validate(c.outcome);
  if (!(c.camera.stereo_baseline_m > 0.0)) {
    throw std::invalid_argument("camera stereo_baseline_m must be > 0");
  }
  if (!(c.grasper.hold_fraction >= 0.0 && c.grasper.hold_fraction <= 1.0)) {
    throw std::invalid_argument("grasper hold_fraction must be in [0, 1]");
  }
  if (!(c.grasper.jaw_length_m > 0.0 && c.grasper.jaw_width_m > 0.0 &&
        c.grasper.shaft_radius_m > 0.0 && c.grasper.shaft_length_m >= 0.0)) {
    throw std::invalid_argument("grasper sizes must be > 0");
  }
  if (!(c.instrument.shaft_radius_m > 0.0)) {
    throw std::invalid_argument("instrument shaft_radius_m must be > 0");
  }
  if (!(c.grasper.grip_force_n > 0.0)) {
    throw std::invalid_argument("grasper grip_force_n must be > 0");
  }
  if (!(c.grasper.friction_coefficient > 0.0)) {
    throw std::invalid_argument("grasper friction_coefficient must be > 0");
  }
  try {
    validate(needle_anchor(c.grasper, Needle(c.needle)));
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("grasper: ") + e.what());
  }
  for (const Pose* X : {&c.X_RW, &c.camera.X_WE}) {
    if (!is_rigid_transform(X->matrix(), 1e-6)) {
      throw std::invalid_argument("X_RW and X_WE must be rigid transforms");
    }
  }
}

NeedleAnchor needle_anchor(const AssistantGrasperConfig& g, const Needle& needle) {
  NeedleAnchor a;
  a.p_N = needle.point(g.hold_fraction * needle.arc_length());
  a.translational_stiffness_n_per_m = g.translational_stiffness_n_per_m;
  a.rotational_stiffness_nm_per_rad = g.rotational_stiffness_nm_per_rad;
  // Both jaws hold with friction mu * grip; against pivoting, a uniform pressure over the
  // jaw width w gives mu * grip * w / 4 per jaw.
  a.slip_force_n = 2.0 * g.friction_coefficient * g.grip_force_n;
  a.slip_torque_nm = 0.5 * g.friction_coefficient * g.grip_force_n * g.jaw_width_m;
  return a;
}

SceneConfig make_ideal(SceneConfig config) {
  config.instrument.jaw.contact_model = false;
  return config;
}

SceneConfig parse_scene_config(ConfigReader& section) {
  SceneConfig c;
  ConfigReader workspace = section.optional_object("workspace");
  c.workspace = parse_workspace(workspace);

  if (section.has("X_RW")) {
    ConfigReader pose = section.object("X_RW");
    c.X_RW = parse_pose(pose, false);
  }

  ConfigReader camera = section.optional_object("camera");
  if (camera.has("X_WE")) {
    ConfigReader pose = camera.object("X_WE");
    c.camera.X_WE = parse_pose(pose, true);
  }
  c.camera.stereo_baseline_m =
      camera.number("stereo_baseline_m", c.camera.stereo_baseline_m, 1e-4, 0.2);
  camera.finish();

  ConfigReader needle = section.optional_object("needle");
  c.needle = parse_needle(needle);

  ConfigReader assistant = section.optional_object("assistant");
  parse_assistant(assistant, c);

  ConfigReader instrument = section.optional_object("instrument");
  c.instrument = parse_instrument(instrument);

  ConfigReader outcome = section.optional_object("grasp_outcome");
  c.outcome = parse_outcome(outcome);

  section.finish();
  return c;
}

SceneConfig load_scene_config(const std::filesystem::path& path) {
  const nlohmann::json doc = load_json_file(path);
  ConfigReader root(doc, path.string());
  root.check_header("scene.schema.json", 1);
  return parse_scene_config(root);
}

std::filesystem::path default_scene_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "sim" / "scene.json";
}

}  // namespace needlepick::sim_world
