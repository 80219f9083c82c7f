// Parameters of the PSM kinematic chain, read from config/robot/psm_*.json.
#pragma once

#include <array>
#include <filesystem>
#include <string>

#include "core/config.h"
#include "core/frames.h"
#include "core/joints.h"

namespace needlepick {

enum class JointType { kRevolute, kPrismatic };

/// One row of the modified (Craig) Denavit-Hartenberg table. The row's transform is
/// RotX(alpha)·TransX(a)·RotZ(theta + offset + q)·TransZ(d) for a revolute joint and
/// RotX(alpha)·TransX(a)·RotZ(theta)·TransZ(d + offset + q) for a prismatic one.
struct DhRow {
  std::string name;
  JointType type = JointType::kRevolute;
  double alpha_rad = 0.0;
  double a_m = 0.0;
  double theta_rad = 0.0;
  double d_m = 0.0;
  /// Added to the joint variable: rad (revolute) or m (prismatic).
  double offset = 0.0;
  /// Joint limits on q: rad (revolute) or m (prismatic).
  double lower = 0.0;
  double upper = 0.0;
};

/// Safety rules around the remote centre of motion (dVRK conventions).
struct RcmRules {
  /// IK refuses solutions whose insertion joint q3 is below this. As in the dVRK, the rule is
  /// on the joint value: with L_tool - L_rcc = -15.6 mm, q3 = 45 mm puts the frame-4 origin
  /// 29.4 mm and the jaw tip ~49 mm past the RCM. Unit: m. Default 0.045.
  double min_insertion_ik_m = 0.045;
  /// Cartesian control is refused while the measured insertion joint is below this. Unit: m.
  /// Default 0.043.
  double min_insertion_cartesian_m = 0.043;
  /// IK fails for goals (frame K) closer than this to the RCM. Unit: m. Default 0.001.
  double min_goal_distance_m = 0.001;
};

/// Damped-least-squares IK settings (dVRK-style, Buss 2004; paper eq. for Δθ).
struct DlsOptions {
  /// Damping λ of Δq = Jᵀ(JJᵀ + λ²I)⁻¹e; the error mixes m and rad. Default 0.01.
  double damping = 0.01;
  /// Iteration cap. Default 200.
  int max_iterations = 200;
  /// Largest joint step per iteration: rad for revolute joints (m for insertion is scaled by
  /// 0.1). Default 0.2.
  double max_step = 0.2;
  /// Convergence thresholds on the residual. Units: m and rad. Defaults 1e-9 m, 1e-9 rad.
  double position_tolerance_m = 1e-9;
  double rotation_tolerance_rad = 1e-9;
};

struct PsmKinematicsConfig {
  std::string name;
  std::array<DhRow, kPsmJointCount> joints;
  /// Pure rotation appended after row 6 (dVRK `tooltip_offset`, "ISI convention"); the result
  /// is frame K, dVRK's `local/measured_cp`.
  Rotation R_6K = Rotation::Identity();
  /// Jaw tip T is this far along K's z axis. Unit: m. Default 0.0102.
  double jaw_tip_offset_m = 0.0102;
  /// Jaw opening limits. Unit: rad. Defaults -0.698 .. 1.396.
  double jaw_lower_rad = -0.698;
  double jaw_upper_rad = 1.396;
  RcmRules rcm;
  DlsOptions dls;
  /// Solutions must reproduce the goal within these to count. Units: m, rad.
  /// Defaults 1e-6 m and 1e-6 rad.
  double acceptance_position_m = 1e-6;
  double acceptance_rotation_rad = 1e-6;
};

/// Reads and validates a PSM kinematics file; throws ConfigError naming file and field.
PsmKinematicsConfig load_psm_kinematics(const std::filesystem::path& path);
/// Same, from an already parsed document (`file` names it in errors).
PsmKinematicsConfig parse_psm_kinematics(const nlohmann::json& doc, const std::string& file);

/// The shipped Classic PSM with Large Needle Driver 400006: robot/psm_lnd400006.json of the
/// configuration directory `config_dir`.
std::filesystem::path default_psm_kinematics_path(const std::filesystem::path& config_dir);

}  // namespace needlepick
