// The simulated dVRK PSM below the CRTK interface: per-axis dynamics driven by
// the dVRK PID at 1500 Hz, encoders, joint limits, the tracking-error fault, the 30 ms watchdog,
// the power/homing state machine, move_jp trajectories and the arm's systematic error. It is a
// plain step object: time moves only through step_to(now), so a real or a simulated clock can
// drive it; the sensor noise comes from the seed, the systematic error from the arm's own seed.
#pragma once

#include <algorithm>
#include <array>
#include <cstdint>
#include <random>
#include <string>
#include <string_view>

#include "core/frames.h"
#include "core/joints.h"
#include "core/status.h"
#include "core/time.h"
#include "firmware_sim/arm/arm_config.h"
#include "firmware_sim/arm/cable_error_model.h"
#include "firmware_sim/arm/judge.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io.h"

namespace needlepick::sim_arm {

/// A straight line in joint space from rest to rest with a trapezoidal speed profile: the
/// time-optimal such motion under per-axis velocity and acceleration limits (the axis that
/// needs longest sets the pace, the others are scaled down so that all arrive together).
class TrapezoidalMove {
 public:
  TrapezoidalMove() = default;
  /// Axes whose bit is set in `axis_mask` move from `start` to `goal`; the others are ignored.
  TrapezoidalMove(const AxisVector& start, const AxisVector& goal, const AxisVector& v_max,
                  const AxisVector& a_max, unsigned axis_mask, Timestamp t0);

  /// Position and velocity of the moving axes at `t` (others are left untouched).
  void sample(Timestamp t, AxisVector& position, AxisVector& velocity) const;
  bool finished(Timestamp t) const { return t >= t0_ + from_seconds(duration_s_); }
  double duration_s() const { return duration_s_; }
  const AxisVector& goal() const { return goal_; }
  unsigned axis_mask() const { return mask_; }

 private:
  AxisVector start_ = AxisVector::Zero();
  AxisVector goal_ = AxisVector::Zero();
  unsigned mask_ = 0;
  Timestamp t0_{0};
  // Profile of the path parameter s in [0, 1].
  double accel_ = 0.0;
  double peak_speed_ = 0.0;
  double accel_time_s_ = 0.0;
  double duration_s_ = 0.0;
};

/// Internal phase of the arm; CRTK's operating_state is derived from it.
enum class ArmPhase { kDisabled, kPowering, kEnabled, kHoming, kPaused, kFault };
std::string_view arm_phase_name(ArmPhase phase);

/// Bit masks of axes for TrapezoidalMove.
inline constexpr unsigned kJointAxesMask = (1u << kPsmJointCount) - 1u;
inline constexpr unsigned kAllAxesMask = (1u << kArmAxisCount) - 1u;

/// The simulated PSM (six joints and the jaw), stepped in fixed PID ticks.
///
/// Command rules (each returns a Status and changes nothing when refused):
///   * Any non-finite command is refused (kInvalidArgument) and counted by the judge.
///   * servo_jp, jaw_servo_jp and move_jp need ENABLED and homed (kFault otherwise); servo_jp
///     cancels a move_jp in progress. Goals outside the limits are clamped with a warning.
///   * hold needs power (ENABLED or PAUSED); during HOMING it stops the homing (not homed).
///   * enable: DISABLED/FAULT → POWERING → (power_on_time_s) → ENABLED; home: ENABLED → HOMING
///     (a move_jp to the home joints) → ENABLED + homed; `home` during POWERING homes as soon as
///     the power is up; pause: ENABLED/HOMING → PAUSED (holds); resume: PAUSED → ENABLED;
///     disable: anything → DISABLED; unhome clears is_homed.
///   * FAULT (tracking error, watchdog, power loss) turns the PID off and clears is_homed; only
///     a new enable or disable leaves it.
/// Every accepted command also counts as a message from the PC for the watchdog.
class SimulatedPsm {
 public:
  /// The arm starts DISABLED at ArmConfig::initial_joints; its clock starts at `origin`.
  SimulatedPsm(const ArmConfig& arm, const JudgeConfig& judge, PsmModel model, std::uint64_t seed,
               Timestamp origin = Timestamp{0});

  // ---- Time ----
  /// Runs every PID tick up to and including `now`. Earlier times are ignored.
  void step_to(Timestamp now);
  /// Moves the clock origin to `origin`; only allowed before any tick or command (false then).
  bool set_clock_origin(Timestamp origin);
  /// The latest time passed to step_to (or the origin); commands happen at this time.
  Timestamp now() const { return now_; }
  /// Time of the last PID tick, which stamps the measured state.
  Timestamp last_tick_time() const { return last_tick_time_; }
  std::uint64_t tick_count() const { return tick_index_; }
  /// PID tick period. s.
  double tick_period_s() const { return tick_period_s_; }

  // ---- Commands (CRTK) ----
  Status state_command(StateCommand command);
  Status servo_jp(const JointPositions& goal);
  Status jaw_servo_jp(double goal_rad);
  Status move_jp(const JointPositions& goal);
  Status hold();
  /// A message from the PC that carries no command: feeds the watchdog.
  void keep_alive();

