#include "firmware_sim/arm/arm_config.h"

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace needlepick::sim_arm {
namespace {

constexpr double kDeg = std::numbers::pi / 180.0;

AxisConfig outer_axis(double d_gain, double inertia) {
  AxisConfig a;
  a.p_gain = 120.0;
  a.d_gain = d_gain;
  a.inertia = inertia;
  a.viscous_friction = 0.05;
  a.coulomb_friction = 0.02;
  a.effort_limit = 4.0;
  a.tracking_tolerance = 0.5;
  a.encoder_resolution = 1e-5;
  a.position_noise = 5e-6;
  a.velocity_noise = 1e-4;
  a.move_velocity_limit = 90.0 * kDeg;
  a.move_acceleration_limit = 90.0 * kDeg;
  return a;
}

AxisConfig insertion_axis() {
  AxisConfig a;
  a.p_gain = 6000.0;
  a.d_gain = 200.0;
  a.inertia = 1.8;
  a.viscous_friction = 5.0;
  a.coulomb_friction = 0.3;
  a.effort_limit = 40.0;
  a.tracking_tolerance = 0.05;
  a.encoder_resolution = 1e-6;
  a.position_noise = 5e-7;
  a.velocity_noise = 1e-5;
  a.move_velocity_limit = 0.2;
  a.move_acceleration_limit = 0.2;
  return a;
}

AxisConfig wrist_axis() {
  AxisConfig a;
  a.p_gain = 6.0;
  a.d_gain = 0.09;
  a.inertia = 3.4e-4;
  a.viscous_friction = 1e-3;
  a.coulomb_friction = 2e-4;
  a.effort_limit = 0.3;
  a.tracking_tolerance = 0.6;
  a.encoder_resolution = 5e-5;
  a.position_noise = 2e-5;
  a.velocity_noise = 5e-4;
  a.move_velocity_limit = 1080.0 * kDeg;
  a.move_acceleration_limit = 720.0 * kDeg;
  return a;
}

template <std::size_t N>
std::array<double, N> to_std_array(const std::vector<double>& v) {
  std::array<double, N> out{};
  for (std::size_t i = 0; i < N; ++i) out[i] = v[i];
  return out;
}

template <std::size_t N>
std::array<double, N> bounded_numbers(ConfigReader& r, std::string_view key, double lower,
                                      double upper) {
  const std::vector<double> v = r.numbers(key, N);
  for (std::size_t i = 0; i < v.size(); ++i) {
    if (!(v[i] >= lower && v[i] <= upper)) {
      throw ConfigError(
          r.file(), r.pointer_of(key) + "/" + std::to_string(i),
          "must be in [" + std::to_string(lower) + ", " + std::to_string(upper) + "]");
    }
  }
  return to_std_array<N>(v);
}

void parse_arm_error(ConfigReader& arm, ArmErrorConfig& e) {
  ConfigReader r = arm.optional_object("error");
  e.arm_seed = r.integer("arm_seed", e.arm_seed, 0, 2147483647);

  ConfigReader o = r.optional_object("joint_offsets");
  e.joint_offsets.enabled = o.boolean("enabled", e.joint_offsets.enabled);
  if (o.has("std")) e.joint_offsets.std_dev = bounded_numbers<kPsmJointCount>(o, "std", 0.0, 0.1);
  e.joint_offsets.insertion_scale_std =
      o.number("insertion_scale_std", e.joint_offsets.insertion_scale_std, 0.0, 0.1);
  o.finish();

  ConfigReader b = r.optional_object("backlash");
  e.backlash.enabled = b.boolean("enabled", e.backlash.enabled);
  if (b.has("width")) e.backlash.width = bounded_numbers<kPsmJointCount>(b, "width", 0.0, 0.2);
  b.finish();

  ConfigReader c = r.optional_object("cable_stretch");
  e.cable_stretch.enabled = c.boolean("enabled", e.cable_stretch.enabled);
  if (c.has("compliance")) {
    e.cable_stretch.compliance = bounded_numbers<3>(c, "compliance", 0.0, 1.0);
  }
  if (c.has("gravity_load")) {
    e.cable_stretch.gravity_load = bounded_numbers<3>(c, "gravity_load", 0.0, 1000.0);
  }
  if (c.has("gravity_R")) {
    const std::array<double, 3> g = c.fixed_numbers<3>("gravity_R");
    const Vector3 v(g[0], g[1], g[2]);
    if (!(v.norm() > 1e-9)) c.fail("gravity_R", "must not be zero");
    const Vector3 n = v.normalized();
    e.cable_stretch.gravity_R = {n.x(), n.y(), n.z()};
  }
  c.finish();

  ConfigReader j = r.optional_object("jaw_coupling");
  e.jaw_coupling.enabled = j.boolean("enabled", e.jaw_coupling.enabled);
  e.jaw_coupling.wrist_pitch_std =
      j.number("wrist_pitch_std", e.jaw_coupling.wrist_pitch_std, 0.0, 0.5);
  e.jaw_coupling.wrist_yaw_std = j.number("wrist_yaw_std", e.jaw_coupling.wrist_yaw_std, 0.0, 0.5);
  j.finish();
  r.finish();
}

void parse_axis(ConfigReader& r, int axis, AxisConfig& a) {
  const std::string expected(kAxisNames[static_cast<std::size_t>(axis)]);
  // The name is optional and only there for the reader of the file; when present it must match
  // the position, so that a reordered array is caught instead of silently swapping joints.
  if (r.has("name") && r.string("name") != expected) {
    r.fail("name", "entry " + std::to_string(axis) + " must be '" + expected + "'");
  }
  a.p_gain = r.number("p_gain", a.p_gain, 0.0, 1e6);
  a.d_gain = r.number("d_gain", a.d_gain, 0.0, 1e5);
  a.inertia = r.number("inertia", a.inertia, 1e-7, 1e3);
  a.viscous_friction = r.number("viscous_friction", a.viscous_friction, 0.0, 1e4);
  a.coulomb_friction = r.number("coulomb_friction", a.coulomb_friction, 0.0, 1e3);
  a.effort_limit = r.number("effort_limit", a.effort_limit, 1e-6, 1e4);
  a.tracking_tolerance = r.number("tracking_tolerance", a.tracking_tolerance, 1e-6, 10.0);
  a.encoder_resolution = r.number("encoder_resolution", a.encoder_resolution, 0.0, 0.1);
  a.position_noise = r.number("position_noise", a.position_noise, 0.0, 0.1);
  a.velocity_noise = r.number("velocity_noise", a.velocity_noise, 0.0, 10.0);
  a.move_velocity_limit = r.number("move_velocity_limit", a.move_velocity_limit, 1e-6, 100.0);
  a.move_acceleration_limit =
      r.number("move_acceleration_limit", a.move_acceleration_limit, 1e-6, 1000.0);
  r.finish();
}

}  // namespace

AxisConfig default_axis_config(int axis) {
  switch (axis) {
    case 0:
      return outer_axis(6.0, 0.08);
    case 1:
      return outer_axis(5.0, 0.055);
    case 2:
      return insertion_axis();
    default:
      return wrist_axis();
  }
}

std::array<AxisConfig, kArmAxisCount> ArmConfig::default_axes() {
  std::array<AxisConfig, kArmAxisCount> axes;
  for (int i = 0; i < kArmAxisCount; ++i)
    axes[static_cast<std::size_t>(i)] = default_axis_config(i);
  return axes;
}

ArmConfig parse_arm_config(ConfigReader& section, const std::filesystem::path& base_dir,
                           const std::filesystem::path& config_dir) {
  ArmConfig cfg;
  if (section.has("kinematics")) {
    const std::filesystem::path p = section.string("kinematics");
    cfg.kinematics_file = p.is_absolute() ? p : base_dir / p;
    if (!std::filesystem::exists(cfg.kinematics_file)) {
      section.fail("kinematics",
                   "kinematics file " + cfg.kinematics_file.string() + " does not exist");
    }
  } else {
    cfg.kinematics_file = default_psm_kinematics_path(config_dir);
  }
  cfg.pid_rate_hz = section.integer("pid_rate_hz", cfg.pid_rate_hz, 100, 20000);
  cfg.plant_substeps = section.integer("plant_substeps", cfg.plant_substeps, 1, 64);
  cfg.watchdog_timeout_s = section.number("watchdog_timeout_s", cfg.watchdog_timeout_s, 1e-3, 10.0);
  cfg.power_on_time_s = section.number("power_on_time_s", cfg.power_on_time_s, 0.0, 30.0);
  if (section.has("initial_joints")) {
    cfg.initial_joints = section.fixed_numbers<kPsmJointCount>("initial_joints");
  }
  cfg.initial_jaw_rad = section.number("initial_jaw_rad", cfg.initial_jaw_rad, -3.2, 3.2);
  if (section.has("home_joints")) {
    cfg.home_joints = section.fixed_numbers<kPsmJointCount>("home_joints");
  }
  cfg.home_jaw_rad = section.number("home_jaw_rad", cfg.home_jaw_rad, -3.2, 3.2);
  cfg.servo_feedforward_max_gap_s =
      section.number("servo_feedforward_max_gap_s", cfg.servo_feedforward_max_gap_s, 0.0, 1.0);

  if (section.has("axes")) {
    std::vector<ConfigReader> axes = section.objects("axes", kArmAxisCount);
    for (int i = 0; i < kArmAxisCount; ++i) {
      parse_axis(axes[static_cast<std::size_t>(i)], i, cfg.axes[static_cast<std::size_t>(i)]);
    }
  }

  parse_arm_error(section, cfg.error);
  section.finish();
  return cfg;
}

JudgeConfig parse_judge_config(ConfigReader& section) {
  JudgeConfig cfg;
  if (section.has("velocity_limits")) {
    const std::vector<double> v = section.numbers("velocity_limits", kArmAxisCount);
    for (std::size_t i = 0; i < v.size(); ++i) {
      if (!(v[i] > 0.0)) {
        throw ConfigError(section.file(),
                          section.pointer_of("velocity_limits") + "/" + std::to_string(i),
                          "must be positive");
      }
    }
    cfg.velocity_limits = to_std_array<kArmAxisCount>(v);
  }
  cfg.velocity_tolerance = section.number("velocity_tolerance", cfg.velocity_tolerance, 0.0, 10.0);
  cfg.step_window_s = section.number("step_window_s", cfg.step_window_s, 1e-4, 1.0);
  cfg.max_events = section.integer("max_events", cfg.max_events, 0, 100000);
  if (section.has("workspace_planes")) {
    std::vector<ConfigReader> planes = section.objects("workspace_planes");
    for (ConfigReader& p : planes) {
      ForbiddenHalfSpace plane;
      const std::array<double, 3> point = p.fixed_numbers<3>("point");
      const std::array<double, 3> normal = p.fixed_numbers<3>("normal");
      plane.p_R_point = Vector3(point[0], point[1], point[2]);
      const Vector3 n(normal[0], normal[1], normal[2]);
      if (!(n.norm() > 1e-9)) p.fail("normal", "must not be zero");
      plane.n_R_outward = n.normalized();
      p.finish();
      cfg.workspace_planes.push_back(plane);
    }
  }
  section.finish();
  return cfg;
}

FirmwareSimConfig parse_firmware_sim_config(const nlohmann::json& doc, const std::string& file,
                                            const std::filesystem::path& base_dir,
                                            const std::filesystem::path& config_dir) {
  ConfigReader root(doc, file);
  root.check_header("firmware_sim.schema.json", 1);
  FirmwareSimConfig cfg;
  ConfigReader arm = root.optional_object("arm");
  cfg.arm = parse_arm_config(arm, base_dir, config_dir);
  ConfigReader judge = root.optional_object("judge");
  cfg.judge = parse_judge_config(judge);
  // The scene model reads its own section; here it is only marked as read (not finish()ed), so
  // the arm loads files that already carry a scene.
  root.optional_object("scene");
  if (root.has("scene_config")) {
    cfg.scene_file = base_dir / root.string("scene_config");
    if (!std::filesystem::exists(cfg.scene_file)) {
      root.fail("scene_config", "file " + cfg.scene_file.string() + " does not exist");
    }
  }
  root.finish();
  return cfg;
}

bool ForbiddenHalfSpace::contains(const Vector3& p_R) const {
  const Vector3 d = p_R - p_R_point;
  if (n_R_outward.dot(d) >= 0.0) return false;
  if (extent_u_m > 0.0) {
    const double u = u_R.dot(d);
    if (u < 0.0 || u > extent_u_m) return false;
  }
  if (extent_v_m > 0.0) {
    const double v = v_R.dot(d);
    if (v < 0.0 || v > extent_v_m) return false;
  }
  return true;
}

PsmKinematicsConfig load_arm_kinematics(const ArmConfig& arm) {
  if (arm.kinematics_file.empty()) {
    throw std::invalid_argument("arm.kinematics_file is empty (parse_arm_config sets it)");
  }
  return load_psm_kinematics(arm.kinematics_file);
}

void check_arm_against_kinematics(const ArmConfig& arm, const PsmKinematicsConfig& kinematics,
                                  const std::string& file) {
  const auto check = [&](const char* field, int index, double value, double lower, double upper) {
    if (!(value >= lower && value <= upper)) {
      std::string where = std::string("/arm/") + field;
      if (index >= 0) where += "/" + std::to_string(index);
      throw ConfigError(file, where,
                        "value " + std::to_string(value) + " is outside the joint limits [" +
                            std::to_string(lower) + ", " + std::to_string(upper) + "]");
    }
  };
  for (int i = 0; i < kPsmJointCount; ++i) {
    const auto u = static_cast<std::size_t>(i);
    const DhRow& row = kinematics.joints[u];
    check("initial_joints", i, arm.initial_joints[u], row.lower, row.upper);
    check("home_joints", i, arm.home_joints[u], row.lower, row.upper);
  }
  check("initial_jaw_rad", -1, arm.initial_jaw_rad, kinematics.jaw_lower_rad,
        kinematics.jaw_upper_rad);
  check("home_jaw_rad", -1, arm.home_jaw_rad, kinematics.jaw_lower_rad, kinematics.jaw_upper_rad);
}

void scale_arm_error(ArmErrorConfig& error, double factor) {
  for (double& s : error.joint_offsets.std_dev) s *= factor;
  error.joint_offsets.insertion_scale_std *= factor;
  for (double& w : error.backlash.width) w *= factor;
  for (double& c : error.cable_stretch.compliance) c *= factor;
  error.jaw_coupling.wrist_pitch_std *= factor;
  error.jaw_coupling.wrist_yaw_std *= factor;
}

void make_ideal(ArmConfig& arm) {
  arm.error.joint_offsets.enabled = false;
  arm.error.backlash.enabled = false;
  arm.error.cable_stretch.enabled = false;
  arm.error.jaw_coupling.enabled = false;
}

void make_ideal(FirmwareSimConfig& config) { make_ideal(config.arm); }

FirmwareSimConfig load_firmware_sim_config(const std::filesystem::path& path,
                                           const std::filesystem::path& config_dir) {
  const nlohmann::json doc = load_json_file(path);
  return parse_firmware_sim_config(doc, path.string(), path.parent_path(), config_dir);
}

}  // namespace needlepick::sim_arm
