// The systematic error of a cable-driven PSM (ArmErrorConfig): per-joint backlash, cable stretch
// under gravity and PID load, homing offsets with the insertion scale, and the EndoWrist's
// jaw/wrist coupling. Everything random is drawn once from the arm's own seed; the only state is
// the play operators', advanced once per PID tick without allocating.
#pragma once

#include <algorithm>
#include <array>

#include "core/joints.h"
#include "firmware_sim/arm/arm_config.h"
#include "kinematics/psm_model.h"

namespace needlepick::sim_arm {

/// A play (backlash) operator: the output follows the input only once the input has moved more
/// than half the width away from it, so the same input gives outputs `width` apart when reached
/// from below and from above. Rate-independent and deterministic (Krasnosel'skii–Pokrovskii).
class PlayOperator {
 public:
  PlayOperator() = default;
  /// `width` ≥ 0, in the unit of the input.
  explicit PlayOperator(double width) : half_width_(0.5 * width) {}
  /// Puts the output on the input (the slack centred).
  void reset(double input) { output_ = input; }
  /// Advances with a new input and returns the output.
  double update(double input) {
    output_ = std::clamp(output_, input - half_width_, input + half_width_);
    return output_;
  }
  double output() const { return output_; }
  double width() const { return 2.0 * half_width_; }

 private:
  double half_width_ = 0.0;
  double output_ = 0.0;
};

/// Maps the motor-side (encoder) joint positions of the simulated arm to its true link
/// positions. The order of the models is ArmErrorConfig's.
class CableErrorModel {
 public:
  /// Draws this arm's offsets, insertion scale and coupling from `config.arm_seed`.
  explicit CableErrorModel(const ArmErrorConfig& config);

  /// Centres every play operator on the motor positions (at start-up).
  void reset(const AxisVector& motor);
  /// One PID tick: the play operators follow the motor positions.
  void update(const AxisVector& motor);

  /// True link joints for motor positions `motor` (the jaw included, for the coupling) and PID
  /// efforts `effort`, the play operators being where update() left them.
  JointPositions true_joints(const AxisVector& motor, const AxisVector& effort,
                             const PsmModel& model) const;

  /// Cable stretch of yaw, pitch and insertion at link positions `q_link` under PID efforts
  /// `effort`: c·(τ_g − u). rad, rad, m.
  Vector3 stretch(const JointPositions& q_link, const AxisVector& effort,
                  const PsmModel& model) const;

  /// Drawn homing offsets (rad; m for the insertion) and relative insertion scale error.
  const Vector6& joint_offsets() const { return joint_offsets_; }
  double insertion_scale_error() const { return insertion_scale_error_; }
  /// Drawn jaw coupling: wrist pitch and wrist yaw error per radian of jaw. rad/rad.
  double wrist_pitch_per_jaw() const { return wrist_pitch_per_jaw_; }
  double wrist_yaw_per_jaw() const { return wrist_yaw_per_jaw_; }
  const PlayOperator& play(int joint) const { return play_[static_cast<std::size_t>(joint)]; }
  const ArmErrorConfig& config() const { return config_; }

 private:
  ArmErrorConfig config_;
  Vector6 joint_offsets_ = Vector6::Zero();
  double insertion_scale_error_ = 0.0;
  double wrist_pitch_per_jaw_ = 0.0;
  double wrist_yaw_per_jaw_ = 0.0;
  Vector3 gravity_R_ = Vector3(0.0, 0.0, -1.0);
  std::array<PlayOperator, kPsmJointCount> play_{};
};

}  // namespace needlepick::sim_arm
