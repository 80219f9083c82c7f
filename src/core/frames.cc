#include "core/frames.h"

#include <cmath>
#include <numbers>

namespace needlepick {

Pose pose_from_row_major(const std::array<double, 16>& m) {
  Eigen::Matrix4d M;
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) M(r, c) = m[static_cast<std::size_t>(4 * r + c)];
  }
  Pose X;
  X.matrix() = M;
  return X;
}

RowMajor4x4 to_row_major(const Pose& X) {
  RowMajor4x4 out{};
  const Eigen::Matrix4d& M = X.matrix();
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) {
      out[static_cast<std::size_t>(r)][static_cast<std::size_t>(c)] = M(r, c);
    }
  }
  return out;
}

bool is_rotation(const Rotation& R, double tolerance) {
  if (!R.allFinite()) return false;
  if ((R.transpose() * R - Rotation::Identity()).cwiseAbs().maxCoeff() > tolerance) return false;
  return std::abs(R.determinant() - 1.0) <= tolerance;
}

bool is_rigid_transform(const Eigen::Matrix4d& m, double tolerance) {
  if (!m.allFinite()) return false;
  if ((m.row(3) - Eigen::RowVector4d(0, 0, 0, 1)).cwiseAbs().maxCoeff() > tolerance) return false;
  return is_rotation(m.topLeftCorner<3, 3>(), tolerance);
}

double rotation_angle_between(const Rotation& R_a, const Rotation& R_b) {
  return rotation_log(R_a.transpose() * R_b).norm();
}

Vector3 rotation_log(const Rotation& R) {
  // Eigen's AngleAxis handles the angle-near-pi case through the symmetric part; it is accurate
  // to ~1e-8 rad near zero as well, which is enough for IK residuals.
  const Eigen::AngleAxisd aa(R);
  return aa.axis() * aa.angle();
}

Rotation rotation_exp(const Vector3& w) {
  const double angle = w.norm();
  if (angle < 1e-15) return Rotation::Identity();
  return Eigen::AngleAxisd(angle, w / angle).toRotationMatrix();
}

double wrap_angle(double angle_rad) {
  const double two_pi = 2.0 * std::numbers::pi;
  double a = std::fmod(angle_rad + std::numbers::pi, two_pi);
  if (a <= 0.0) a += two_pi;
  return a - std::numbers::pi;
}

double nearest_equivalent_angle(double angle_rad, double reference_rad) {
  const double two_pi = 2.0 * std::numbers::pi;
  return angle_rad + two_pi * std::nearbyint((reference_rad - angle_rad) / two_pi);
}

}  // namespace needlepick
