#include "firmware_sim/arm/cable_error_model.h"

#include <cstdint>
#include <random>

namespace needlepick::sim_arm {
namespace {

// Indices of the EndoWrist joints whose cables share the jaw's (kAxisNames).
constexpr int kWristPitchAxis = 4;
constexpr int kWristYawAxis = 5;

}  // namespace

CableErrorModel::CableErrorModel(const ArmErrorConfig& config) : config_(config) {
  // One stream per arm, drawn in a fixed order whether or not each model is enabled, so that
  // switching one model off leaves the others' draws (the arm) unchanged.
  std::mt19937_64 rng(static_cast<std::uint64_t>(config_.arm_seed) * 0x9e3779b97f4a7c15ULL +
                      0x2545f4914f6cdd1dULL);
  std::normal_distribution<double> normal(0.0, 1.0);
  Vector6 offset_draw;
  for (int i = 0; i < kPsmJointCount; ++i) offset_draw[i] = normal(rng);
  const double scale_draw = normal(rng);
  const double pitch_coupling_draw = normal(rng);
  const double yaw_coupling_draw = normal(rng);
  if (config_.joint_offsets.enabled) {
    for (int i = 0; i < kPsmJointCount; ++i) {
      joint_offsets_[i] =
          config_.joint_offsets.std_dev[static_cast<std::size_t>(i)] * offset_draw[i];
    }
    insertion_scale_error_ = config_.joint_offsets.insertion_scale_std * scale_draw;
  }
  if (config_.jaw_coupling.enabled) {
    wrist_pitch_per_jaw_ = config_.jaw_coupling.wrist_pitch_std * pitch_coupling_draw;
    wrist_yaw_per_jaw_ = config_.jaw_coupling.wrist_yaw_std * yaw_coupling_draw;
  }
  const std::array<double, 3>& g = config_.cable_stretch.gravity_R;
  gravity_R_ = Vector3(g[0], g[1], g[2]).normalized();
  for (int i = 0; i < kPsmJointCount; ++i) {
    const double width =
        config_.backlash.enabled ? config_.backlash.width[static_cast<std::size_t>(i)] : 0.0;
    play_[static_cast<std::size_t>(i)] = PlayOperator(width);
  }
}

void CableErrorModel::reset(const AxisVector& motor) {
  for (int i = 0; i < kPsmJointCount; ++i) play_[static_cast<std::size_t>(i)].reset(motor[i]);
}

void CableErrorModel::update(const AxisVector& motor) {
  for (int i = 0; i < kPsmJointCount; ++i) play_[static_cast<std::size_t>(i)].update(motor[i]);
}

Vector3 CableErrorModel::stretch(const JointPositions& q_link, const AxisVector& effort,
                                 const PsmModel& model) const {
  if (!config_.cable_stretch.enabled) return Vector3::Zero();
  // The gravity load joint i's cable carries is the weight's component along the direction in
  // which that joint moves the wrist (the instrument and carriage hang on the outer joints).
  const Jacobian J = model.jacobian_geometric(q_link);
  Vector3 s;
  for (int i = 0; i < 3; ++i) {
    const Vector3 v = J.block<3, 1>(0, i);
    const double n = v.norm();
    const double along = n > 1e-9 ? gravity_R_.dot(v / n) : 0.0;
    const auto u = static_cast<std::size_t>(i);
    const double load = config_.cable_stretch.gravity_load[u] * along - effort[i];
    s[i] = config_.cable_stretch.compliance[u] * load;
  }
  return s;
}

JointPositions CableErrorModel::true_joints(const AxisVector& motor, const AxisVector& effort,
                                            const PsmModel& model) const {
  Vector6 q;
  for (int i = 0; i < kPsmJointCount; ++i) q[i] = play_[static_cast<std::size_t>(i)].output();
  q.head<3>() += stretch(JointPositions(q), effort, model);
  const double insertion = q[kInsertionJoint];
  q += joint_offsets_;
  q[kInsertionJoint] += insertion_scale_error_ * insertion;
  q[kWristPitchAxis] += wrist_pitch_per_jaw_ * motor[kJawAxis];
  q[kWristYawAxis] += wrist_yaw_per_jaw_ * motor[kJawAxis];
  return JointPositions(q);
}

}  // namespace needlepick::sim_arm