  // ---- State ----
  ArmPhase phase() const { return phase_; }
  /// CRTK operating_state (POWERING is DISABLED + busy, HOMING is ENABLED + busy).
  const OperatingStateReport& operating_state() const { return operating_state_; }
  /// Increases whenever operating_state() changes, so callers copy it only then.
  std::uint64_t operating_state_version() const { return operating_state_version_; }
  /// Encoder readings (quantised, noisy), velocities and PID efforts, stamped with the tick.
  JointState measured_js() const;
  JointState setpoint_js() const;
  JawState jaw_measured_js() const;
  JawState jaw_setpoint_js() const;
  /// Nominal FK (PsmModel::forward) of measured_js / setpoint_js: what dVRK publishes.
  Pose measured_cp() const;
  Pose setpoint_cp() const;
  bool is_homed() const { return is_homed_; }
  bool is_busy() const { return operating_state_.is_busy; }
  /// The fault reason ("watchdog", "tracking error on pitch ...", "power loss").
  const std::string& fault_reason() const { return fault_reason_; }

  // ---- Ground truth (not visible to the controller) ----
  /// True joint positions: the encoder-space plant position through the arm's systematic error
  /// (CableErrorModel: backlash, cable stretch, offsets, jaw coupling).
  JointPositions true_joints() const;
  double true_jaw_rad() const { return x_[kJawAxis]; }
  /// FK of the true joints: the real pose of frame K and of the jaw tip T, in R.
  Pose true_measured_cp() const;
  Pose true_tool_tip() const;
  /// This arm's systematic error (drawn from ArmConfig::error.arm_seed, not from the seed).
  const CableErrorModel& error_model() const { return error_; }
  const Vector6& joint_offsets() const { return error_.joint_offsets(); }
  double insertion_scale_error() const { return error_.insertion_scale_error(); }

  // ---- Warnings ----
  /// Goals clamped to the joint limits so far, and the message of the last one.
  std::uint64_t limit_warning_count() const { return limit_warnings_; }
  const std::string& last_warning() const { return last_warning_; }

  // ---- Fault injection (tests) ----
  /// A jammed axis (collision, stuck cable) does not move whatever the effort.
  void set_axis_blocked(int axis, bool blocked);
  /// The amplifiers lose power: FAULT "power loss".
  void inject_power_loss();

  Judge& judge() { return judge_; }
  const Judge& judge() const { return judge_; }
  const PsmModel& model() const { return model_; }
  const ArmConfig& config() const { return config_; }
  const AxisVector& lower_limits() const { return lower_; }
  const AxisVector& upper_limits() const { return upper_; }

 private:
  Timestamp tick_time(std::uint64_t index) const;
  /// The time of whatever is happening now: a command (now_) or the tick being run.
  Timestamp current_time() const { return std::max(now_, last_tick_time_); }
  void tick(Timestamp t);
  void integrate_plant();
  void sample_encoders();
  bool pid_on() const;
  bool powered() const;
  void enter_phase(ArmPhase phase);
  void enter_enabled();
  void start_homing();
  void cancel_motion();
  void hold_measured();
  void fault(JudgeEventKind kind, int axis, std::string reason);
  void refresh_operating_state();
  /// Clamps the goal of `axis` into its limits, with a warning when it had to.
  double clamp_goal(std::string_view command, int axis, double goal);
  /// Applies a servo goal to axes [first, last) with judge checks and velocity feed-forward.
  void apply_servo(std::string_view command, int first, int last, const AxisVector& goal);
  JointPositions joints_of(const AxisVector& v) const;

  ArmConfig config_;
  PsmModel model_;
  Judge judge_;
  std::mt19937_64 noise_rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};

  AxisVector lower_;
  AxisVector upper_;
  AxisVector kp_, kd_, inertia_, viscous_, coulomb_, effort_limit_, tolerance_;
  AxisVector resolution_, position_noise_, velocity_noise_, move_v_max_, move_a_max_;

  // Plant state in encoder space (what a perfect encoder would read).
  AxisVector x_ = AxisVector::Zero();
  AxisVector v_ = AxisVector::Zero();
  AxisVector effort_ = AxisVector::Zero();
  std::array<bool, kArmAxisCount> blocked_{};
  // Sensing, refreshed every tick.
  AxisVector measured_position_ = AxisVector::Zero();
  AxisVector measured_velocity_ = AxisVector::Zero();
  // PID setpoint.
  AxisVector setpoint_position_ = AxisVector::Zero();
  AxisVector setpoint_velocity_ = AxisVector::Zero();

  // Servo streams: the arm joints (group 0) and the jaw (group 1).
  struct ServoStream {
    Timestamp last_goal_time{-1};
    Timestamp feedforward_until{0};
    Timestamp last_setpoint_time{0};
  };
  std::array<ServoStream, 2> streams_{};

  ArmPhase phase_ = ArmPhase::kDisabled;
  bool is_homed_ = false;
  bool home_pending_ = false;
  bool move_active_ = false;
  bool homing_ = false;
  TrapezoidalMove move_;
  std::string fault_reason_;
  OperatingStateReport operating_state_;
  std::uint64_t operating_state_version_ = 0;

  double tick_period_s_;
  Timestamp origin_;
  Timestamp now_;
  Timestamp last_tick_time_;
  std::uint64_t tick_index_ = 0;
  bool clock_used_ = false;
  Timestamp last_message_time_;
  Timestamp power_on_done_{0};
  Duration watchdog_timeout_;
  CableErrorModel error_;

  std::uint64_t limit_warnings_ = 0;
  std::string last_warning_;
};

}  // namespace needlepick::sim_arm
