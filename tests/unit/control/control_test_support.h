// Shared fixtures of the control tests: the nominal PSM model, a recording RobotIo and a robot
// state that is ready for motion.
#pragma once

#include <vector>

#include "kinematics/psm_model.h"
#include "robot_io/robot_io.h"
#include "support/shipped_config.h"

namespace needlepick::control::testing {

inline const PsmModel& psm_model() {
  static const PsmModel model(
      load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  return model;
}

/// Records what the joint stage writes.
class RecordingRobotIo final : public RobotIo {
 public:
  Status configure() override { return Status::ok(); }
  Status activate() override { return Status::ok(); }
  Status deactivate() override { return Status::ok(); }
  Status read(Timestamp) override { return Status::ok(); }
  Status write(Timestamp) override { return Status::ok(); }
  const RobotState& state() const override { return robot_state; }
  RobotIoCounters counters() const override { return {}; }
  Status state_command(StateCommand) override { return Status::ok(); }
  Status servo_jp(const JointPositions& goal) override {
    servo.push_back(goal);
    return refuse_servo ? Status(StatusCode::kUnavailable, "servo_jp: arm not enabled")
                        : Status::ok();
  }
  Status jaw_servo_jp(double goal_rad) override {
    jaw.push_back(goal_rad);
    return Status::ok();
  }
  Status move_jp(const JointPositions&) override { return Status::ok(); }
  Status hold() override { return Status::ok(); }
  std::string_view backend() const override { return "recording"; }

  RobotState robot_state;
  /// servo_jp answers "not enabled" (a backend that has just seen the arm leave ENABLED).
  bool refuse_servo = false;
  std::vector<JointPositions> servo;
  std::vector<double> jaw;
};

/// An enabled, homed, fresh robot at joints q.
inline RobotState ready_state(const JointPositions& q, Timestamp now) {
  RobotState s;
  s.operating_state.state = OperatingState::kEnabled;
  s.operating_state.is_homed = true;
  s.measured_js.position = q;
  s.setpoint_js.position = q;
  s.jaw_measured_js.position_rad = 0.0;
  s.jaw_setpoint_js.position_rad = 0.0;
  s.measured_js.valid = true;
  s.setpoint_js.valid = true;
  s.jaw_measured_js.valid = true;
  s.jaw_setpoint_js.valid = true;
  s.last_update = now;
  s.stale = false;
  return s;
}

}  // namespace needlepick::control::testing
