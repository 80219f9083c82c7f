#include "control/trajectory.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace needlepick::control {

TrapezoidProfile TrapezoidProfile::fastest(double d, double v_max, double a_max) {
  TrapezoidProfile p;
  p.distance = std::max(d, 0.0);
  p.accel = a_max;
  if (p.distance == 0.0) return p;
  const double t_to_vmax = v_max / a_max;
  if (a_max * t_to_vmax * t_to_vmax >= p.distance) {  // triangular: never reaches v_max
    p.t_accel = std::sqrt(p.distance / a_max);
    p.v_peak = a_max * p.t_accel;
    p.duration = 2.0 * p.t_accel;
  } else {
    p.t_accel = t_to_vmax;
    p.v_peak = v_max;
    p.duration = 2.0 * t_to_vmax + (p.distance - a_max * t_to_vmax * t_to_vmax) / v_max;
  }
  return p;
}

TrapezoidProfile TrapezoidProfile::with_duration(double d, double T, double a_max) {
  TrapezoidProfile p;
  p.distance = std::max(d, 0.0);
  p.duration = T;
  if (p.distance == 0.0 || T <= 0.0) return p;
  // v·T − v²/a = d  →  v = (a·T − sqrt(a²T² − 4·a·d)) / 2 (the slower root).
  const double disc = std::max(a_max * a_max * T * T - 4.0 * a_max * p.distance, 0.0);
  p.v_peak = 0.5 * (a_max * T - std::sqrt(disc));
  p.accel = a_max;
  p.t_accel = p.v_peak / a_max;
  return p;
}

void TrapezoidProfile::sample(double t, double& s, double& v) const {
  if (distance == 0.0 || duration <= 0.0) {
    s = distance;
    v = 0.0;
    return;
  }
  t = std::clamp(t, 0.0, duration);
  const double t_decel = duration - t_accel;
  if (t < t_accel) {
    s = 0.5 * accel * t * t;
    v = accel * t;
  } else if (t < t_decel) {
    s = 0.5 * accel * t_accel * t_accel + v_peak * (t - t_accel);
    v = v_peak;
  } else {
    const double r = duration - t;
    s = distance - 0.5 * accel * r * r;
    v = accel * r;
  }
  s = std::min(s, distance);
}

JointTrajectory::JointTrajectory(const JointPositions& from, const JointPositions& to, Timestamp t0,
                                 const std::array<double, kPsmJointCount>& max_velocity,
                                 const std::array<double, kPsmJointCount>& max_acceleration)
    : from_(from), to_(to), t0_(t0) {
  // One normalised profile s(t) from 0 to 1 shared by all joints (a straight line in joint
  // space), as fast as the most constrained joint allows: its limits in units of "the whole
  // move" are v_i/d_i and a_i/d_i.
  double v_norm = std::numeric_limits<double>::infinity();
  double a_norm = std::numeric_limits<double>::infinity();
  for (int i = 0; i < kPsmJointCount; ++i) {
    const auto k = static_cast<std::size_t>(i);
    const double d = std::abs(to[i] - from[i]);
    if (d <= 0.0) continue;
    v_norm = std::min(v_norm, max_velocity[k] / d);
    a_norm = std::min(a_norm, max_acceleration[k] / d);
  }
  if (std::isfinite(v_norm) && std::isfinite(a_norm)) {
    profile_ = TrapezoidProfile::fastest(1.0, v_norm, a_norm);
  }
  duration_s_ = profile_.duration;
}

JointPositions JointTrajectory::position(Timestamp t) const {
  const double tau = to_seconds(t - t0_);
  if (tau >= duration_s_) return to_;
  double s = 0.0, v = 0.0;
  profile_.sample(tau, s, v);
  return JointPositions(from_.vector() + s * (to_.vector() - from_.vector()));
}

JointVelocities JointTrajectory::velocity(Timestamp t) const {
  double s = 0.0, v = 0.0;
  profile_.sample(to_seconds(t - t0_), s, v);
  return JointVelocities(v * (to_.vector() - from_.vector()));
}

LinearTrajectory::LinearTrajectory(const Vector3& from, const Vector3& to, Timestamp t0,
                                   double speed_m_s, double accel_m_s2)
    : from_(from), to_(to), t0_(t0) {
  const double d = (to - from).norm();
  dir_ = d > 0.0 ? Vector3((to - from) / d) : Vector3::Zero();
  profile_ = TrapezoidProfile::fastest(d, speed_m_s, accel_m_s2);
}

Vector3 LinearTrajectory::position(Timestamp t) const {
  double s = 0.0, v = 0.0;
  profile_.sample(to_seconds(t - t0_), s, v);
  return from_ + s * dir_;
}

}  // namespace needlepick::control
