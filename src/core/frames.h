// Poses and frames. needlepick names a pose by its monogram: `X_AB` is the pose of
// frame B expressed in frame A, so that `p_A = X_AB * p_B`. Frames used across the project:
//   W workspace (checkerboard)   R PSM base = remote centre of motion (dVRK PSM1_base)
//   E left camera                F right camera
//   K wrist-yaw point, dVRK's `local/measured_cp`     T jaw tip     N needle
// All lengths are metres and all angles radians.
#pragma once

#include <Eigen/Geometry>
#include <array>

namespace needlepick {

/// A rigid transform; always a proper rotation plus a translation in metres.
using Pose = Eigen::Isometry3d;
using Vector3 = Eigen::Vector3d;
using Rotation = Eigen::Matrix3d;
/// A 6-vector twist or wrench, linear part first: [v (m/s); w (rad/s)].
using Twist = Eigen::Matrix<double, 6, 1>;

/// Row-major 4x4 homogeneous matrix, the form used on the command line and in JSON.
using RowMajor4x4 = std::array<std::array<double, 4>, 4>;

/// Builds a pose from 16 row-major numbers. Does not validate; see `is_rigid_transform`.
Pose pose_from_row_major(const std::array<double, 16>& m);
RowMajor4x4 to_row_major(const Pose& X);

/// True when the upper-left 3x3 is a rotation (orthonormal, det +1) within `tolerance`, the last
/// row is [0 0 0 1] and every entry is finite.
bool is_rigid_transform(const Eigen::Matrix4d& m, double tolerance = 1e-6);
bool is_rotation(const Rotation& R, double tolerance = 1e-6);

/// Angle (rad, in [0, pi]) of the rotation that takes R_a to R_b.
double rotation_angle_between(const Rotation& R_a, const Rotation& R_b);

/// Rotation vector (axis * angle, rad) of R, robust near 0 and pi.
Vector3 rotation_log(const Rotation& R);

/// The rotation of rotation vector `w` (axis * angle, rad): the inverse of rotation_log.
Rotation rotation_exp(const Vector3& w);

/// Wraps an angle to (-pi, pi].
double wrap_angle(double angle_rad);

/// The angle equal to `angle_rad` modulo 2*pi that is nearest to `reference_rad`.
double nearest_equivalent_angle(double angle_rad, double reference_rad);

}  // namespace needlepick
