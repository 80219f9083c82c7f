#include "vision/stereo_matcher.h"

#include <algorithm>

namespace needlepick {
std::size_t MarkerAssignment::paired_count() const {
  std::size_t n = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) n += left[m] >= 0 && right[m] >= 0 ? 1 : 0;
  return n;
}

StereoMatcher::StereoMatcher(const StereoRig& rig, const Triangulator& triangulator,
                             const MarkerTrackerConfig& config)
    : rig_(rig),
      triangulator_(triangulator),
      epipolar_tolerance_px_(config.epipolar_tolerance_px),
      truncation_length_ratio_(config.truncation_length_ratio) {}

void StereoMatcher::candidate_pairs(const std::vector<MarkerBlob>& left,
                                    const std::vector<MarkerBlob>& right,
                                    std::vector<PairCandidate>& pairs) {
  const std::array<const std::vector<MarkerBlob>*, 2> blobs = {&left, &right};
  for (std::size_t e = 0; e < 2; ++e) {
    px_[e].clear();
    for (const MarkerBlob& b : *blobs[e]) px_[e].push_back(b.centroid_px);
    rig_.undistort(e == kLeftEye ? Eye::kLeft : Eye::kRight, px_[e], undistorted_[e]);
  }
  pairs.clear();
  for (std::size_t i = 0; i < left.size(); ++i) {
    for (std::size_t j = 0; j < right.size(); ++j) {
      const double epi =
          triangulator_.epipolar_distance_px(undistorted_[kLeftEye][i], undistorted_[kRightEye][j]);
      if (epi <= epipolar_tolerance_px_) {
        pairs.push_back({static_cast<int>(i), static_cast<int>(j), epi, Vector3::Zero()});
      }
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const PairCandidate& a, const PairCandidate& b) {
    return a.epipolar_px < b.epipolar_px;
  });
  if (pairs.size() > kMaxPairCandidates) pairs.resize(kMaxPairCandidates);
  pair_left_.clear();
  pair_right_.clear();
  for (const PairCandidate& p : pairs) {
    pair_left_.push_back(undistorted_[kLeftEye][static_cast<std::size_t>(p.left)]);
    pair_right_.push_back(undistorted_[kRightEye][static_cast<std::size_t>(p.right)]);
  }
  triangulator_.triangulate_undistorted(pair_left_, pair_right_, points_);
  std::size_t kept = 0;
  for (std::size_t i = 0; i < pairs.size(); ++i) {
    if (!triangulator_.passes_geometry(points_[i])) continue;
    pairs[i].p_E = points_[i].p_E;
    pairs[kept++] = pairs[i];
  }
  pairs.resize(kept);
}

void StereoMatcher::triangulate(const std::vector<cv::Point2d>& left_px,
                                const std::vector<cv::Point2d>& right_px,
                                std::vector<MatchedPair>& out) {
  rig_.undistort(Eye::kLeft, left_px, undistorted_[kLeftEye]);
  rig_.undistort(Eye::kRight, right_px, undistorted_[kRightEye]);
  triangulator_.triangulate_undistorted(undistorted_[kLeftEye], undistorted_[kRightEye], points_);
  out.clear();
  for (std::size_t s = 0; s < points_.size(); ++s) {
    MatchedPair p;
    p.epipolar_px =
        triangulator_.epipolar_distance_px(undistorted_[kLeftEye][s], undistorted_[kRightEye][s]);
    p.ok = p.epipolar_px <= epipolar_tolerance_px_ && triangulator_.passes_geometry(points_[s]);
    p.p_E = points_[s].p_E;
    out.push_back(p);
  }
}

std::optional<Eye> StereoMatcher::partly_hidden_eye(double left_length_px, double right_length_px,
                                                    double remembered_left_px,
                                                    double remembered_right_px) const {
  const double longer = std::max(left_length_px, right_length_px);
  const double shorter = std::min(left_length_px, right_length_px);
  if (!(longer > 0.0) || shorter >= truncation_length_ratio_ * longer) return std::nullopt;
  const bool left_short = left_length_px < right_length_px;
  const double remembered = left_short ? remembered_left_px : remembered_right_px;
  if (remembered <= 0.0 || shorter >= truncation_length_ratio_ * remembered) return std::nullopt;
  return left_short ? Eye::kLeft : Eye::kRight;
}

}  // namespace needlepick
