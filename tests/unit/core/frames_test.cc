#include "core/frames.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <random>

using namespace needlepick;

TEST_CASE("Row-major pose round trip", "[core][frames]") {
  Pose X = Pose::Identity();
  X.rotate(Eigen::AngleAxisd(0.7, Vector3(1, 2, 3).normalized()));
  X.translation() = Vector3(0.01, -0.02, -0.12);
  const RowMajor4x4 m = to_row_major(X);
  std::array<double, 16> flat{};
  for (int r = 0; r < 4; ++r) {
    for (int c = 0; c < 4; ++c) flat[static_cast<std::size_t>(4 * r + c)] = m[r][c];
  }
  CHECK(flat[3] == X.translation().x());  // row-major: translation is the last column
  CHECK(pose_from_row_major(flat).isApprox(X, 1e-15));
  CHECK(is_rigid_transform(X.matrix()));
}

TEST_CASE("Rigid-transform checks reject bad matrices", "[core][frames]") {
  Eigen::Matrix4d M = Eigen::Matrix4d::Identity();
  CHECK(is_rigid_transform(M));
  M(0, 0) = -1.0;  // reflection, det -1
  CHECK_FALSE(is_rigid_transform(M));
  M = Eigen::Matrix4d::Identity();
  M(3, 0) = 0.1;
  CHECK_FALSE(is_rigid_transform(M));
  M = Eigen::Matrix4d::Identity();
  M(1, 3) = std::nan("");
  CHECK_FALSE(is_rigid_transform(M));
}

TEST_CASE("Rotation log and angle between, near 0 and pi", "[core][frames][property]") {
  std::mt19937_64 rng(GENERATE(range(1, 30)));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Vector3 axis = Vector3(u(rng), u(rng), u(rng)).normalized();
  const double angle = GENERATE(1e-9, 0.3, 2.0, std::numbers::pi - 1e-7);
  const Rotation R = Eigen::AngleAxisd(angle, axis).toRotationMatrix();
  const Vector3 w = rotation_log(R);
  CHECK(w.norm() == Approx(angle).margin(1e-7));
  CHECK(rotation_angle_between(Rotation::Identity(), R) == Approx(angle).margin(1e-7));
}

TEST_CASE("Rotation exp is Rodrigues' formula and inverts the log", "[core][frames][property]") {
  std::mt19937_64 rng(GENERATE(range(1, 30)));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  const Vector3 axis = Vector3(u(rng), u(rng), u(rng)).normalized();
  const double angle = GENERATE(0.0, 1e-9, 0.3, 2.0, std::numbers::pi - 1e-7);
  const Vector3 w = angle * axis;
  // Rodrigues' formula written out: I + sin(t) K + (1 - cos(t)) K^2, K the axis' cross matrix.
  Eigen::Matrix3d K;
  K << 0.0, -axis.z(), axis.y(), axis.z(), 0.0, -axis.x(), -axis.y(), axis.x(), 0.0;
  const Rotation expected =
      Rotation::Identity() + std::sin(angle) * K + (1.0 - std::cos(angle)) * K * K;
  const Rotation R = rotation_exp(w);
  CHECK(R.isApprox(expected, 1e-12));
  CHECK(is_rotation(R));
  if (angle > 0.0) CHECK(rotation_exp(rotation_log(R)).isApprox(R, 1e-9));
}

TEST_CASE("Angle wrapping", "[core][frames]") {
  CHECK(wrap_angle(3.0 * std::numbers::pi) == Approx(std::numbers::pi));
  CHECK(wrap_angle(-std::numbers::pi) == Approx(std::numbers::pi));
  CHECK(wrap_angle(0.5) == Approx(0.5));
  CHECK(nearest_equivalent_angle(0.1, 6.3) == Approx(0.1 + 2 * std::numbers::pi));
  CHECK(nearest_equivalent_angle(0.1, -6.0) == Approx(0.1 - 2 * std::numbers::pi));
}
