// The `sim` RobotIo backend: the simulated dVRK (firmware_sim) linked in process and stepped by
// the caller's clock, real or simulated. register_sim_robot_io() adds it to make_robot_io
// (robot_io/robot_io_factory.h), which does not know the simulation otherwise. read(now) runs the
// arm up to `now`; write(now) delivers the latched commands and is the arm's "message from the PC",
// so a caller that stops calling write for more than the watchdog time (30 ms of its clock) finds
// the arm in FAULT "watchdog", exactly as a real dVRK whose PC went silent.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string_view>

#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/arm/judge.h"
#include "firmware_sim/arm/psm_arm.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick::sim_backend {

/// RobotIo over an in-process SimulatedPsm.
///
/// Lifecycle: configure() → activate() → read/write ... → deactivate(). read/write before
/// activate() (or after deactivate()) return kUnavailable and leave the state stale. The arm's
/// clock starts at the first read/write after activate(). deactivate() delivers a hold and stops
/// stepping the arm; re-activating later resumes the arm at the caller's time, so a long pause
/// shows up as a watchdog fault — the PC was gone.
///
/// Commands are checked when latched (refused with a status, nothing latched):
///   * non-finite inputs → kInvalidArgument (the judge counts them);
///   * servo_jp, jaw_servo_jp, move_jp need the arm ENABLED and homed → kFault otherwise;
///   * hold needs power (ENABLED or PAUSED) → kFault otherwise;
///   * state_command is always latched; the arm decides (a refused transition makes write()
///     return that status).
/// One motion command is latched at a time (servo_jp, move_jp or hold: the last one wins); the
/// jaw goal and the state command have slots of their own. write() delivers the state command
/// first, then the motion and jaw commands.
class SimRobotIo final : public RobotIo {
 public:
  SimRobotIo(const sim_arm::FirmwareSimConfig& config, PsmModel model, std::uint64_t seed);

  Status configure() override;
  Status activate() override;
  Status deactivate() override;

  Status read(Timestamp now) override;
  Status write(Timestamp now) override;

  const RobotState& state() const override { return state_; }
  RobotIoCounters counters() const override { return counters_; }

  Status state_command(StateCommand command) override;
  Status servo_jp(const JointPositions& goal) override;
  Status jaw_servo_jp(double goal_rad) override;
  Status move_jp(const JointPositions& goal) override;
  Status hold() override;

  std::string_view backend() const override { return "sim"; }

  /// The simulated arm, for tests, the scene and the standalone firmware_sim.
  sim_arm::SimulatedPsm& arm() { return arm_; }
  const sim_arm::SimulatedPsm& arm() const { return arm_; }
  sim_arm::Judge& judge() { return arm_.judge(); }
  const sim_arm::Judge& judge() const { return arm_.judge(); }

 private:
  enum class Lifecycle { kUnconfigured, kInactive, kActive };
  enum class MotionKind { kNone, kServo, kMove, kHold };

  Status check_active() const;
  /// Starts the arm's clock at the first cyclic call, then runs it to `now`.
  void step_arm(Timestamp now);
  void refresh_state(Timestamp now);
  Status motion_allowed(std::string_view command) const;

  sim_arm::SimulatedPsm arm_;
  Lifecycle lifecycle_ = Lifecycle::kUnconfigured;
  bool clock_started_ = false;

  std::optional<StateCommand> pending_state_command_;
  MotionKind pending_motion_ = MotionKind::kNone;
  JointPositions pending_goal_;
  std::optional<double> pending_jaw_goal_;

  RobotState state_;
  std::uint64_t seen_operating_state_version_ = 0;
  RobotIoCounters counters_;
};

/// Builds the `sim` backend: loads cfg.config_file (default_firmware_sim_config_path(config_dir)
/// when empty) and the kinematics file its "arm" section names
/// (default_psm_kinematics_path(config_dir) when it names none); `config_dir` is the shipped
/// configuration. Throws ConfigError naming the file and field on a bad configuration.
std::unique_ptr<SimRobotIo> make_sim_robot_io(const SimRobotIoConfig& cfg,
                                              const std::filesystem::path& config_dir);
/// Same from an already loaded (and possibly modified) config; `file` names it in errors.
std::unique_ptr<SimRobotIo> make_sim_robot_io(sim_arm::FirmwareSimConfig config,
                                              const std::filesystem::path& file,
                                              std::uint64_t seed);

/// Registers the `sim` backend (make_sim_robot_io of the "robot_io"/"sim" section) in
/// make_robot_io. Programs that offer the simulated arm call it once at start-up, before any
/// thread calls make_robot_io; calling it again changes nothing.
void register_sim_robot_io();

}  // namespace needlepick::sim_backend
