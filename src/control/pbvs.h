// Position-based visual servoing of the tool tip (the paper's e(t) = s(m(t), a) − s*(t), with the
// features being 3D positions): a proportional law with ViSP's adaptive gain λ(‖e‖), a speed
// saturation that keeps the direction, and an acceleration bound for smooth starts. A step
// object; the caller integrates the velocity into the next Cartesian target.
#pragma once

#include "control/task_config.h"
#include "core/frames.h"

namespace needlepick::control {

/// λ(x) = (λ0 − λ∞)·exp(−λ'0·x/(λ0 − λ∞)) + λ∞ (vpAdaptiveGain). Unit: 1/s.
double adaptive_gain(const PbvsConfig& config, double error_norm_m);

class PbvsController {
 public:
  /// Throws std::invalid_argument for an invalid config (see validate(TaskConfig)).
  explicit PbvsController(const PbvsConfig& config);

  /// One control period: `error` = target − tool (m, any frame), `dt_s` > 0. Returns the
  /// commanded velocity (m/s, same frame): λ·e, saturated to max_speed along e, its change
  /// bounded by max_acceleration·dt except that braking is never limited and a step never
  /// carries the tool past the target (so with a still target the error never grows). A
  /// non-finite input returns zero and resets.
  Vector3 step(const Vector3& error, double dt_s);
  /// Forgets the velocity (start from rest).
  void reset() { velocity_.setZero(); }
  const Vector3& velocity() const { return velocity_; }
  const PbvsConfig& config() const { return config_; }

 private:
  PbvsConfig config_;
  Vector3 velocity_ = Vector3::Zero();
};

}  // namespace needlepick::control
