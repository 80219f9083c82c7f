// Helpers shared by the scene model tests: poses built from the needle geometry.
#pragma once

#include <cmath>
#include <numbers>
#include <random>

#include "core/frames.h"
#include "firmware_sim/world/needle.h"

namespace needlepick::sim_world::testing {

inline constexpr double kDeg = std::numbers::pi / 180.0;

/// X_TN for jaws that hold the wire square at arc length s: the wire point at (0, 0, -depth) in T,
/// the tangent along x_T, the inward normal along y_T and the needle normal along z_T, then the
/// needle turned by `tilt_rad` about the tangent (x_T) at that point.
inline Pose square_grasp_X_TN(const Needle& needle, double s, double depth_m,
                              double tilt_rad = 0.0) {
  Pose X_TA = Pose::Identity();  // A: the Frenet frame of the needle at s
  X_TA.linear() = Eigen::AngleAxisd(tilt_rad, Vector3::UnitX()).toRotationMatrix();
  X_TA.translation() = Vector3(0.0, 0.0, -depth_m);
  return X_TA * needle.frenet_frame(s).inverse();
}

inline Pose random_pose(std::mt19937_64& rng, double max_translation_m) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  Pose X = Pose::Identity();
  const Vector3 axis = Vector3(u(rng), u(rng), u(rng)).normalized();
  X.rotate(Eigen::AngleAxisd(3.0 * u(rng), axis));
  X.translation() = max_translation_m * Vector3(u(rng), u(rng), u(rng));
  return X;
}

}  // namespace needlepick::sim_world::testing
