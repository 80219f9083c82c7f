// Time-optimal point-to-point trajectories within velocity and acceleration bounds.
//   * JointTrajectory: a straight line in joint space (as dVRK's move_jp) along one trapezoidal
//     (or triangular) velocity profile, the fastest that keeps every joint within its velocity
//     and acceleration bounds; all joints start and arrive together.
//   * LinearTrajectory: a straight line in Cartesian space at a bounded speed (the final
//     approach along the jaw axis and the lift), orientation fixed.
// Pure functions of time after construction; no allocation.
#pragma once

#include <array>

#include "core/frames.h"
#include "core/joints.h"
#include "core/time.h"

namespace needlepick::control {

/// One axis: distance `d` ≥ 0 covered from rest to rest with |v| ≤ v_max, |a| ≤ a_max.
struct TrapezoidProfile {
  double distance = 0.0;
  double v_peak = 0.0;
  double accel = 0.0;
  double t_accel = 0.0;
  double duration = 0.0;
  /// The fastest profile.
  static TrapezoidProfile fastest(double distance, double v_max, double a_max);
  /// The profile covering `distance` in exactly `duration` (≥ the fastest) with the same
  /// acceleration bound, cruising slower.
  static TrapezoidProfile with_duration(double distance, double duration, double a_max);
  /// Position (from 0 to distance) and velocity at time t (clamped to [0, duration]).
  void sample(double t, double& s, double& v) const;
};

class JointTrajectory {
 public:
  JointTrajectory() = default;
  /// From `from` to `to` starting at `t0`. Limits must be > 0.
  JointTrajectory(const JointPositions& from, const JointPositions& to, Timestamp t0,
                  const std::array<double, kPsmJointCount>& max_velocity,
                  const std::array<double, kPsmJointCount>& max_acceleration);
  JointPositions position(Timestamp t) const;
  JointVelocities velocity(Timestamp t) const;
  bool finished(Timestamp t) const { return t >= end(); }
  Timestamp start() const { return t0_; }
  Timestamp end() const { return t0_ + from_seconds(duration_s_); }
  double duration_s() const { return duration_s_; }
  const JointPositions& goal() const { return to_; }

 private:
  JointPositions from_, to_;
  Timestamp t0_{0};
  double duration_s_ = 0.0;
  TrapezoidProfile profile_{};
};

class LinearTrajectory {
 public:
  LinearTrajectory() = default;
  /// Straight from `from` to `to` (positions, m) at up to `speed_m_s`, accelerating at
  /// `accel_m_s2`, starting at `t0`.
  LinearTrajectory(const Vector3& from, const Vector3& to, Timestamp t0, double speed_m_s,
                   double accel_m_s2);
  Vector3 position(Timestamp t) const;
  bool finished(Timestamp t) const { return t >= end(); }
  Timestamp end() const { return t0_ + from_seconds(profile_.duration); }
  double duration_s() const { return profile_.duration; }
  const Vector3& goal() const { return to_; }

 private:
  Vector3 from_ = Vector3::Zero();
  Vector3 to_ = Vector3::Zero();
  Vector3 dir_ = Vector3::Zero();
  Timestamp t0_{0};
  TrapezoidProfile profile_{};
};

}  // namespace needlepick::control
