#include "control/task_config.h"

#include <cmath>
#include <stdexcept>
#include <string>

#include "core/config.h"

namespace needlepick::control {
namespace {

constexpr const char* kSchemaName = "task.schema.json";
constexpr int kVersion = 1;

void require(bool ok, const std::string& field, const char* problem) {
  if (!ok) throw std::invalid_argument("task config: " + field + ": " + problem);
}

template <std::size_t N>
std::array<double, N> numbers_or(ConfigReader& r, std::string_view key,
                                 const std::array<double, N>& fallback, double min, double max) {
  if (!r.has(key)) return fallback;
  const std::array<double, N> v = r.fixed_numbers<N>(key);
  for (double x : v) {
    if (!(x >= min && x <= max)) {
      r.fail(key, "values must be in [" + std::to_string(min) + ", " + std::to_string(max) + "]");
    }
  }
  return v;
}

}  // namespace

void validate(const TaskConfig& c) {
  const PbvsConfig& p = c.pbvs;
  require(p.gain_at_zero_per_s > 0.0, "pbvs.gain_at_zero_per_s", "must be > 0");
  require(p.gain_at_infinity_per_s > 0.0 && p.gain_at_infinity_per_s <= p.gain_at_zero_per_s,
          "pbvs.gain_at_infinity_per_s", "must be in (0, gain_at_zero_per_s]");
  require(p.gain_slope_at_zero_per_s_m >= 0.0, "pbvs.gain_slope_at_zero_per_s_m", "must be >= 0");
  require(p.max_speed_m_s > 0.0, "pbvs.max_speed_m_s", "must be > 0");
  require(p.max_acceleration_m_s2 > 0.0, "pbvs.max_acceleration_m_s2", "must be > 0");
  require(std::isfinite(c.follow.offset_W_z_m) && c.follow.offset_W_z_m >= 0.005,
          "follow.offset_W_z_m", "must be >= 0.005");
  require(c.stationarity.window_s > 0.0, "stationarity.window_s", "must be > 0");
  require(c.stationarity.max_motion_m > 0.0, "stationarity.max_motion_m", "must be > 0");
  require(c.stationarity.replan_motion_m > 0.0, "stationarity.replan_motion_m", "must be > 0");
  require(c.stationarity.newest_max_age_s > 0.0, "stationarity.newest_max_age_s", "must be > 0");
  const GraspConfig& g = c.grasp;
  require(g.arc_fraction_from_tip > 0.0 && g.arc_fraction_from_tip < 1.0,
          "grasp.arc_fraction_from_tip", "must be in (0, 1)");
  require(g.jaw_depth_m >= 0.0 && g.jaw_depth_m < 0.01, "grasp.jaw_depth_m",
          "must be in [0, 0.01)");
  require(g.pre_grasp_distance_m > 0.0, "grasp.pre_grasp_distance_m", "must be > 0");
  require(g.jaw_open_rad > 0.2 && g.jaw_open_rad <= 1.396, "grasp.jaw_open_rad",
          "must be in (0.2, 1.396]");
  require(g.jaw_closed_rad >= -0.698 && g.jaw_closed_rad < 0.05, "grasp.jaw_closed_rad",
          "must be in [-0.698, 0.05)");
  require(g.max_tilt_rad >= 0.0 && g.max_twist_rad >= 0.0, "grasp.max_tilt_rad",
          "search bounds must be >= 0");
  require(g.search_step_rad > 0.0, "grasp.search_step_rad", "must be > 0");
  const MotionConfig& m = c.motion;
  for (int i = 0; i < kPsmJointCount; ++i) {
    require(m.max_velocity[static_cast<std::size_t>(i)] > 0.0,
            "motion.max_velocity[" + std::to_string(i) + "]", "must be > 0");
    require(m.max_acceleration[static_cast<std::size_t>(i)] > 0.0,
            "motion.max_acceleration[" + std::to_string(i) + "]", "must be > 0");
    require(c.joint_control.max_velocity[static_cast<std::size_t>(i)] > 0.0,
            "joint_control.max_velocity[" + std::to_string(i) + "]", "must be > 0");
  }
  require(m.approach_speed_m_s > 0.0, "motion.approach_speed_m_s", "must be > 0");
  require(m.jaw_open_s > 0.0 && m.jaw_close_s > 0.0, "motion.jaw_open_s", "jaw times must be > 0");
  require(m.lift_m >= 0.0, "motion.lift_m", "must be >= 0");
  require(m.home_W_m.allFinite(), "motion.home_W_m", "must be finite");
  require(m.align_tolerance_m > 0.0, "motion.align_tolerance_m", "must be > 0");
  require(m.align_timeout_s > 0.0, "motion.align_timeout_s", "must be > 0");
  require(c.tool_loop.filter_gain > 0.0 && c.tool_loop.filter_gain <= 1.0, "tool_loop.filter_gain",
          "must be in (0, 1]");
  require(c.tool_loop.max_correction_m > 0.0, "tool_loop.max_correction_m", "must be > 0");
  require(c.tool_loop.max_age_s > 0.0, "tool_loop.max_age_s", "must be > 0");
  require(c.safety.needle_max_age_s > 0.0, "safety.needle_max_age_s", "must be > 0");
  require(c.safety.robot_max_age_s > 0.0, "safety.robot_max_age_s", "must be > 0");
  require(c.safety.task_timeout_s > 0.0, "safety.task_timeout_s", "must be > 0");
  require(c.joint_control.max_jaw_velocity_rad_s > 0.0, "joint_control.max_jaw_velocity_rad_s",
          "must be > 0");
  require(c.joint_control.target_max_age_s > 0.0, "joint_control.target_max_age_s", "must be > 0");
}

std::filesystem::path default_task_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "task.json";
}

