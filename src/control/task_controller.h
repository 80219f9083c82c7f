// The pick-up task: IDLE → FOLLOWING → APPROACHING → GRASPING → RETURNING →
// DONE, plus ABORTED and FAULT (task_states.h: one type per state). A step object run at camera
// rate: each step takes the newest perception output, the robot state and (optionally) the
// observed tool band, and returns the joint target for the 1 kHz joint-control stage — or none,
// which makes that stage hold — with the events of that step. Commands return their events too:
// the task keeps none.
//
// Two frames share the robot base. R is the truth: the needle comes from E through the
// calibration (X_RE = X_RW·X_EW⁻¹), and so does the tool band. Rk is the base as the arm's
// kinematics believe it: forward kinematics of the measured joints put the tool there. The tool
// loop (ToolCorrection) learns δ_R, the difference between where the tool band is seen and where
// the kinematics put it (endpoint closed loop): p_R = p_Rk + δ_R. Targets are set in R and
// commanded in Rk: to put the true tip at p, command p − δ.
//
// Safety rules: a stale or lost needle estimate, stale robot state, an IK failure, a limit or an
// RCM violation never produce a target (the joint stage holds) and are reported as events;
// `abort` from any state but FAULT holds at the measured position (FAULT holds already and
// leaves only through `reset`).
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "control/grasp_planner.h"
#include "control/grasp_verifier.h"
#include "control/joint_controller.h"
#include "control/needle_motion_monitor.h"
#include "control/pbvs.h"
#include "control/stationarity.h"
#include "control/task_config.h"
#include "control/task_states.h"
#include "control/tool_correction.h"
#include "control/trajectory.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io.h"
#include "vision/needle_model.h"
#include "vision/perception.h"
#include "vision/tool_marker_observer.h"

namespace needlepick::control {

/// "IDLE", "FOLLOWING", ... (the API's spelling).
std::string_view task_state_name(TaskState state);

/// "none", "to_pre_grasp", ... (the API's spelling).
std::string_view task_phase_name(TaskPhase phase);

/// A transition (from ≠ to) or a report within a state (from = to).
struct TaskEvent {
  Timestamp stamp{0};
  TaskState from = TaskState::kIdle;
  TaskState to = TaskState::kIdle;
  /// A slug. Transitions: "start", "needle_still" (the grasp is planned), "needle_moved",
  /// "needle_stale", "at_grasp_pose", "grasp_verified", "retry", "grasp_failed",
  /// "grasp_unverified", "returned", "timeout", "robot_fault", "reset", and the reason given to
  /// `abort` or `fault` ("abort", "disable", "robot_io_error"). Reports: "needle_lost",
  /// "needle_stale", "robot_stale", "retreat", "grasp_unreachable", "ik_failed",
  /// "align_timeout", "grasp_closed", "grasp_verified", "grasp_not_verified".
  std::string reason;
  std::string detail;
};

/// How serious an event entering `to` is: "error" (FAULT), "warning" (ABORTED), else "info".
const char* task_event_level(TaskState to);
/// One line for a log: "FROM -> TO (reason)" for a transition, else "reason: detail".
std::string task_event_text(const TaskEvent& e);

/// The events of one call, in order. Handed over to the caller: the task keeps none.
using TaskEvents = std::vector<TaskEvent>;
/// Appends `from` to `to` (moving the events).
void append_task_events(TaskEvents& to, TaskEvents&& from);

/// What one step produced.
struct [[nodiscard]] TaskStepResult {
  /// The joint target for the joint stage; none: hold.
  std::optional<JointTarget> target;
  TaskEvents events;
};

/// What a command did: refused (status, no event) or the transition it made.
struct [[nodiscard]] TaskCommandResult {
  Status status;
  TaskEvents events;
};

struct TaskInput {
  Timestamp now{0};
  /// Robot state at `now`.
  const RobotState* robot = nullptr;
  /// The newest perception output (the same one may come again: only its stamp matters).
  const PerceptionOutput* perception = nullptr;
  /// The tool band seen in the same frame as `perception`, if looked for.
  const ToolMarkerObservation* tool = nullptr;
  /// The measured joints when that frame was captured (control::JointHistory); nullptr: the
  /// joints of `robot`, which are later by the perception latency.
  const JointPositions* tool_joints = nullptr;
};

/// What the task knows, for telemetry and the evaluation.
struct TaskTelemetry {
  TaskState state = TaskState::kIdle;
  TaskPhase phase = TaskPhase::kNone;
  /// PBVS error (target − corrected tool tip) in R. Unit: m.
  Vector3 pbvs_error_R = Vector3::Zero();
  /// The target of the tool tip in R (follow point, pre-grasp, grasp), true coordinates.
  Vector3 target_R = Vector3::Zero();
  /// Tool tip from FK of the measured joints (kinematic coordinates, Rk), and corrected by the
  /// tool loop (tip_fk_Rk + δ_R: the estimate of the true tip, R). Unit: m.
  Vector3 tip_fk_Rk = Vector3::Zero();
  Vector3 tip_corrected_R = Vector3::Zero();
  /// Tool-loop correction δ_R (true − kinematic) and whether it is in use. Unit: m.
  Vector3 tool_correction_R = Vector3::Zero();
  bool tool_correction_valid = false;
  std::uint64_t tool_observations = 0;
  /// Needle still according to the detector, and its spread. Unit: m.
  bool needle_still = false;
  double needle_spread_m = 0.0;
  /// The current grasp plan, if any (its poses in R and in Rk).
  std::optional<GraspPlan> plan;
  /// When the last grasp closed (jaws commanded closed at the grasp pose).
  std::optional<Timestamp> grasp_closed_at;
  int grasp_attempts = 0;
};

class TaskController {
 public:
  /// `X_RE`: the left camera in the robot base (from the calibration); `X_RW`: the workspace
  /// in the robot base (for "up" and the floor). References to `model` and `needle` are kept.
  /// Throws std::invalid_argument for an invalid config or when the task home is unreachable.
  TaskController(const PsmModel& model, const NeedleModel& needle, const TaskConfig& config,
                 const Pose& X_RE, const Pose& X_RW);

