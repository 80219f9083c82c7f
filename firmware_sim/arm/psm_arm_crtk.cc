// SimulatedPsm's CRTK face: the commands the PC sends (state, servo, move, hold), the fault
// injections of the tests, and the state it reads back (measured and setpoint joints and
// poses) next to the truth only the simulation knows. The dynamics are in psm_arm.cc.
#include "firmware_sim/arm/psm_arm.h"

#include <algorithm>
#include <cstdio>
#include <string>

namespace needlepick::sim_arm {

void SimulatedPsm::keep_alive() { last_message_time_ = now_; }

Status SimulatedPsm::state_command(StateCommand command) {
  clock_used_ = true;
  keep_alive();
  switch (command) {
    case StateCommand::kEnable:
      if (phase_ == ArmPhase::kDisabled || phase_ == ArmPhase::kFault) {
        fault_reason_.clear();
        power_on_done_ = now_ + from_seconds(config_.power_on_time_s);
        enter_phase(ArmPhase::kPowering);
      }
      return Status::ok();
    case StateCommand::kDisable:
      cancel_motion();
      fault_reason_.clear();
      enter_phase(ArmPhase::kDisabled);
      return Status::ok();
    case StateCommand::kHome:
      if (phase_ == ArmPhase::kHoming) return Status::ok();
      if (phase_ == ArmPhase::kPowering) {
        home_pending_ = true;
        return Status::ok();
      }
      if (phase_ != ArmPhase::kEnabled) {
        return {StatusCode::kFault,
                "home needs ENABLED, the arm is " + std::string(arm_phase_name(phase_))};
      }
      start_homing();
      refresh_operating_state();
      return Status::ok();
    case StateCommand::kUnhome:
      cancel_motion();
      is_homed_ = false;
      if (phase_ == ArmPhase::kHoming) phase_ = ArmPhase::kEnabled;
      refresh_operating_state();
      return Status::ok();
    case StateCommand::kPause:
      if (phase_ == ArmPhase::kPaused) return Status::ok();
      if (phase_ != ArmPhase::kEnabled && phase_ != ArmPhase::kHoming) {
        return {StatusCode::kFault,
                "pause needs ENABLED, the arm is " + std::string(arm_phase_name(phase_))};
      }
      cancel_motion();
      hold_measured();
      enter_phase(ArmPhase::kPaused);
      return Status::ok();
    case StateCommand::kResume:
      if (phase_ == ArmPhase::kEnabled) return Status::ok();
      if (phase_ != ArmPhase::kPaused) {
        return {StatusCode::kFault,
                "resume needs PAUSED, the arm is " + std::string(arm_phase_name(phase_))};
      }
      enter_phase(ArmPhase::kEnabled);
      return Status::ok();
  }
  return {StatusCode::kInvalidArgument, "unknown state command"};
}

double SimulatedPsm::clamp_goal(std::string_view command, int axis, double goal) {
  judge_.judge_goal_limits(now_, command, axis, goal);
  const double clamped = std::clamp(goal, lower_[axis], upper_[axis]);
  if (clamped != goal) {
    ++limit_warnings_;
    const std::string_view name = kAxisNames[static_cast<std::size_t>(axis)];
    char buffer[160];
    std::snprintf(buffer, sizeof buffer, "%.*s: %.*s goal %.6g outside [%.6g, %.6g], clamped",
                  static_cast<int>(command.size()), command.data(), static_cast<int>(name.size()),
                  name.data(), goal, lower_[axis], upper_[axis]);
    last_warning_ = buffer;
  }
  return clamped;
}

void SimulatedPsm::apply_servo(std::string_view command, int first, int last,
                               const AxisVector& goal) {
  ServoStream& stream = streams_[first == kJawAxis ? 1 : 0];
  // The judge sees the step over the time since the setpoint last changed (another servo goal
  // or a trajectory tick), never less than one PID tick: two goals within one tick are one step
  // for the PID.
  const double since_change =
      std::max(to_seconds(now_ - stream.last_setpoint_time), tick_period_s_);
  const bool streaming =
      stream.last_goal_time.count() >= 0 &&
      to_seconds(now_ - stream.last_goal_time) <= config_.servo_feedforward_max_gap_s &&
      now_ > stream.last_goal_time;
  const double goal_interval = streaming ? to_seconds(now_ - stream.last_goal_time) : 0.0;
  for (int i = first; i < last; ++i) {
    const double clamped = clamp_goal(command, i, goal[i]);
    const double step = clamped - setpoint_position_[i];
    judge_.judge_setpoint_step(now_, command, i, step, since_change);
    // Velocity feed-forward from consecutive goals (dVRK's PID takes the setpoint velocity when
    // servo_jp carries one); bounded by the move limits so that a jump does not kick the arm.
    setpoint_velocity_[i] =
        streaming ? std::clamp(step / goal_interval, -move_v_max_[i], move_v_max_[i]) : 0.0;
    setpoint_position_[i] = clamped;
  }
  // The feed-forward lasts one and a half goal intervals: long enough to bridge ticks between
  // goals, short enough to vanish when the stream stops.
  stream.feedforward_until = now_ + from_seconds(1.5 * goal_interval);
  stream.last_goal_time = now_;
  stream.last_setpoint_time = now_;
}

Status SimulatedPsm::servo_jp(const JointPositions& goal) {
  clock_used_ = true;
  if (!goal.all_finite()) {
    judge_.record_non_finite(now_, "servo_jp");
    return {StatusCode::kInvalidArgument, "servo_jp goal is not finite"};
  }
  keep_alive();
  if (phase_ != ArmPhase::kEnabled || !is_homed_) {
    return {StatusCode::kFault, "servo_jp needs ENABLED and homed, the arm is " +
                                    std::string(arm_phase_name(phase_)) +
                                    (is_homed_ ? "" : " (not homed)")};
  }
  if (move_active_) {
    move_active_ = false;
    refresh_operating_state();
  }
  AxisVector g = setpoint_position_;
  g.head<kPsmJointCount>() = goal.vector();
  apply_servo("servo_jp", 0, kPsmJointCount, g);
  return Status::ok();
}

Status SimulatedPsm::jaw_servo_jp(double goal_rad) {
  clock_used_ = true;
  if (!std::isfinite(goal_rad)) {
    judge_.record_non_finite(now_, "jaw/servo_jp");
    return {StatusCode::kInvalidArgument, "jaw/servo_jp goal is not finite"};
  }
  keep_alive();
  if (phase_ != ArmPhase::kEnabled || !is_homed_) {
    return {StatusCode::kFault, "jaw/servo_jp needs ENABLED and homed, the arm is " +
                                    std::string(arm_phase_name(phase_)) +
                                    (is_homed_ ? "" : " (not homed)")};
  }
  AxisVector g = setpoint_position_;
  g[kJawAxis] = goal_rad;
  apply_servo("jaw/servo_jp", kJawAxis, kArmAxisCount, g);
  return Status::ok();
}

Status SimulatedPsm::move_jp(const JointPositions& goal) {
  clock_used_ = true;
  if (!goal.all_finite()) {
    judge_.record_non_finite(now_, "move_jp");
    return {StatusCode::kInvalidArgument, "move_jp goal is not finite"};
  }
  keep_alive();
  if (phase_ != ArmPhase::kEnabled || !is_homed_) {
    return {StatusCode::kFault, "move_jp needs ENABLED and homed, the arm is " +
                                    std::string(arm_phase_name(phase_)) +
                                    (is_homed_ ? "" : " (not homed)")};
  }
  AxisVector g = setpoint_position_;
  for (int i = 0; i < kPsmJointCount; ++i) g[i] = clamp_goal("move_jp", i, goal[i]);
  AxisVector start = setpoint_position_;
  move_ = TrapezoidalMove(start, g, move_v_max_, move_a_max_, kJointAxesMask, now_);
  move_active_ = true;
  streams_[0].last_goal_time = Timestamp{-1};
  streams_[0].feedforward_until = Timestamp{0};
  refresh_operating_state();
  return Status::ok();
}

Status SimulatedPsm::hold() {
  clock_used_ = true;
  keep_alive();
  if (phase_ == ArmPhase::kPaused) return Status::ok();
  if (phase_ != ArmPhase::kEnabled && phase_ != ArmPhase::kHoming) {
    return {StatusCode::kFault,
            "hold needs power, the arm is " + std::string(arm_phase_name(phase_))};
  }
  cancel_motion();
  hold_measured();
  phase_ = ArmPhase::kEnabled;
  refresh_operating_state();
  return Status::ok();
}

void SimulatedPsm::set_axis_blocked(int axis, bool blocked) {
  if (axis < 0 || axis >= kArmAxisCount) return;
  blocked_[static_cast<std::size_t>(axis)] = blocked;
}

void SimulatedPsm::inject_power_loss() {
  if (!powered()) return;
  cancel_motion();
  is_homed_ = false;
  effort_.setZero();
  fault_reason_ = "power loss";
  enter_phase(ArmPhase::kFault);
}

JointPositions SimulatedPsm::joints_of(const AxisVector& v) const {
  return JointPositions(Vector6(v.head<kPsmJointCount>()));
}

JointState SimulatedPsm::measured_js() const {
  JointState s;
  s.position = joints_of(measured_position_);
  s.velocity = JointVelocities(Vector6(measured_velocity_.head<kPsmJointCount>()));
  s.effort = JointEfforts(Vector6(effort_.head<kPsmJointCount>()));
  s.stamp = last_tick_time_;
  s.valid = true;
  return s;
}

JointState SimulatedPsm::setpoint_js() const {
  JointState s;
  s.position = joints_of(setpoint_position_);
  s.velocity = JointVelocities(Vector6(setpoint_velocity_.head<kPsmJointCount>()));
  s.stamp = last_tick_time_;
  s.valid = true;
  return s;
}

JawState SimulatedPsm::jaw_measured_js() const {
  JawState s;
  s.position_rad = measured_position_[kJawAxis];
  s.velocity_rad_s = measured_velocity_[kJawAxis];
  s.effort_nm = effort_[kJawAxis];
  s.stamp = last_tick_time_;
  s.valid = true;
  return s;
}

JawState SimulatedPsm::jaw_setpoint_js() const {
  JawState s;
  s.position_rad = setpoint_position_[kJawAxis];
  s.velocity_rad_s = setpoint_velocity_[kJawAxis];
  s.stamp = last_tick_time_;
  s.valid = true;
  return s;
}

Pose SimulatedPsm::measured_cp() const { return model_.forward(joints_of(measured_position_)); }

Pose SimulatedPsm::setpoint_cp() const { return model_.forward(joints_of(setpoint_position_)); }

JointPositions SimulatedPsm::true_joints() const { return error_.true_joints(x_, effort_, model_); }

Pose SimulatedPsm::true_measured_cp() const { return model_.forward(true_joints()); }

Pose SimulatedPsm::true_tool_tip() const { return model_.forward_tool_tip(true_joints()); }

}  // namespace needlepick::sim_arm