TaskConfig load_task_config(const std::filesystem::path& path) {
  return parse_task_config(load_json_file(path), path.string());
}

namespace {

// One section of config/task.json each; r.finish() refuses unknown fields.
void read_section(ConfigReader r, PbvsConfig& p) {
  p.gain_at_zero_per_s = r.number("gain_at_zero_per_s", p.gain_at_zero_per_s, 1e-3, 1e3);
  p.gain_at_infinity_per_s =
      r.number("gain_at_infinity_per_s", p.gain_at_infinity_per_s, 1e-3, 1e3);
  p.gain_slope_at_zero_per_s_m =
      r.number("gain_slope_at_zero_per_s_m", p.gain_slope_at_zero_per_s_m, 0.0, 1e6);
  p.max_speed_m_s = r.number("max_speed_m_s", p.max_speed_m_s, 1e-4, 1.0);
  p.max_acceleration_m_s2 = r.number("max_acceleration_m_s2", p.max_acceleration_m_s2, 1e-3, 50.0);
  r.finish();
}

void read_section(ConfigReader r, FollowConfig& f) {
  f.offset_W_z_m = r.number("offset_W_z_m", f.offset_W_z_m, 0.005, 0.2);
  r.finish();
}

void read_section(ConfigReader r, StationarityConfig& s) {
  s.window_s = r.number("window_s", s.window_s, 0.04, 10.0);
  s.max_motion_m = r.number("max_motion_m", s.max_motion_m, 1e-5, 0.05);
  s.replan_motion_m = r.number("replan_motion_m", s.replan_motion_m, 1e-4, 0.05);
  s.newest_max_age_s = r.number("newest_max_age_s", s.newest_max_age_s, 1e-3, 5.0);
  r.finish();
}

void read_section(ConfigReader r, GraspConfig& g) {
  g.arc_fraction_from_tip = r.number("arc_fraction_from_tip", g.arc_fraction_from_tip, 0.01, 0.99);
  g.jaw_depth_m = r.number("jaw_depth_m", g.jaw_depth_m, 0.0, 0.0099);
  g.pre_grasp_distance_m = r.number("pre_grasp_distance_m", g.pre_grasp_distance_m, 0.001, 0.05);
  g.jaw_open_rad = r.number("jaw_open_rad", g.jaw_open_rad, 0.21, 1.396);
  g.jaw_closed_rad = r.number("jaw_closed_rad", g.jaw_closed_rad, -0.698, 0.049);
  g.max_tilt_rad = r.number("max_tilt_rad", g.max_tilt_rad, 0.0, 1.5);
  g.max_twist_rad = r.number("max_twist_rad", g.max_twist_rad, 0.0, 3.2);
  g.search_step_rad = r.number("search_step_rad", g.search_step_rad, 0.005, 0.5);
  r.finish();
}

void read_section(ConfigReader r, MotionConfig& m) {
  m.max_velocity = numbers_or<kPsmJointCount>(r, "max_velocity", m.max_velocity, 1e-4, 50.0);
  m.max_acceleration =
      numbers_or<kPsmJointCount>(r, "max_acceleration", m.max_acceleration, 1e-4, 100.0);
  m.approach_speed_m_s = r.number("approach_speed_m_s", m.approach_speed_m_s, 1e-4, 0.2);
  m.jaw_open_s = r.number("jaw_open_s", m.jaw_open_s, 0.01, 5.0);
  m.jaw_close_s = r.number("jaw_close_s", m.jaw_close_s, 0.01, 5.0);
  m.lift_m = r.number("lift_m", m.lift_m, 0.0, 0.05);
  if (r.has("home_W_m")) {
    const auto h =
        numbers_or<3>(r, "home_W_m", {m.home_W_m.x(), m.home_W_m.y(), m.home_W_m.z()}, -1.0, 1.0);
    m.home_W_m = Vector3(h[0], h[1], h[2]);
  }
  m.align_tolerance_m = r.number("align_tolerance_m", m.align_tolerance_m, 1e-5, 0.01);
  m.align_timeout_s = r.number("align_timeout_s", m.align_timeout_s, 0.01, 10.0);
  r.finish();
}

void read_section(ConfigReader r, ToolLoopConfig& t) {
  t.enabled = r.boolean("enabled", t.enabled);
  t.filter_gain = r.number("filter_gain", t.filter_gain, 1e-3, 1.0);
  t.max_correction_m = r.number("max_correction_m", t.max_correction_m, 1e-4, 0.05);
  t.max_age_s = r.number("max_age_s", t.max_age_s, 1e-3, 10.0);
  t.max_frame_age_s = r.number("max_frame_age_s", t.max_frame_age_s, 1e-3, 5.0);
  t.jaw_length_m = r.number("jaw_length_m", t.jaw_length_m, 0.001, 0.05);
  r.finish();
}

void read_section(ConfigReader r, SafetyConfig& s) {
  s.needle_max_age_s = r.number("needle_max_age_s", s.needle_max_age_s, 1e-3, 5.0);
  s.robot_max_age_s = r.number("robot_max_age_s", s.robot_max_age_s, 1e-3, 5.0);
  s.min_tip_height_W_m = r.number("min_tip_height_W_m", s.min_tip_height_W_m, -0.01, 0.05);
  s.task_timeout_s = r.number("task_timeout_s", s.task_timeout_s, 0.1, 600.0);
  r.finish();
}

void read_section(ConfigReader r, JointControlConfig& j) {
  j.max_velocity = numbers_or<kPsmJointCount>(r, "max_velocity", j.max_velocity, 1e-4, 50.0);
  j.max_jaw_velocity_rad_s =
      r.number("max_jaw_velocity_rad_s", j.max_jaw_velocity_rad_s, 1e-3, 100.0);
  j.target_max_age_s = r.number("target_max_age_s", j.target_max_age_s, 1e-3, 5.0);
  r.finish();
}

}  // namespace

TaskConfig parse_task_config(const nlohmann::json& doc, const std::string& file) {
  ConfigReader root(doc, file);
  root.check_header(kSchemaName, kVersion);
  TaskConfig c;
  read_section(root.optional_object("pbvs"), c.pbvs);
  read_section(root.optional_object("follow"), c.follow);
  read_section(root.optional_object("stationarity"), c.stationarity);
  read_section(root.optional_object("grasp"), c.grasp);
  read_section(root.optional_object("motion"), c.motion);
  read_section(root.optional_object("tool_loop"), c.tool_loop);
  read_section(root.optional_object("safety"), c.safety);
  read_section(root.optional_object("joint_control"), c.joint_control);
  root.finish();
  try {
    validate(c);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(file, "", e.what());
  }
  return c;
}

}  // namespace needlepick::control
