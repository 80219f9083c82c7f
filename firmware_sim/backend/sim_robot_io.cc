#include "firmware_sim/backend/sim_robot_io.h"

#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/workspace.h"
#include "robot_io/robot_io_factory.h"

#include <cmath>
#include <string>

namespace needlepick::sim_backend {

using sim_arm::ArmPhase;

SimRobotIo::SimRobotIo(const sim_arm::FirmwareSimConfig& config, PsmModel model, std::uint64_t seed)
    : arm_(config.arm, config.judge, std::move(model), seed) {
  state_.stale = true;
}

Status SimRobotIo::configure() {
  if (lifecycle_ == Lifecycle::kActive) {
    return {StatusCode::kInvalidArgument, "sim backend is active; deactivate it first"};
  }
  lifecycle_ = Lifecycle::kInactive;
  return Status::ok();
}

Status SimRobotIo::activate() {
  if (lifecycle_ == Lifecycle::kUnconfigured) {
    return {StatusCode::kUnavailable, "sim backend is not configured"};
  }
  lifecycle_ = Lifecycle::kActive;
  return Status::ok();
}

Status SimRobotIo::deactivate() {
  if (lifecycle_ != Lifecycle::kActive) return Status::ok();
  // Leave the arm holding where it is, as the dVRK backend does with its last datagram.
  pending_state_command_.reset();
  pending_jaw_goal_.reset();
  pending_motion_ = MotionKind::kNone;
  if (arm_.phase() == ArmPhase::kEnabled || arm_.phase() == ArmPhase::kHoming) {
    const Status s = arm_.hold();
    if (s) ++counters_.commands_sent;
  }
  lifecycle_ = Lifecycle::kInactive;
  if (!state_.stale) {
    state_.stale = true;
    ++counters_.stale_transitions;
  }
  return Status::ok();
}

Status SimRobotIo::check_active() const {
  if (lifecycle_ != Lifecycle::kActive) {
    return {StatusCode::kUnavailable, "sim backend is not active"};
  }
  return Status::ok();
}

void SimRobotIo::step_arm(Timestamp now) {
  if (!clock_started_) {
    // The arm has not run yet: let its clock begin at the caller's time, so that a steady clock
    // that started long ago does not make it simulate (and watchdog) the past.
    arm_.set_clock_origin(now);
    clock_started_ = true;
  }
  arm_.step_to(now);
}

Status SimRobotIo::read(Timestamp now) {
  ++counters_.reads;
  if (Status s = check_active(); !s) return s;
  step_arm(now);
  refresh_state(now);
  return Status::ok();
}

void SimRobotIo::refresh_state(Timestamp now) {
  if (arm_.operating_state_version() != seen_operating_state_version_) {
    state_.operating_state = arm_.operating_state();
    seen_operating_state_version_ = arm_.operating_state_version();
  }
  state_.operating_state_received = true;
  state_.measured_js = arm_.measured_js();
  state_.setpoint_js = arm_.setpoint_js();
  state_.measured_cp.X_RK = arm_.measured_cp();
  state_.measured_cp.stamp = state_.measured_js.stamp;
  state_.measured_cp.valid = true;
  state_.setpoint_cp.X_RK = arm_.setpoint_cp();
  state_.setpoint_cp.stamp = state_.setpoint_js.stamp;
  state_.setpoint_cp.valid = true;
  state_.jaw_measured_js = arm_.jaw_measured_js();
  state_.jaw_setpoint_js = arm_.jaw_setpoint_js();
  state_.last_update = now;
  if (state_.stale) {
    state_.stale = false;
    ++counters_.stale_transitions;
  }
  ++state_.seq;
  ++counters_.messages_received;
}

Status SimRobotIo::write(Timestamp now) {
  ++counters_.writes;
  if (Status s = check_active(); !s) return s;
  step_arm(now);

  Status result = Status::ok();
  const auto deliver = [&](Status s) {
    ++counters_.commands_sent;
    if (!s && result) result = std::move(s);
  };
  if (pending_state_command_) {
    deliver(arm_.state_command(*pending_state_command_));
    pending_state_command_.reset();
  }
  switch (pending_motion_) {
    case MotionKind::kNone:
      break;
    case MotionKind::kServo:
      deliver(arm_.servo_jp(pending_goal_));
      break;
    case MotionKind::kMove:
      deliver(arm_.move_jp(pending_goal_));
      break;
    case MotionKind::kHold:
      deliver(arm_.hold());
      break;
  }
  pending_motion_ = MotionKind::kNone;
  if (pending_jaw_goal_) {
    deliver(arm_.jaw_servo_jp(*pending_jaw_goal_));
    pending_jaw_goal_.reset();
  }
  // Every write is a message from the PC, with or without a command: the watchdog's food.
  arm_.keep_alive();
  return result;
}

Status SimRobotIo::motion_allowed(std::string_view command) const {
  if (arm_.phase() != ArmPhase::kEnabled || !arm_.is_homed()) {
    return {StatusCode::kFault, std::string(command) + " needs the arm ENABLED and homed (it is " +
                                    std::string(sim_arm::arm_phase_name(arm_.phase())) +
                                    (arm_.is_homed() ? ")" : ", not homed)")};
  }
  return Status::ok();
}

Status SimRobotIo::state_command(StateCommand command) {
  pending_state_command_ = command;
  return Status::ok();
}

Status SimRobotIo::servo_jp(const JointPositions& goal) {
  if (!goal.all_finite()) {
    ++counters_.messages_rejected;
    arm_.judge().record_non_finite(arm_.now(), "servo_jp");
    return {StatusCode::kInvalidArgument, "servo_jp goal is not finite"};
  }
  if (Status s = motion_allowed("servo_jp"); !s) return s;
  pending_motion_ = MotionKind::kServo;
  pending_goal_ = goal;
  return Status::ok();
}

Status SimRobotIo::jaw_servo_jp(double goal_rad) {
  if (!std::isfinite(goal_rad)) {
    ++counters_.messages_rejected;
    arm_.judge().record_non_finite(arm_.now(), "jaw/servo_jp");
    return {StatusCode::kInvalidArgument, "jaw/servo_jp goal is not finite"};
  }
  if (Status s = motion_allowed("jaw/servo_jp"); !s) return s;
  pending_jaw_goal_ = goal_rad;
  return Status::ok();
}

Status SimRobotIo::move_jp(const JointPositions& goal) {
  if (!goal.all_finite()) {
    ++counters_.messages_rejected;
    arm_.judge().record_non_finite(arm_.now(), "move_jp");
    return {StatusCode::kInvalidArgument, "move_jp goal is not finite"};
  }
  if (Status s = motion_allowed("move_jp"); !s) return s;
  pending_motion_ = MotionKind::kMove;
  pending_goal_ = goal;
  return Status::ok();
}

Status SimRobotIo::hold() {
  const ArmPhase p = arm_.phase();
  if (p != ArmPhase::kEnabled && p != ArmPhase::kHoming && p != ArmPhase::kPaused) {
    return {StatusCode::kFault,
            "hold needs the arm powered (it is " + std::string(sim_arm::arm_phase_name(p)) + ")"};
  }
  pending_motion_ = MotionKind::kHold;
  return Status::ok();
}

std::unique_ptr<SimRobotIo> make_sim_robot_io(const SimRobotIoConfig& cfg,
                                              const std::filesystem::path& config_dir) {
  const std::filesystem::path file =
      cfg.config_file.empty() ? default_firmware_sim_config_path(config_dir) : cfg.config_file;
  return make_sim_robot_io(sim_arm::load_firmware_sim_config(file, config_dir), file, cfg.seed);
}

std::unique_ptr<SimRobotIo> make_sim_robot_io(sim_arm::FirmwareSimConfig config,
                                              const std::filesystem::path& file,
                                              std::uint64_t seed) {
  if (!config.scene_file.empty()) {
    // The judge watches the workspace boards: the tool tip must never go through them.
    const sim_world::SceneConfig scene = sim_world::load_scene_config(config.scene_file);
    const sim_world::Workspace workspace(scene.workspace);
    for (const sim_world::WorkspacePlane& board : workspace.planes_in(scene.X_RW)) {
      sim_arm::ForbiddenHalfSpace h;
      h.p_R_point = board.point();
      h.n_R_outward = board.normal();
      h.u_R = board.X_AB.linear().col(0);
      h.v_R = board.X_AB.linear().col(1);
      h.extent_u_m = board.width_m;
      h.extent_v_m = board.height_m;
      config.judge.workspace_planes.push_back(h);
    }
  }
  const PsmKinematicsConfig kinematics = sim_arm::load_arm_kinematics(config.arm);
  sim_arm::check_arm_against_kinematics(config.arm, kinematics, file.string());
  return std::make_unique<SimRobotIo>(config, PsmModel(kinematics), seed);
}

void register_sim_robot_io() {
  register_robot_io_backend(
      "sim",
      [](const RobotIoConfig& cfg, const std::filesystem::path& config_dir)
          -> std::unique_ptr<RobotIo> { return make_sim_robot_io(cfg.sim, config_dir); });
}

}  // namespace needlepick::sim_backend
