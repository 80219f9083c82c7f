// The 1 kHz joint-control stage: takes the task's latest joint target (stamped,
// with the time by which to reach it), interpolates towards it, bounds every step by the joint
// velocity limits, keeps setpoints within the joint and jaw limits of the kinematics
// configuration, holds on a stale, non-finite or missing target, and writes servo_jp / jaw/servo_jp
// through RobotIo every tick (which also keeps the dVRK's 30 ms watchdog fed while holding). Never
// allocates or throws in step().
#pragma once

#include <cstdint>
#include <string_view>

#include "control/task_config.h"
#include "core/joints.h"
#include "core/time.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io.h"

namespace needlepick::control {

/// What the task wants the joints to do.
struct JointTarget {
  JointPositions q;
  double jaw_rad = 0.0;
  /// When the target was made, and when it should be reached (≥ stamp).
  Timestamp stamp{0};
  Timestamp reach_by{0};
  /// Increases with every new target; 0 means "no target": hold.
  std::uint64_t seq = 0;
  /// Capture time of the camera frame the target was computed from (0: none), for the
  /// glass-to-servo latency.
  Timestamp source_stamp{0};
};

enum class JointControlMode {
  kIdle,      // robot not ready (stale, not enabled or homed): nothing commanded
  kHolding,   // no usable target: the last setpoint is repeated
  kTracking,  // moving towards the target
};
std::string_view joint_control_mode_name(JointControlMode mode);

struct JointControlTick {
  JointControlMode mode = JointControlMode::kIdle;
  /// The setpoint written this tick (valid unless kIdle).
  JointPositions setpoint;
  double jaw_setpoint_rad = 0.0;
  /// Why it holds ("" when tracking): "no_target", "stale_target", "non_finite_target".
  std::string_view reason;
  /// Some joint's step was clipped by the velocity limit / a target was outside the limits.
  bool rate_limited = false;
  bool limit_clamped = false;
  /// The backend's answer to this tick's servo commands: the first refusal (the arm left the
  /// enabled state, the link forbids motion, …), else ok. The caller turns a refusal into a
  /// fault of the task; the joint stage itself keeps repeating its setpoint.
  Status command;
};

struct JointControlStats {
  std::uint64_t ticks = 0;
  std::uint64_t holds = 0;
  std::uint64_t stale_targets = 0;
  std::uint64_t rejected_targets = 0;
  std::uint64_t rate_limited_ticks = 0;
  std::uint64_t limit_clamps = 0;
  /// Ticks whose servo command the backend refused.
  std::uint64_t command_errors = 0;
};

class JointController {
 public:
  /// Keeps a reference to `model` (joint and jaw limits). Throws std::invalid_argument for a bad
  /// config.
  JointController(const PsmModel& model, const JointControlConfig& config);

  /// The task's latest target (the newest wins).
  void set_target(const JointTarget& target) { target_ = target; }
  /// Drops the target: the next ticks hold.
  void clear_target() { target_.seq = 0; }

  /// One tick at `now`: reads nothing but `state`, writes through `io`.
  JointControlTick step(Timestamp now, const RobotState& state, RobotIo& io);

  const JointControlStats& stats() const { return stats_; }
  bool has_setpoint() const { return initialised_; }
  const JointPositions& setpoint() const { return setpoint_; }

 private:
  /// The first tick with a ready robot: start from its setpoint (or measured position).
  void start_from(const RobotState& state, Timestamp now);
  /// Why the target cannot be used at `now` ("" when it can), counting the rejection.
  std::string_view target_problem(Timestamp now);
  /// One step of `dt` towards the target, within the velocity, joint and jaw limits.
  void track(Timestamp now, double dt, JointControlTick& tick);

  const PsmModel& model_;
  JointControlConfig config_;
  JointTarget target_;
  std::uint64_t active_seq_ = 0;
  JointPositions from_;
  double from_jaw_ = 0.0;
  Timestamp from_stamp_{0};
  bool initialised_ = false;
  JointPositions setpoint_;
  double jaw_setpoint_ = 0.0;
  Timestamp last_tick_{0};
  JointControlStats stats_;
};

}  // namespace needlepick::control
