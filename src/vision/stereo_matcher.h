// Left/right pairing of marker blobs by the epipolar constraint, their triangulation, and the
// test that keeps a band partly hidden in one eye from being paired (see marker_tracker.h).
#pragma once

#include <array>
#include <optional>
#include <vector>

#include "core/frames.h"
#include "vision/marker_detector.h"
#include "vision/marker_tracker_config.h"
#include "vision/needle_model.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"

namespace needlepick {

/// An epipolar-consistent left/right pair of blobs and where it triangulates.
struct PairCandidate {
  /// Blob indices in each eye.
  int left = -1;
  int right = -1;
  /// Symmetric epipolar distance. Unit: px.
  double epipolar_px = 0.0;
  /// Triangulated position in the left-camera frame E. Unit: m.
  Vector3 p_E = Vector3::Zero();
};

/// Which blob in each eye is which marker (-1: none), and each one's distance from its
/// track's prediction.
struct MarkerAssignment {
  std::array<int, kMarkerCount> left{-1, -1, -1};
  std::array<int, kMarkerCount> right{-1, -1, -1};
  /// Unit: px.
  std::array<double, kMarkerCount> innovation_left{};
  std::array<double, kMarkerCount> innovation_right{};

  /// Markers assigned in both eyes.
  std::size_t paired_count() const;
};

/// A pair of one marker, triangulated.
struct MatchedPair {
  /// Symmetric epipolar distance. Unit: px.
  double epipolar_px = 0.0;
  /// Within the epipolar tolerance and the triangulator's geometry gates.
  bool ok = false;
  /// Unit: m, frame E.
  Vector3 p_E = Vector3::Zero();
};

class StereoMatcher {
 public:
  /// Cap on the candidate pairs kept, so that a scene full of green clutter cannot make the
  /// identity search explode (C(24,3)·6 ≈ 12k distance checks).
  static constexpr std::size_t kMaxPairCandidates = 24;

  /// Keeps references to `rig` and `triangulator` (its stateless functions only), which must
  /// outlive the matcher. Uses epipolar_tolerance_px and truncation_length_ratio.
  StereoMatcher(const StereoRig& rig, const Triangulator& triangulator,
                const MarkerTrackerConfig& config);

  /// Every left/right pair within the epipolar tolerance whose triangulation passes the
  /// geometry gates, the `kMaxPairCandidates` smallest epipolar distances first. `pairs` is
  /// replaced.
  void candidate_pairs(const std::vector<MarkerBlob>& left, const std::vector<MarkerBlob>& right,
                       std::vector<PairCandidate>& pairs);
  /// Triangulates the pairs `left_px[i]`–`right_px[i]` (distorted pixels); `out` is replaced.
  void triangulate(const std::vector<cv::Point2d>& left_px,
                   const std::vector<cv::Point2d>& right_px, std::vector<MatchedPair>& out);
  /// The eye in which a band of these lengths looks partly hidden (none: pair it). That eye's
  /// band is clearly shorter than in the other eye *and* than that eye saw it lately
  /// (`remembered_*_px`, 0: unknown, then never): a band pointing nearly at the camera is
  /// legitimately foreshortened more in one eye, but not suddenly.
  std::optional<Eye> partly_hidden_eye(double left_length_px, double right_length_px,
                                       double remembered_left_px, double remembered_right_px) const;

 private:
  const StereoRig& rig_;
  const Triangulator& triangulator_;
  double epipolar_tolerance_px_;
  double truncation_length_ratio_;
  // Per-frame buffers, reused.
  std::array<std::vector<cv::Point2d>, 2> px_;
  std::array<std::vector<cv::Point2d>, 2> undistorted_;
  std::vector<cv::Point2d> pair_left_, pair_right_;
  std::vector<TriangulatedPoint> points_;
};

}  // namespace needlepick
