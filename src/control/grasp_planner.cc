#include "control/grasp_planner.h"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace needlepick::control {

GraspPlanner::GraspPlanner(const PsmModel& model, const NeedleModel& needle,
                           const GraspConfig& config)
    : model_(model), needle_(needle), config_(config) {
  TaskConfig check;
  check.grasp = config;
  validate(check);
}

Pose GraspPlanner::K_of(const Pose& X_RkT) const {
  Pose X_RkK = X_RkT;
  X_RkK.translate(Vector3(0.0, 0.0, -model_.config().jaw_tip_offset_m));
  return X_RkK;
}

Pose GraspPlanner::grasp_pose(const Pose& X_AN, bool tangent_forward, double tilt,
                              double twist) const {
  const double s = config_.arc_fraction_from_tip;
  const Vector3 p_N = needle_.point_N(s);
  const Vector3 t_N = needle_.tangent_N(s) * (tangent_forward ? 1.0 : -1.0);
  const Vector3 z_N(0.0, 0.0, 1.0);
  // Ideal jaw frame in N: z_T = −z_N, x_T = tangent, y_T = z_T × x_T.
  Rotation R_NT;
  R_NT.col(0) = t_N;
  R_NT.col(2) = -z_N;
  R_NT.col(1) = R_NT.col(2).cross(R_NT.col(0));
  // Tilt about the tangent (x_T), then twist about the jaw axis (z_T), both in T.
  R_NT = R_NT * Eigen::AngleAxisd(tilt, Vector3::UnitX()).toRotationMatrix() *
         Eigen::AngleAxisd(twist, Vector3::UnitZ()).toRotationMatrix();
  Pose X_NT = Pose::Identity();
  X_NT.linear() = R_NT;
  // The wire sits jaw_depth behind the tip: origin = wire point + depth·z_T.
  X_NT.translation() = p_N + config_.jaw_depth_m * R_NT.col(2);
  return X_AN * X_NT;
}

Pose GraspPlanner::ideal_grasp_pose(const Pose& X_AN, bool tangent_forward) const {
  return grasp_pose(X_AN, tangent_forward, 0.0, 0.0);
}

Result<GraspPlan> GraspPlanner::plan(const Pose& X_RN, const Vector3& delta_R,
                                     const JointPositions& seed) const {
  if (!X_RN.matrix().allFinite() || !delta_R.allFinite() || !seed.all_finite()) {
    return Status(StatusCode::kInvalidArgument, "grasp planner: non-finite needle pose or seed");
  }
  // The needle as the kinematics would have to reach it.
  Pose X_RkN = X_RN;
  X_RkN.translation() -= delta_R;
  GraspPlan best;
  double best_cost = std::numeric_limits<double>::infinity();
  Status last_error(StatusCode::kUnreachable, "grasp planner: no reachable jaw orientation");
  const double step = config_.search_step_rad;
  const int n_tilt = static_cast<int>(std::floor(config_.max_tilt_rad / step + 1e-9));
  const int n_twist = static_cast<int>(std::floor(config_.max_twist_rad / step + 1e-9));
  for (const bool forward : {true, false}) {
    for (int it = 0; it <= 2 * n_tilt; ++it) {
      // 0, +step, −step, +2·step, ...
      const double tilt = (it == 0 ? 0.0 : (it % 2 == 1 ? 1.0 : -1.0) * ((it + 1) / 2) * step);
      if (std::abs(tilt) > best_cost) break;  // cost only grows from here
      for (int iw = 0; iw <= 2 * n_twist; ++iw) {
        const double twist = (iw == 0 ? 0.0 : (iw % 2 == 1 ? 1.0 : -1.0) * ((iw + 1) / 2) * step);
        const double cost = std::abs(tilt) + std::abs(twist);
        if (cost >= best_cost) continue;
        const Pose X_RkT = grasp_pose(X_RkN, forward, tilt, twist);
        Pose X_RkT_pre = X_RkT;
        X_RkT_pre.translate(Vector3(0.0, 0.0, -config_.pre_grasp_distance_m));
        const Result<IkSolution> pre = model_.inverse_closed_form(K_of(X_RkT_pre), seed);
        if (!pre) {
          last_error = pre.status();
          continue;
        }
        const Result<IkSolution> at = model_.inverse_closed_form(K_of(X_RkT), pre->joints);
        if (!at) {
          last_error = at.status();
          continue;
        }
        // Prefer the tangent sign needing less roll from the seed on equal misalignment.
        const double motion = std::abs(pre->joints[kRollJoint] - seed[kRollJoint]);
        const double total = cost + 1e-3 * motion;
        if (total >= best_cost) continue;
        best_cost = total;
        best.X_RkT_grasp = X_RkT;
        best.X_RkT_pre = X_RkT_pre;
        best.q_pre = pre->joints;
        best.q_grasp = at->joints;
        best.tilt_rad = tilt;
        best.twist_rad = twist;
        best.tangent_forward = forward;
      }
    }
  }
  if (!std::isfinite(best_cost)) return last_error;
  best.X_RN = X_RN;
  best.arc_length_m = config_.arc_fraction_from_tip * needle_.config().arc_length_m;
  best.p_R_grasp_point = X_RN * needle_.point_N(config_.arc_fraction_from_tip);
  best.delta_R = delta_R;
  best.X_RT_grasp = best.X_RkT_grasp;
  best.X_RT_grasp.translation() += delta_R;
  best.X_RT_pre = best.X_RkT_pre;
  best.X_RT_pre.translation() += delta_R;
  return best;
}

}  // namespace needlepick::control
