// The pick-up task's states, one type each, held in TaskController's std::variant: each carries
// what only that state needs (its sub-phase, timers and trajectories), so leaving a state drops
// it. The alternatives are in TaskState's order.
#pragma once

#include <optional>
#include <variant>

#include "control/trajectory.h"
#include "core/frames.h"
#include "core/time.h"

namespace needlepick::control {

enum class TaskState {
  kIdle,
  kFollowing,
  kApproaching,
  kGrasping,
  kReturning,
  kDone,
  kAborted,
  kFault
};

/// Sub-phase of APPROACHING / GRASPING / RETURNING, for telemetry and tests.
/// kRetreat: FOLLOWING with the needle unseen for a while, the tool moves back to the task home
/// (it may itself be hiding the needle from the camera).
enum class TaskPhase {
  kNone,
  kToPreGrasp,
  kAlign,
  kFinalApproach,
  kClose,
  kLift,
  kVerify,
  kHome,
  kRetreat
};

namespace task_states {

/// IDLE: nothing commanded until `start`.
struct Idle {};

/// FOLLOWING: PBVS towards the follow point above the needle; with the needle unseen for a
/// while, back to the task home along a joint trajectory.
struct Following {
  /// An unseen needle is reported once per episode.
  bool needle_was_fresh = true;
  /// Since when the needle has been unseen (unset while it is seen).
  std::optional<Timestamp> unseen_since;
  bool retreating = false;
  JointTrajectory retreat;
};

/// APPROACHING: to the pre-grasp (joint trajectory), align there with the newest tool
/// correction, then the final approach along a straight line in Rk.
struct Approaching {
  TaskPhase phase = TaskPhase::kToPreGrasp;
  Timestamp phase_started{0};
  JointTrajectory to_pre_grasp;
  /// The final approach: the jaw tip's line in Rk, the orientation held on it, and the tool
  /// correction when it was laid out (the line follows what the tool loop learns since).
  LinearTrajectory line_Rk;
  Rotation R_RkT_hold = Rotation::Identity();
  Vector3 delta_frozen_R = Vector3::Zero();
};

/// GRASPING: close the jaws, lift along a straight line in Rk, verify the needle rose too.
struct Grasping {
  TaskPhase phase = TaskPhase::kClose;
  Timestamp phase_started{0};
  LinearTrajectory lift_Rk;
  Rotation R_RkT_hold = Rotation::Identity();
};

/// RETURNING: the verified grasp goes back to the task home.
struct Returning {
  JointTrajectory home;
};

/// DONE: the needle is held at the task home.
struct Done {};

/// ABORTED: one target at the measured joints (or the last one), then the joint stage holds.
struct Aborted {
  bool hold_sent = false;
};

/// FAULT: the robot or its link failed; nothing is commanded until `reset`.
struct Fault {};

}  // namespace task_states

using TaskStateData =
    std::variant<task_states::Idle, task_states::Following, task_states::Approaching,
                 task_states::Grasping, task_states::Returning, task_states::Done,
                 task_states::Aborted, task_states::Fault>;

/// The state a TaskStateData holds.
inline TaskState task_state_of(const TaskStateData& data) {
  return static_cast<TaskState>(data.index());
}
/// Its sub-phase (kNone for the states without one).
inline TaskPhase task_phase_of(const TaskStateData& data) {
  if (const auto* s = std::get_if<task_states::Following>(&data)) {
    return s->retreating ? TaskPhase::kRetreat : TaskPhase::kNone;
  }
  if (const auto* s = std::get_if<task_states::Approaching>(&data)) return s->phase;
  if (const auto* s = std::get_if<task_states::Grasping>(&data)) return s->phase;
  if (std::holds_alternative<task_states::Returning>(data)) return TaskPhase::kHome;
  return TaskPhase::kNone;
}

}  // namespace needlepick::control