  /// Commands (from the API or the runner). start: from IDLE, DONE or ABORTED → FOLLOWING.
  /// abort: from any state but FAULT → ABORTED, holding at the measured position. reset:
  /// ABORTED, DONE, FAULT or IDLE → IDLE. A refusal (kFailedPrecondition) names the state that
  /// refused.
  TaskCommandResult start(Timestamp now);
  TaskCommandResult abort(Timestamp now, std::string_view why = "abort");
  /// The robot link failed under the task (a command that may not have reached the arm): FAULT
  /// with `why` and `detail`; the task then holds until `reset`. Refused when idle or finished.
  TaskCommandResult fault(Timestamp now, std::string_view why, std::string detail = "");
  TaskCommandResult reset(Timestamp now);

  /// One camera-rate step: the joint target for the joint stage (or none: hold) and the events.
  TaskStepResult step(const TaskInput& input);

  /// Where the tool band should be seen now (E), from FK of `q`, the tool correction and the
  /// calibration; the runner looks for it there.
  Vector3 predicted_tool_band_E(const JointPositions& q) const {
    return tool_correction_.predicted_tool_band_E(q);
  }

  TaskState state() const { return task_state_of(state_); }
  const TaskTelemetry& telemetry() const { return telemetry_; }
  const TaskConfig& config() const { return config_; }
  const JointPositions& home_joints() const { return q_home_; }
  const Pose& X_RE() const { return X_RE_; }
  const Pose& X_RW() const { return X_RW_; }
  /// The jaw-tip orientation used while following and at home (jaws pointing down −z_W).
  const Rotation& R_R_follow() const { return R_follow_; }

 private:
  /// What every state's step sees: the input, the measured joints and where events go.
  struct StepContext {
    const TaskInput& in;
    Timestamp now;
    const JointPositions& q;
    TaskEvents& events;
  };
  /// The last target sent (the seed of the next IK, where trajectories start).
  struct LastTarget {
    std::uint64_t seq = 0;
    JointPositions q;
    bool valid = false;
    double jaw_rad = 0.0;
  };

  /// Enters `next` (the old state's data is gone afterwards) and reports the transition.
  void transition(TaskEvents& events, Timestamp now, TaskStateData next, std::string reason,
                  std::string detail = "");
  std::optional<JointTarget> step_any(const TaskInput& in, TaskEvents& events);
  /// The tool loop, stationarity and the tip telemetry for one step.
  void observe(const StepContext& s);
  bool needle_fresh(const TaskInput& in) const;
  std::optional<JointTarget> target_for_tip(const StepContext& s, const Vector3& p_R_tip,
                                            const Rotation& R_RT, double jaw_rad, double horizon_s);
  JointTarget make_target(Timestamp now, const JointPositions& q, double jaw_rad, double horizon_s);
  /// Target one frame ahead on a straight line in Rk (final approach, lift), orientation held,
  /// shifted by `offset_R` (none: the line as laid out).
  std::optional<JointTarget> target_on_line(const StepContext& s, const LinearTrajectory& line_Rk,
                                            const Rotation& R_RkT,
                                            const std::optional<Vector3>& offset_R, double jaw_rad);
  std::optional<JointTarget> step_following(const StepContext& s, task_states::Following& st);
  std::optional<JointTarget> retreat(const StepContext& s, task_states::Following& st);
  std::optional<JointTarget> plan_grasp(const StepContext& s, const Pose& X_RN,
                                        const Vector3& p_R_mid);
  std::optional<JointTarget> step_approaching(const StepContext& s, task_states::Approaching& st);
  std::optional<JointTarget> leave_approach(const StepContext& s, std::string reason,
                                            std::string detail);
  std::optional<JointTarget> close_jaws(const StepContext& s);
  std::optional<JointTarget> step_grasping(const StepContext& s, task_states::Grasping& st);
  std::optional<JointTarget> after_verdict(const StepContext& s, GraspVerdict verdict);
  std::optional<JointTarget> step_returning(const StepContext& s, task_states::Returning& st);

  const PsmModel& model_;
  const NeedleModel& needle_;
  TaskConfig config_;
  Pose X_RE_;
  Pose X_RW_;
  Vector3 up_R_;
  Rotation R_follow_;
  JointPositions q_home_;

  // Step objects.
  PbvsController pbvs_;
  StationarityDetector stationarity_;
  GraspPlanner planner_;
  ToolCorrection tool_correction_;
  NeedleMotionMonitor motion_monitor_;
  GraspVerifier grasp_verifier_;

  TaskStateData state_;
  TaskTelemetry telemetry_;
  Timestamp started_at_{0};
  // The camera period, measured from the steps' spacing. Unit: s.
  double frame_period_s_ = 0.04;
  std::optional<Timestamp> last_step_;
  Timestamp last_perception_stamp_{-1};
  bool robot_was_fresh_ = true;
  LastTarget last_target_;
};

}  // namespace needlepick::control
