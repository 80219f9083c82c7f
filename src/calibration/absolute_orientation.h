// Rigid registration of corresponding 3D points: Horn's closed-form absolute orientation with
// unit quaternions (Horn 1987, JOSA A 4(4):629), as the paper uses to find X_RW from the tool tip
// touching board corners, made robust to gross outliers by consensus over minimal triples.
//
// Horn's method is written here rather than taken from Eigen because the paper names it and it
// is short; tests cross-check it against Eigen::umeyama.
#pragma once

#include <cstdint>
#include <vector>

#include "core/frames.h"
#include "core/status.h"

namespace needlepick {

/// One correspondence: the same physical point measured in frame A and in frame B.
struct PointPair {
  Vector3 p_A;
  Vector3 p_B;
};

/// Least-squares X_AB (p_A = X_AB * p_B) from at least three non-collinear pairs (Horn).
/// Refuses fewer than 3 pairs, non-finite input and (near-)collinear points.
Result<Pose> horn_absolute_orientation(const std::vector<PointPair>& pairs);

struct RobustRegistrationOptions {
  /// A pair is an inlier when its residual |p_A - X_AB p_B| is below this. Unit: m.
  /// Default 0.003 (three times the ~1 mm accuracy the paper reports for X_RW).
  double inlier_threshold_m = 0.003;
  /// Minimal triples tried; all of them when there are fewer. Default 5000.
  int max_triples = 5000;
  /// Seed for sampling triples when not all are tried. Default 1.
  std::uint64_t seed = 1;
  /// A triple whose smallest triangle height is below this is skipped as degenerate. Unit: m.
  /// Default 0.002.
  double min_triangle_height_m = 0.002;
};

struct RegistrationResult {
  Pose X_AB = Pose::Identity();
  /// Residuals |p_A - X_AB p_B| of every pair, inliers and outliers. Unit: m.
  std::vector<double> residuals_m;
  std::vector<int> inliers;
  std::vector<int> outliers;
  /// Over the inliers. Unit: m.
  double rms_m = 0.0;
  double max_m = 0.0;
};

/// Robust registration: the largest consensus set over minimal triples (exhaustive for small
/// sets, sampled otherwise), refitted with Horn on its inliers until the set stops changing.
/// Fails when fewer than three pairs agree.
Result<RegistrationResult> register_points(const std::vector<PointPair>& pairs,
                                           const RobustRegistrationOptions& options = {});

}  // namespace needlepick
