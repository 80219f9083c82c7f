// The grasp planner: from the 6D needle pose, the jaw pose that holds the
// needle ready for the first stitch, and the joints that reach it.
//
// The choice (surgical practice: "load the needle at 90° to the needle holder, about two thirds
// from the tip, in the distal part of the jaws"):
//   * grasp point: the wire at `arc_fraction_from_tip` (default 2/3) of the arc from the tip;
//   * jaw axis z_T perpendicular to the needle plane, pointing away from the needle's
//     camera-facing side (z_T = −z_N): the instrument comes from the camera's side of the plane,
//     as the RCM and the endoscope both look down on the workspace;
//   * the wire crosses the jaws square: x_T (across the jaws' width) along the wire tangent, so
//     the closing fingers (y_T = z_T × x_T, the radial direction) sweep the wire into the
//     closing plane; the tangent's sign is the one the wrist reaches better;
//   * the wire sits `jaw_depth_m` inside the tip of the closed jaws.
// Held this way the needle plane is perpendicular to the instrument's wrist axis, so pronation
// of the wrist (roll) drives the tip along its own circle — the first stitch needs no hand-off.
// When the wrist cannot reach that orientation (joint limits, RCM rules), the planner searches
// the nearest reachable one: tilts about the wire tangent (which keeps the wire square across
// the jaws) and twists about the jaw axis, in steps, keeping the one with the smallest
// misalignment; the arm joints come from the paper's analytic solution (PsmModel closed form)
// and the pre-grasp pose (backed off along the jaw axis) must be reachable too.
#pragma once

#include <string>

#include "control/task_config.h"
#include "core/frames.h"
#include "core/status.h"
#include "kinematics/psm_model.h"
#include "vision/needle_model.h"

namespace needlepick::control {

struct GraspPlan {
  /// The needle pose the plan was made for, true coordinates in R (from the camera).
  Pose X_RN = Pose::Identity();
  /// Planned grasp point on the wire (R) and its arc length from the tip (m).
  Vector3 p_R_grasp_point = Vector3::Zero();
  double arc_length_m = 0.0;
  /// Jaw tip pose at the grasp and at the pre-grasp (backed off along −z_T), true coordinates
  /// in R: where the tool should be.
  Pose X_RT_grasp = Pose::Identity();
  Pose X_RT_pre = Pose::Identity();
  /// The same poses in Rk, the robot base as the arm's kinematics believe it: what the joints
  /// below reach by nominal forward kinematics (FK tool tip of q_grasp = X_RkT_grasp, of q_pre =
  /// X_RkT_pre). They differ from the true ones by the tool-loop correction only.
  Pose X_RkT_grasp = Pose::Identity();
  Pose X_RkT_pre = Pose::Identity();
  /// The tool-loop correction the plan was made with: p_R = p_Rk + δ_R. Unit: m.
  Vector3 delta_R = Vector3::Zero();
  JointPositions q_grasp;
  JointPositions q_pre;
  /// Deviation from the ideal orientation needed to reach it. Unit: rad.
  double tilt_rad = 0.0;
  double twist_rad = 0.0;
  /// x_T along the wire tangent from tip to tail (true) or reversed.
  bool tangent_forward = true;
};

class GraspPlanner {
 public:
  /// Keeps references to `model` and `needle`. Throws std::invalid_argument for a bad config.
  GraspPlanner(const PsmModel& model, const NeedleModel& needle, const GraspConfig& config);

  /// The ideal jaw pose (no reachability search) for a needle at X_AN, in the same frame A.
  Pose ideal_grasp_pose(const Pose& X_AN, bool tangent_forward = true) const;

  /// Plans for the needle at X_RN (true coordinates) given the tool-loop correction `delta_R`
  /// (true − kinematic; zero without the tool loop), seeding IK with `seed`. The search runs in
  /// Rk, on the needle as the kinematics would have to reach it (X_RkN = X_RN shifted by −δ).
  /// Errors name why no plan exists: kInvalidArgument (non-finite input), kUnreachable (no
  /// orientation within the search bounds reachable), or the IK error of the last candidate.
  Result<GraspPlan> plan(const Pose& X_RN, const Vector3& delta_R,
                         const JointPositions& seed) const;

  const GraspConfig& config() const { return config_; }

 private:
  Pose grasp_pose(const Pose& X_AN, bool tangent_forward, double tilt, double twist) const;
  Pose K_of(const Pose& X_RkT) const;

  const PsmModel& model_;
  const NeedleModel& needle_;
  GraspConfig config_;
};

}  // namespace needlepick::control
