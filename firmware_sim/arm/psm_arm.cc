#include "firmware_sim/arm/psm_arm.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace needlepick::sim_arm {
namespace {

constexpr std::int64_t kNanosPerSecond = 1'000'000'000;
// Below this speed an axis counts as at rest for the stick-slip friction model. rad/s (m/s).
constexpr double kRestSpeed = 1e-6;

std::string_view axis_name(int axis) { return kAxisNames[static_cast<std::size_t>(axis)]; }

bool is_revolute_axis(int axis) { return axis != kInsertionJoint; }

double quantise(double value, double resolution) {
  return resolution > 0.0 ? std::round(value / resolution) * resolution : value;
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// TrapezoidalMove

TrapezoidalMove::TrapezoidalMove(const AxisVector& start, const AxisVector& goal,
                                 const AxisVector& v_max, const AxisVector& a_max,
                                 unsigned axis_mask, Timestamp t0)
    : start_(start), goal_(goal), mask_(axis_mask), t0_(t0) {
  // Path parameter s goes 0 → 1; axis i moves d_i·s, so its speed and acceleration are
  // |d_i|·ṡ and |d_i|·s̈. The tightest axis bounds ṡ and s̈.
  double s_speed = std::numeric_limits<double>::infinity();
  double s_accel = std::numeric_limits<double>::infinity();
  for (int i = 0; i < kArmAxisCount; ++i) {
    if ((mask_ & (1u << i)) == 0) continue;
    const double d = std::abs(goal_[i] - start_[i]);
    if (d <= 0.0) continue;
    s_speed = std::min(s_speed, v_max[i] / d);
    s_accel = std::min(s_accel, a_max[i] / d);
  }
  if (!std::isfinite(s_speed)) return;  // nothing moves: finished at t0
  accel_ = s_accel;
  if (s_speed * s_speed / s_accel >= 1.0) {
    // Triangular: the cruise speed is never reached.
    accel_time_s_ = std::sqrt(1.0 / s_accel);
    peak_speed_ = s_accel * accel_time_s_;
    duration_s_ = 2.0 * accel_time_s_;
  } else {
    accel_time_s_ = s_speed / s_accel;
    peak_speed_ = s_speed;
    duration_s_ = 2.0 * accel_time_s_ + (1.0 / s_speed - accel_time_s_);
  }
}

void TrapezoidalMove::sample(Timestamp t, AxisVector& position, AxisVector& velocity) const {
  const double tau = std::clamp(to_seconds(t - t0_), 0.0, duration_s_);
  double s = 1.0;
  double ds = 0.0;
  if (duration_s_ > 0.0) {
    const double cruise_end = duration_s_ - accel_time_s_;
    if (tau < accel_time_s_) {
      s = 0.5 * accel_ * tau * tau;
      ds = accel_ * tau;
    } else if (tau < cruise_end) {
      s = 0.5 * accel_ * accel_time_s_ * accel_time_s_ + peak_speed_ * (tau - accel_time_s_);
      ds = peak_speed_;
    } else {
      const double left = duration_s_ - tau;
      s = 1.0 - 0.5 * accel_ * left * left;
      ds = accel_ * left;
    }
  }
  for (int i = 0; i < kArmAxisCount; ++i) {
    if ((mask_ & (1u << i)) == 0) continue;
    const double d = goal_[i] - start_[i];
    position[i] = tau >= duration_s_ ? goal_[i] : start_[i] + d * s;
    velocity[i] = d * ds;
  }
}

// ------------------------------------------------------------------------------------------------
// SimulatedPsm

std::string_view arm_phase_name(ArmPhase phase) {
  switch (phase) {
    case ArmPhase::kDisabled:
      return "DISABLED";
    case ArmPhase::kPowering:
      return "POWERING";
    case ArmPhase::kEnabled:
      return "ENABLED";
    case ArmPhase::kHoming:
      return "HOMING";
    case ArmPhase::kPaused:
      return "PAUSED";
    case ArmPhase::kFault:
      return "FAULT";
  }
  return "FAULT";
}

namespace {

AxisVector limits_of(const PsmModel& model, bool upper) {
  AxisVector v;
  const PsmKinematicsConfig& k = model.config();
  for (int i = 0; i < kPsmJointCount; ++i) {
    const DhRow& row = k.joints[static_cast<std::size_t>(i)];
    v[i] = upper ? row.upper : row.lower;
  }
  v[kJawAxis] = upper ? k.jaw_upper_rad : k.jaw_lower_rad;
  return v;
}

}  // namespace

SimulatedPsm::SimulatedPsm(const ArmConfig& arm, const JudgeConfig& judge, PsmModel model,
                           std::uint64_t seed, Timestamp origin)
    : config_(arm),
      model_(std::move(model)),
      judge_(judge, limits_of(model_, false), limits_of(model_, true)),
      noise_rng_(seed),
      lower_(limits_of(model_, false)),
      upper_(limits_of(model_, true)),
      tick_period_s_(1.0 / arm.pid_rate_hz),
      origin_(origin),
      now_(origin),
      last_tick_time_(origin),
      last_message_time_(origin),
      watchdog_timeout_(from_seconds(arm.watchdog_timeout_s)),
      error_(arm.error) {
  for (int i = 0; i < kArmAxisCount; ++i) {
    const AxisConfig& a = config_.axes[static_cast<std::size_t>(i)];
    kp_[i] = a.p_gain;
    kd_[i] = a.d_gain;
    inertia_[i] = a.inertia;
    viscous_[i] = a.viscous_friction;
    coulomb_[i] = a.coulomb_friction;
    effort_limit_[i] = a.effort_limit;
    tolerance_[i] = a.tracking_tolerance;
    resolution_[i] = a.encoder_resolution;
    position_noise_[i] = a.position_noise;
    velocity_noise_[i] = a.velocity_noise;
    move_v_max_[i] = a.move_velocity_limit;
    move_a_max_[i] = a.move_acceleration_limit;
  }
  for (int i = 0; i < kPsmJointCount; ++i) {
    x_[i] = config_.initial_joints[static_cast<std::size_t>(i)];
  }
  x_[kJawAxis] = config_.initial_jaw_rad;
  error_.reset(x_);
  sample_encoders();
  setpoint_position_ = measured_position_;
  refresh_operating_state();
}

bool SimulatedPsm::set_clock_origin(Timestamp origin) {
  if (clock_used_) return false;
  origin_ = origin;
  now_ = origin;
  last_tick_time_ = origin;
  last_message_time_ = origin;
  for (ServoStream& s : streams_) s = ServoStream{};
  return true;
}

Timestamp SimulatedPsm::tick_time(std::uint64_t index) const {
  // Exact integer nanoseconds of tick `index` (1500 Hz has no whole-nanosecond period).
  const auto rate = static_cast<std::uint64_t>(config_.pid_rate_hz);
  const auto ns = static_cast<std::int64_t>((index / rate) * kNanosPerSecond +
                                            ((index % rate) * kNanosPerSecond) / rate);
  return origin_ + Timestamp{ns};
}

void SimulatedPsm::step_to(Timestamp now) {
  clock_used_ = true;
  if (now <= now_) return;
  while (tick_time(tick_index_ + 1) <= now) {
    ++tick_index_;
    tick(tick_time(tick_index_));
  }
  now_ = now;
}

bool SimulatedPsm::powered() const {
  return phase_ == ArmPhase::kPowering || phase_ == ArmPhase::kEnabled ||
         phase_ == ArmPhase::kHoming || phase_ == ArmPhase::kPaused;
}

bool SimulatedPsm::pid_on() const {
  return phase_ == ArmPhase::kEnabled || phase_ == ArmPhase::kHoming || phase_ == ArmPhase::kPaused;
}

void SimulatedPsm::tick(Timestamp t) {
  last_tick_time_ = t;

  if (powered() && t - last_message_time_ > watchdog_timeout_) {
    fault(JudgeEventKind::kWatchdogFault, -1, "watchdog");
  }
  if (phase_ == ArmPhase::kPowering && t >= power_on_done_) enter_enabled();

  if (move_active_) {
    move_.sample(t, setpoint_position_, setpoint_velocity_);
    streams_[0].last_setpoint_time = t;
    if (homing_) streams_[1].last_setpoint_time = t;
    if (move_.finished(t)) {
      move_active_ = false;
      for (int i = 0; i < kArmAxisCount; ++i) {
        if ((move_.axis_mask() & (1u << i)) != 0) setpoint_velocity_[i] = 0.0;
      }
      if (homing_) {
        homing_ = false;
        is_homed_ = true;
        phase_ = ArmPhase::kEnabled;
      }
      refresh_operating_state();
    }
  } else {
    // A servo stream that stopped keeps its last setpoint (as the dVRK does) but loses its
    // velocity feed-forward, which would otherwise push the arm past the setpoint.
    if (t > streams_[0].feedforward_until) {
      setpoint_velocity_.head<kPsmJointCount>().setZero();
    }
    if (t > streams_[1].feedforward_until) setpoint_velocity_[kJawAxis] = 0.0;
  }

  if (pid_on()) {
    for (int i = 0; i < kArmAxisCount; ++i) {
      const double error = setpoint_position_[i] - measured_position_[i];
      if (std::abs(error) > tolerance_[i]) {
        char reason[128];
        std::snprintf(reason, sizeof reason, "tracking error on %.*s (%.4g %s > %.4g)",
                      static_cast<int>(axis_name(i).size()), axis_name(i).data(), std::abs(error),
                      is_revolute_axis(i) ? "rad" : "m", tolerance_[i]);
        fault(JudgeEventKind::kTrackingFault, i, reason);
        break;
      }
    }
  }
  if (pid_on()) {
    const AxisVector u = kp_.cwiseProduct(setpoint_position_ - measured_position_) +
                         kd_.cwiseProduct(setpoint_velocity_ - measured_velocity_);
    effort_ = u.cwiseMax(-effort_limit_).cwiseMin(effort_limit_);
  } else {
    effort_.setZero();
  }

  integrate_plant();
  error_.update(x_);
  sample_encoders();

  if (judge_.watches_workspace()) {
    judge_.judge_tick(t, true_tool_tip().translation());
  } else {
    judge_.count_tick();
  }
}

void SimulatedPsm::integrate_plant() {
  const int substeps = config_.plant_substeps;
  const double h = tick_period_s_ / substeps;
  for (int i = 0; i < kArmAxisCount; ++i) {
    if (blocked_[static_cast<std::size_t>(i)]) {
      v_[i] = 0.0;
      continue;
    }
    const double u = effort_[i];
    const double fc = coulomb_[i];
    double v = v_[i];
    double x = x_[i];
    for (int k = 0; k < substeps; ++k) {
      if (std::abs(v) < kRestSpeed && std::abs(u) <= fc) {
        // Karnopp stick: static friction cancels the effort.
        v = 0.0;
        continue;
      }
      const double friction =
          std::abs(v) < kRestSpeed ? std::copysign(fc, u) : std::copysign(fc, v);
      const double v_next = v + h * (u - viscous_[i] * v - friction) / inertia_[i];
      // Friction may stop the axis but never reverse it within a step.
      v = (v != 0.0 && v * v_next < 0.0 && std::abs(u) <= fc) ? 0.0 : v_next;
      x += h * v;  // semi-implicit Euler: position uses the new velocity
    }
    v_[i] = v;
    x_[i] = x;
  }
}

void SimulatedPsm::sample_encoders() {
  for (int i = 0; i < kArmAxisCount; ++i) {
    const double n_position = normal_(noise_rng_);
    const double n_velocity = normal_(noise_rng_);
    measured_position_[i] = quantise(x_[i] + position_noise_[i] * n_position, resolution_[i]);
    measured_velocity_[i] = v_[i] + velocity_noise_[i] * n_velocity;
  }
}

void SimulatedPsm::enter_phase(ArmPhase phase) {
  phase_ = phase;
  refresh_operating_state();
}

void SimulatedPsm::enter_enabled() {
  phase_ = ArmPhase::kEnabled;
  hold_measured();
  if (home_pending_) {
    home_pending_ = false;
    start_homing();
  }
  refresh_operating_state();
}

void SimulatedPsm::hold_measured() {
  setpoint_position_ = measured_position_;
  setpoint_velocity_.setZero();
  for (ServoStream& s : streams_) {
    s.last_goal_time = Timestamp{-1};
    s.feedforward_until = Timestamp{0};
    s.last_setpoint_time = current_time();
  }
}

void SimulatedPsm::start_homing() {
  AxisVector goal;
  for (int i = 0; i < kPsmJointCount; ++i) {
    goal[i] = config_.home_joints[static_cast<std::size_t>(i)];
  }
  goal[kJawAxis] = config_.home_jaw_rad;
  goal = goal.cwiseMax(lower_).cwiseMin(upper_);
  // Start from the setpoint, not the noisy measurement, so the move begins without a step.
  move_ = TrapezoidalMove(setpoint_position_, goal, move_v_max_, move_a_max_, kAllAxesMask,
                          current_time());
  move_active_ = true;
  homing_ = true;
  is_homed_ = false;
  phase_ = ArmPhase::kHoming;
}

void SimulatedPsm::cancel_motion() {
  if (homing_) is_homed_ = false;
  move_active_ = false;
  homing_ = false;
  home_pending_ = false;
}

void SimulatedPsm::fault(JudgeEventKind kind, int axis, std::string reason) {
  cancel_motion();
  is_homed_ = false;
  effort_.setZero();
  judge_.record_fault(last_tick_time_, kind, axis, reason);
  fault_reason_ = std::move(reason);
  enter_phase(ArmPhase::kFault);
}

void SimulatedPsm::refresh_operating_state() {
  OperatingStateReport r;
  switch (phase_) {
    // SubState as the dVRK's: the arm's internal state name. In FAULT a real arm says "FAULT"
    // and sends the reason as an error message; the simulated one puts the reason here.
    case ArmPhase::kDisabled:
      r.state = OperatingState::kDisabled;
      r.sub_state = "DISABLED";
      break;
    case ArmPhase::kPowering:
      r.state = OperatingState::kDisabled;
      r.is_busy = true;
      r.sub_state = "POWERING";
      break;
    case ArmPhase::kEnabled:
      r.state = OperatingState::kEnabled;
      r.is_busy = move_active_;
      r.sub_state = is_homed_ ? "HOMED" : "ENABLED";
      break;
    case ArmPhase::kHoming:
      r.state = OperatingState::kEnabled;
      r.is_busy = true;
      r.sub_state = "HOMING";
      break;
    case ArmPhase::kPaused:
      r.state = OperatingState::kPaused;
      r.sub_state = "PAUSED";
      break;
    case ArmPhase::kFault:
      r.state = OperatingState::kFault;
      r.sub_state = fault_reason_;
      break;
  }
  r.is_homed = is_homed_;
  if (r.state != operating_state_.state || r.is_homed != operating_state_.is_homed ||
      r.is_busy != operating_state_.is_busy || r.sub_state != operating_state_.sub_state) {
    operating_state_ = std::move(r);
    ++operating_state_version_;
  }
}

}  // namespace needlepick::sim_arm
