// Kinematics of the dVRK Classic PSM: forward kinematics to frame K (dVRK `local/measured_cp`)
// and the jaw tip T, Jacobians, and inverse kinematics both in closed form (the paper's analytic
// solution for the first three joints, derived properly, plus a closed-form wrist) and by
// damped least squares as the dVRK does. All poses are in frame R (the RCM); SI units.
#pragma once

#include <array>
#include <string>
#include <vector>

#include "core/frames.h"
#include "core/joints.h"
#include "core/status.h"
#include "kinematics/psm_kinematics_config.h"

namespace needlepick {

/// 6x6 Jacobian, rows [linear (m/s); angular (rad/s)], one column per joint.
using Jacobian = Eigen::Matrix<double, 6, kPsmJointCount>;

enum class IkMethod { kClosedForm, kDampedLeastSquares };
std::string_view ik_method_name(IkMethod method);

struct IkSolution {
  JointPositions joints;
  /// Residuals of FK(joints) against the goal. Units: m, rad.
  double position_error_m = 0.0;
  double rotation_error_rad = 0.0;
  IkMethod method = IkMethod::kClosedForm;
  /// Closed form: which analytic branch was used ("B" within limits; "B'", "A", "A'"); DLS: empty.
  std::string branch;
  /// DLS iterations (0 for the closed form).
  int iterations = 0;
};

/// The analytic solutions of the first three joints for a wrist point (frame 4 origin) at
/// `p_R` (paper eq. for θ^A and θ^B, in atan2 form). As in the paper, branch B inserts the
/// instrument (+|p|) and is the one within limits; branch A reaches the same shaft line with
/// the insertion reversed and the pitch mirrored (θ2 + π). Each has a primed twin with yaw + π.
struct ArmSolution {
  std::string branch;
  double outer_yaw_rad = 0.0;
  double outer_pitch_rad = 0.0;
  double insertion_m = 0.0;
};

class PsmModel {
 public:
  explicit PsmModel(PsmKinematicsConfig config);

  const PsmKinematicsConfig& config() const { return config_; }

  /// X_RK: frame K in R, exactly dVRK's `local/measured_cp`.
  Pose forward(const JointPositions& q) const;
  /// X_RT: the jaw tip, `jaw_tip_offset_m` along K's z axis.
  Pose forward_tool_tip(const JointPositions& q) const;
  /// Frames 1..6 of the DH chain followed by K, all in R.
  std::array<Pose, kPsmJointCount + 1> frames(const JointPositions& q) const;

  /// Linear velocity of K's origin and angular velocity, both in R (what DLS inverts).
  Jacobian jacobian_geometric(const JointPositions& q) const;
  /// Spatial Jacobian (Murray, Li, Sastry): the twist of K in R, v is the velocity of the point
  /// of the moving body that is at R's origin.
  Jacobian jacobian_spatial(const JointPositions& q) const;
  /// Body Jacobian: the twist of K expressed in K.
  Jacobian jacobian_body(const JointPositions& q) const;

  /// OK when every joint is within its limits (with `tolerance`) and finite; otherwise names
  /// the first joint out of range.
  Status check_limits(const JointPositions& q, double tolerance = 1e-9) const;
  /// OK when the RCM rules allow `q` as an IK result.
  Status check_rcm(const JointPositions& q) const;

  /// All analytic solutions of the first three joints for a wrist point in R.
  std::vector<ArmSolution> arm_solutions(const Vector3& p_R_wrist) const;

  /// Closed-form IK for X_RK. Among the analytic branches within limits, returns the one nearest
  /// `seed`; the roll joint is taken nearest the seed modulo 2π.
  Result<IkSolution> inverse_closed_form(const Pose& X_RK, const JointPositions& seed) const;
  /// Damped-least-squares IK from `seed` (dVRK's method).
  Result<IkSolution> inverse_dls(const Pose& X_RK, const JointPositions& seed) const;
  /// Closed form, polished by DLS when its residual exceeds the acceptance; DLS from the seed
  /// when the closed form has no solution within limits.
  Result<IkSolution> inverse(const Pose& X_RK, const JointPositions& seed) const;

  /// Clamps every joint into its limits.
  JointPositions clamp_to_limits(const JointPositions& q) const;

 private:
  Pose row_transform(int i, double q) const;
  Result<IkSolution> finish_solution(const Pose& X_RK, JointPositions q, IkMethod method,
                                     std::string branch, int iterations) const;
  Status check_goal(const Pose& X_RK) const;

  PsmKinematicsConfig config_;
  Pose X_6K_;
};

}  // namespace needlepick
