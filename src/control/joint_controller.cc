#include "control/joint_controller.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace needlepick::control {

std::string_view joint_control_mode_name(JointControlMode mode) {
  switch (mode) {
    case JointControlMode::kIdle:
      return "idle";
    case JointControlMode::kHolding:
      return "holding";
    case JointControlMode::kTracking:
      return "tracking";
  }
  return "unknown";
}

JointController::JointController(const PsmModel& model, const JointControlConfig& config)
    : model_(model), config_(config) {
  TaskConfig check;
  check.joint_control = config;
  validate(check);
}

namespace {

bool ready_for_motion(const RobotState& state) {
  const OperatingStateReport& os = state.operating_state;
  return !state.stale && os.state == OperatingState::kEnabled && os.is_homed &&
         state.link_problem.empty() && state.measured_js.valid &&
         state.measured_js.position.all_finite();
}

}  // namespace

void JointController::start_from(const RobotState& state, Timestamp now) {
  // Start from the arm's own setpoint only when it was received and is valid; a default
  // (never received) setpoint is zeros, which would be servoed to.
  const bool setpoint_usable = state.setpoint_js.valid && state.setpoint_js.position.all_finite();
  setpoint_ = setpoint_usable ? state.setpoint_js.position : state.measured_js.position;
  const bool jaw_setpoint_usable =
      state.jaw_setpoint_js.valid && std::isfinite(state.jaw_setpoint_js.position_rad);
  jaw_setpoint_ =
      jaw_setpoint_usable ? state.jaw_setpoint_js.position_rad : state.jaw_measured_js.position_rad;
  if (!std::isfinite(jaw_setpoint_)) jaw_setpoint_ = 0.0;
  initialised_ = true;
  last_tick_ = now;
}

std::string_view JointController::target_problem(Timestamp now) {
  if (target_.seq == 0) return "no_target";
  if (!target_.q.all_finite() || !std::isfinite(target_.jaw_rad)) {
    ++stats_.rejected_targets;
    return "non_finite_target";
  }
  if (to_seconds(now - target_.stamp) > config_.target_max_age_s ||
      target_.stamp > now + from_seconds(config_.target_max_age_s)) {
    ++stats_.stale_targets;
    return "stale_target";
  }
  return "";
}

void JointController::track(Timestamp now, double dt, JointControlTick& tick) {
  if (target_.seq != active_seq_) {  // a new target: interpolate from where we are
    active_seq_ = target_.seq;
    from_ = setpoint_;
    from_jaw_ = jaw_setpoint_;
    from_stamp_ = now;
  }
  JointPositions goal = target_.q;
  const JointPositions clamped = model_.clamp_to_limits(goal);
  if (!(clamped == goal)) {
    tick.limit_clamped = true;
    ++stats_.limit_clamps;
    goal = clamped;
  }
  const double span = to_seconds(target_.reach_by - from_stamp_);
  const double f = span > 1e-9 ? std::clamp(to_seconds(now - from_stamp_) / span, 0.0, 1.0) : 1.0;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const double wanted = from_[i] + f * (goal[i] - from_[i]);
    const double max_step = config_.max_velocity[static_cast<std::size_t>(i)] * dt;
    const double step = std::clamp(wanted - setpoint_[i], -max_step, max_step);
    if (step != wanted - setpoint_[i]) tick.rate_limited = true;
    setpoint_[i] += step;
  }
  // Within the instrument's jaw limits (the kinematics configuration).
  const double jaw_goal =
      std::clamp(target_.jaw_rad, model_.config().jaw_lower_rad, model_.config().jaw_upper_rad);
  const double jaw_wanted = from_jaw_ + f * (jaw_goal - from_jaw_);
  const double jaw_step = config_.max_jaw_velocity_rad_s * dt;
  jaw_setpoint_ += std::clamp(jaw_wanted - jaw_setpoint_, -jaw_step, jaw_step);
  if (tick.rate_limited) ++stats_.rate_limited_ticks;
  tick.mode = JointControlMode::kTracking;
}

JointControlTick JointController::step(Timestamp now, const RobotState& state, RobotIo& io) {
  ++stats_.ticks;
  JointControlTick tick;
  if (!ready_for_motion(state)) {
    // Nothing is commanded: a robot that is not ready must not receive motion. Forget the
    // setpoint so that the next start is from the measured position, never an old one.
    initialised_ = false;
    active_seq_ = 0;
    last_tick_ = now;
    return tick;
  }
  if (!initialised_) start_from(state, now);
  const double dt = std::clamp(to_seconds(now - last_tick_), 0.0, 0.01);
  last_tick_ = now;

  const std::string_view reason = target_problem(now);
  if (reason.empty()) {
    track(now, dt, tick);
  } else {
    ++stats_.holds;
    active_seq_ = 0;
    tick.mode = JointControlMode::kHolding;
    tick.reason = reason;
  }
  tick.setpoint = setpoint_;
  tick.jaw_setpoint_rad = jaw_setpoint_;
  // Holding repeats the last setpoint: the dVRK would hold it anyway, and the stream keeps its
  // watchdog fed.
  Status joints = io.servo_jp(setpoint_);
  Status jaw = io.jaw_servo_jp(jaw_setpoint_);
  tick.command = !joints.is_ok() ? std::move(joints) : std::move(jaw);
  if (!tick.command.is_ok()) ++stats_.command_errors;
  return tick;
}

}  // namespace needlepick::control
