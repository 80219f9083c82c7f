#include "kinematics/psm_kinematics_config.h"

#include <cmath>

namespace needlepick {

std::filesystem::path default_psm_kinematics_path(const std::filesystem::path& config_dir) {
  return config_dir / "robot" / "psm_lnd400006.json";
}

PsmKinematicsConfig parse_psm_kinematics(const nlohmann::json& doc, const std::string& file) {
  ConfigReader root(doc, file);
  root.check_header("psm_kinematics.schema.json", 1);
  PsmKinematicsConfig cfg;
  cfg.name = root.string("name");
  root.choice("convention", {"modified"});

  constexpr double kAngleBound = 2.0 * 3.14159265358979323846;
  std::vector<ConfigReader> rows = root.objects("joints", kPsmJointCount);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    ConfigReader& r = rows[i];
    DhRow& row = cfg.joints[i];
    row.name = r.string("name");
    row.type = r.choice("type", {"revolute", "prismatic"}) == "revolute" ? JointType::kRevolute
                                                                         : JointType::kPrismatic;
    row.alpha_rad = r.number("alpha", -kAngleBound, kAngleBound);
    row.a_m = r.number("a", -1.0, 1.0);
    row.theta_rad = r.number("theta", 0.0, -kAngleBound, kAngleBound);
    row.d_m = r.number("d", -1.0, 1.0);
    row.offset = r.number("offset", 0.0, -kAngleBound, kAngleBound);
    row.lower = r.number("lower", -2.0 * kAngleBound, 2.0 * kAngleBound);
    row.upper = r.number("upper", -2.0 * kAngleBound, 2.0 * kAngleBound);
    if (row.upper <= row.lower) r.fail("upper", "must be greater than 'lower'");
    r.finish();
  }
  if (cfg.joints[kInsertionJoint].type != JointType::kPrismatic) {
    root.fail("joints", "joint 3 (insertion) must be prismatic for a PSM");
  }

  const std::vector<double> m = root.numbers("tooltip_offset", 16);
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) M(r, c) = m[static_cast<std::size_t>(4 * r + c)];
  }
  if (!is_rigid_transform(M, 1e-9) || M.topRightCorner<3, 1>().norm() > 0.0) {
    root.fail("tooltip_offset", "must be a pure rotation (16 numbers, row-major)");
  }
  cfg.R_6K = M.topLeftCorner<3, 3>();

  cfg.jaw_tip_offset_m = root.number("jaw_tip_offset_m", 0.0102, 0.0, 0.05);
  ConfigReader jaw = root.object("jaw");
  cfg.jaw_lower_rad = jaw.number("lower", -3.2, 3.2);
  cfg.jaw_upper_rad = jaw.number("upper", -3.2, 3.2);
  if (cfg.jaw_upper_rad <= cfg.jaw_lower_rad) jaw.fail("upper", "must be greater than 'lower'");
  jaw.finish();

  ConfigReader rcm = root.optional_object("rcm");
  cfg.rcm.min_insertion_ik_m = rcm.number("min_insertion_ik_m", 0.045, 0.0, 0.3);
  cfg.rcm.min_insertion_cartesian_m = rcm.number("min_insertion_cartesian_m", 0.043, 0.0, 0.3);
  cfg.rcm.min_goal_distance_m = rcm.number("min_goal_distance_m", 0.001, 0.0, 0.3);
  rcm.finish();

  ConfigReader ik = root.optional_object("ik");
  cfg.dls.damping = ik.number("dls_damping", 0.01, 1e-9, 10.0);
  cfg.dls.max_iterations = ik.integer("dls_max_iterations", 200, 1, 100000);
  cfg.dls.max_step = ik.number("dls_max_step", 0.2, 1e-6, 10.0);
  cfg.dls.position_tolerance_m = ik.number("dls_position_tolerance_m", 1e-9, 1e-15, 1e-2);
  cfg.dls.rotation_tolerance_rad = ik.number("dls_rotation_tolerance_rad", 1e-9, 1e-15, 1e-1);
  cfg.acceptance_position_m = ik.number("acceptance_position_m", 1e-6, 1e-12, 1e-2);
  cfg.acceptance_rotation_rad = ik.number("acceptance_rotation_rad", 1e-6, 1e-12, 1e-1);
  ik.finish();

  root.finish();
  return cfg;
}

PsmKinematicsConfig load_psm_kinematics(const std::filesystem::path& path) {
  return parse_psm_kinematics(load_json_file(path), path.string());
}

}  // namespace needlepick
