#include "control/pbvs.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace needlepick::control {

double adaptive_gain(const PbvsConfig& c, double x) {
  const double span = c.gain_at_zero_per_s - c.gain_at_infinity_per_s;
  if (span <= 0.0) return c.gain_at_infinity_per_s;
  return span * std::exp(-c.gain_slope_at_zero_per_s_m * x / span) + c.gain_at_infinity_per_s;
}

PbvsController::PbvsController(const PbvsConfig& config) : config_(config) {
  TaskConfig check;
  check.pbvs = config;
  validate(check);
}

Vector3 PbvsController::step(const Vector3& error, double dt_s) {
  if (!error.allFinite() || !(dt_s > 0.0) || !std::isfinite(dt_s)) {
    velocity_.setZero();
    return velocity_;
  }
  const double e = error.norm();
  Vector3 desired = adaptive_gain(config_, e) * error;
  const double speed = desired.norm();
  if (speed > config_.max_speed_m_s) desired *= config_.max_speed_m_s / speed;
  // Never step past the target within this period.
  if (desired.norm() * dt_s > e) desired = error / dt_s;

  Vector3 change = desired - velocity_;
  const double max_change = config_.max_acceleration_m_s2 * dt_s;
  const bool braking = desired.norm() < velocity_.norm() && desired.dot(velocity_) >= 0.0;
  if (!braking && change.norm() > max_change) change *= max_change / change.norm();
  Vector3 next = braking ? desired : Vector3(velocity_ + change);
  // A lagging velocity that points away from the target would let the error grow: drop the
  // component that does, and never overshoot.
  const Vector3 dir = e > 0.0 ? Vector3(error / e) : Vector3::Zero();
  const double along = next.dot(dir);
  if (e == 0.0) {
    next.setZero();
  } else {
    const Vector3 lateral = next - along * dir;
    const double along_ok = std::clamp(along, 0.0, e / dt_s);
    // The lateral part may not make the new error longer than the old one:
    // |e − (a·dir + l)·dt|² ≤ e² ⇔ l²·dt² ≤ 2·a·e·dt − a²·dt².
    const double budget = 2.0 * along_ok * e * dt_s - along_ok * along_ok * dt_s * dt_s;
    const double l = lateral.norm();
    Vector3 lateral_ok = lateral;
    if (budget <= 0.0) {
      lateral_ok.setZero();
    } else if (l * dt_s > std::sqrt(budget)) {
      lateral_ok *= std::sqrt(budget) / (l * dt_s);
    }
    next = along_ok * dir + lateral_ok;
  }
  velocity_ = next;
  return velocity_;
}

}  // namespace needlepick::control
