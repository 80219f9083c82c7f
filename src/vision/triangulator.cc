#include "vision/triangulator.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <stdexcept>

namespace needlepick {
namespace {

cv::Point2d project(const cv::Matx34d& P, const Vector3& p) {
  const cv::Vec3d h = P * cv::Vec4d(p.x(), p.y(), p.z(), 1.0);
  return {h[0] / h[2], h[1] / h[2]};
}

double distance_to_line(const cv::Vec3d& line, const cv::Point2d& p) {
  const double n = std::hypot(line[0], line[1]);
  if (n <= 0.0) return 0.0;
  return std::abs(line[0] * p.x + line[1] * p.y + line[2]) / n;
}

}  // namespace

Triangulator::Triangulator(const StereoRig& rig, const TriangulatorConfig& config)
    : rig_(rig), config_(config) {
  if (!(config.max_reprojection_error_px > 0.0)) {
    throw std::invalid_argument("triangulator: max_reprojection_error_px must be positive");
  }
  if (!(config.min_depth_m >= 0.0 && config.min_depth_m < config.max_depth_m)) {
    throw std::invalid_argument("triangulator: need 0 <= min_depth_m < max_depth_m");
  }
  if (!(config.max_jump_m > 0.0) || !(config.jump_memory_s >= 0.0) ||
      config.jump_reset_frames < 1) {
    throw std::invalid_argument(
        "triangulator: max_jump_m > 0, jump_memory_s >= 0, jump_reset_frames >= 1");
  }
}

void Triangulator::triangulate_undistorted(const std::vector<cv::Point2d>& left,
                                           const std::vector<cv::Point2d>& right,
                                           std::vector<TriangulatedPoint>& out) const {
  CV_Assert(left.size() == right.size());
  out.assign(left.size(), TriangulatedPoint{});
  if (left.empty()) return;
  // Hartley–Sturm: move both points the least (in pixels) so that they satisfy the epipolar
  // constraint exactly; the linear triangulation of corrected points is then the optimal one.
  std::vector<cv::Point2d> corrected_left, corrected_right;
  cv::correctMatches(rig_.fundamental(), left, right, corrected_left, corrected_right);
  cv::Mat X;
  cv::triangulatePoints(rig_.projection(Eye::kLeft), rig_.projection(Eye::kRight), corrected_left,
                        corrected_right, X);
  for (std::size_t i = 0; i < left.size(); ++i) {
    const int c = static_cast<int>(i);
    const double w = X.at<double>(3, c);
    TriangulatedPoint& p = out[i];
    if (!(std::abs(w) > 1e-15)) continue;
    p.p_E = Vector3(X.at<double>(0, c) / w, X.at<double>(1, c) / w, X.at<double>(2, c) / w);
    if (!p.p_E.allFinite()) {
      p = TriangulatedPoint{};
      continue;
    }
    const cv::Point2d l = project(rig_.projection(Eye::kLeft), p.p_E);
    const cv::Point2d r = project(rig_.projection(Eye::kRight), p.p_E);
    p.reprojection_error_px = std::max(cv::norm(l - left[i]), cv::norm(r - right[i]));
    p.depth_left_m = rig_.depth_m(Eye::kLeft, p.p_E);
    p.depth_right_m = rig_.depth_m(Eye::kRight, p.p_E);
    p.finite = std::isfinite(p.reprojection_error_px);
    if (!p.finite) p = TriangulatedPoint{};
  }
}

TriangulatedPoint Triangulator::triangulate(const cv::Point2d& left_px,
                                            const cv::Point2d& right_px) const {
  std::vector<cv::Point2d> l, r;
  rig_.undistort(Eye::kLeft, {left_px}, l);
  rig_.undistort(Eye::kRight, {right_px}, r);
  std::vector<TriangulatedPoint> out;
  triangulate_undistorted(l, r, out);
  return out.front();
}

bool Triangulator::passes_geometry(const TriangulatedPoint& p) const {
  return p.finite && p.reprojection_error_px <= config_.max_reprojection_error_px &&
         p.depth_left_m >= config_.min_depth_m && p.depth_left_m <= config_.max_depth_m &&
         p.depth_right_m >= config_.min_depth_m && p.depth_right_m <= config_.max_depth_m;
}

double Triangulator::epipolar_distance_px(const cv::Point2d& left_undistorted,
                                          const cv::Point2d& right_undistorted) const {
  const cv::Matx33d& F = rig_.fundamental();
  const cv::Vec3d xl(left_undistorted.x, left_undistorted.y, 1.0);
  const cv::Vec3d xr(right_undistorted.x, right_undistorted.y, 1.0);
  const cv::Vec3d line_in_right = F * xl;
  const cv::Vec3d line_in_left = F.t() * xr;
  return 0.5 * (distance_to_line(line_in_right, right_undistorted) +
                distance_to_line(line_in_left, left_undistorted));
}

Markers3d Triangulator::triangulate_markers(const StereoObservation& observation, Timestamp stamp) {
  Markers3d out;
  px_left_.clear();
  px_right_.clear();
  std::array<int, kMarkerCount> slot{-1, -1, -1};
  for (MarkerId id : kAllMarkers) {
    const StereoMarkerObservation& o = observation.markers[index_of(id)];
    if (!o.stereo) continue;
    slot[index_of(id)] = static_cast<int>(px_left_.size());
    px_left_.push_back(o.left.p_px);
    px_right_.push_back(o.right.p_px);
  }
  rig_.undistort(Eye::kLeft, px_left_, und_left_);
  rig_.undistort(Eye::kRight, px_right_, und_right_);
  triangulate_undistorted(und_left_, und_right_, points_);

  for (MarkerId id : kAllMarkers) {
    const std::size_t i = index_of(id);
    Marker3d& m = out[i];
    Memory& mem = memory_[i];
    if (slot[i] < 0) continue;  // kNotObserved
    const TriangulatedPoint& p = points_[static_cast<std::size_t>(slot[i])];
    m.reprojection_error_px = p.finite ? p.reprojection_error_px : 0.0;
    if (!p.finite || p.reprojection_error_px > config_.max_reprojection_error_px) {
      m.rejection = MarkerRejection::kReprojection;
      continue;
    }
    if (!passes_geometry(p)) {
      m.rejection = MarkerRejection::kDepth;
      continue;
    }
    const bool recent =
        mem.valid && stamp >= mem.stamp && to_seconds(stamp - mem.stamp) <= config_.jump_memory_s;
    if (recent && (p.p_E - mem.p_E).norm() > config_.max_jump_m &&
        mem.rejected_in_row + 1 < config_.jump_reset_frames) {
      ++mem.rejected_in_row;
      m.rejection = MarkerRejection::kJump;
      continue;
    }
    mem.valid = true;
    mem.p_E = p.p_E;
    mem.stamp = stamp;
    mem.rejected_in_row = 0;
    m.valid = true;
    m.p_E = p.p_E;
    m.rejection = MarkerRejection::kNone;
    const double reprojection_quality =
        std::exp(-0.5 * std::pow(p.reprojection_error_px / config_.max_reprojection_error_px, 2));
    m.confidence = observation.markers[i].confidence * reprojection_quality;
  }
  return out;
}

void Triangulator::reset() { memory_ = {}; }

}  // namespace needlepick
