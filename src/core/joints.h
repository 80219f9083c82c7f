// Typed joint-space quantities of the PSM. The six joints, in dVRK order, are
//   0 outer yaw [rad], 1 outer pitch [rad], 2 insertion [m], 3 roll [rad],
//   4 wrist pitch [rad], 5 wrist yaw [rad];
// the jaw is a separate one-joint quantity (rad). Different tags keep positions, velocities and
// efforts from being mixed by accident while storing plain fixed-size Eigen vectors.
#pragma once

#include <Eigen/Core>
#include <array>
#include <initializer_list>
#include <stdexcept>

namespace needlepick {

inline constexpr int kPsmJointCount = 6;
using Vector6 = Eigen::Matrix<double, kPsmJointCount, 1>;

template <typename Tag>
class JointVector {
 public:
  JointVector() : value_(Vector6::Zero()) {}
  explicit JointVector(const Vector6& value) : value_(value) {}
  JointVector(std::initializer_list<double> values) : value_(Vector6::Zero()) {
    if (values.size() != kPsmJointCount) throw std::invalid_argument("JointVector needs 6 values");
    int i = 0;
    for (double v : values) value_[i++] = v;
  }
  static JointVector from_array(const std::array<double, kPsmJointCount>& a) {
    return JointVector(Vector6(a.data()));
  }

  double operator[](int i) const { return value_[i]; }
  double& operator[](int i) { return value_[i]; }
  const Vector6& vector() const { return value_; }
  Vector6& vector() { return value_; }
  std::array<double, kPsmJointCount> to_array() const {
    std::array<double, kPsmJointCount> a{};
    for (int i = 0; i < kPsmJointCount; ++i) a[static_cast<std::size_t>(i)] = value_[i];
    return a;
  }
  bool all_finite() const { return value_.allFinite(); }

  friend bool operator==(const JointVector& a, const JointVector& b) {
    return a.value_ == b.value_;
  }

 private:
  Vector6 value_;
};

struct JointPositionTag {};
struct JointVelocityTag {};
struct JointEffortTag {};

/// Joint positions: rad for revolute joints, m for the insertion joint.
using JointPositions = JointVector<JointPositionTag>;
/// Joint velocities: rad/s, insertion m/s.
using JointVelocities = JointVector<JointVelocityTag>;
/// Joint efforts: N·m, insertion N.
using JointEfforts = JointVector<JointEffortTag>;

/// Index of the prismatic insertion joint.
inline constexpr int kInsertionJoint = 2;
/// Index of the roll joint, whose solutions repeat every 2*pi.
inline constexpr int kRollJoint = 3;

}  // namespace needlepick
