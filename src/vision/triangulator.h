// Two-view triangulation of marker centroids: undistortion, Hartley–Sturm optimal correction
// (cv::correctMatches, the paper's [hartley1997triangulation]) and linear triangulation
// (cv::triangulatePoints), then gating on reprojection error, depth and jump size.
#pragma once

#include <array>
#include <vector>

#include "core/frames.h"
#include "core/time.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"

namespace needlepick {

struct TriangulatorConfig {
  /// Largest distance between a measured (undistorted) centroid and the reprojection of its
  /// triangulated point, in either eye. Unit: px. Default 1.5.
  double max_reprojection_error_px = 1.5;
  /// Accepted depth range in both eyes. Unit: m. Defaults 0.02 and 0.30.
  double min_depth_m = 0.02;
  double max_depth_m = 0.30;
  /// A marker may move at most this far from its previous accepted estimate, if that estimate is
  /// younger than `jump_memory_s`. Unit: m. Default 0.015.
  double max_jump_m = 0.015;
  /// Unit: s. Default 0.2.
  double jump_memory_s = 0.2;
  /// A jump seen on this many consecutive frames is accepted on the last of them: the needle did
  /// move (e.g. the assistant jerked it) and the old estimate is the outlier. Default 3.
  int jump_reset_frames = 3;
};

/// Why a marker has no 3D position this frame.
/// Why a marker has no valid 3D position. kInconsistent: triangulated, but farther than
/// NeedleEstimatorConfig::inconsistent_marker_m from where this frame's needle fit puts it
/// (a band partly hidden in a way the length check missed, a wrong pairing).
enum class MarkerRejection { kNone, kNotObserved, kReprojection, kDepth, kJump, kInconsistent };

/// A triangulated point before temporal gating.
struct TriangulatedPoint {
  /// Unit: m, frame E.
  Vector3 p_E = Vector3::Zero();
  /// Largest of the two eyes' reprojection distances. Unit: px.
  double reprojection_error_px = 0.0;
  /// Depth along each eye's optical axis. Unit: m.
  double depth_left_m = 0.0;
  double depth_right_m = 0.0;
  bool finite = false;
};

/// One marker in 3D.
struct Marker3d {
  bool valid = false;
  /// Unit: m, frame E. Zero when not valid.
  Vector3 p_E = Vector3::Zero();
  /// Unit: px.
  double reprojection_error_px = 0.0;
  /// Combined 2D and 3D confidence in [0, 1].
  double confidence = 0.0;
  MarkerRejection rejection = MarkerRejection::kNotObserved;
};
using Markers3d = std::array<Marker3d, kMarkerCount>;

class Triangulator {
 public:
  /// Keeps a reference to `rig`, which must outlive the triangulator.
  Triangulator(const StereoRig& rig, const TriangulatorConfig& config = {});

  const TriangulatorConfig& config() const { return config_; }
  const StereoRig& rig() const { return rig_; }

  /// Stateless: triangulates corresponding *undistorted* pixel points (see
  /// StereoRig::undistort). `out` is resized to match.
  void triangulate_undistorted(const std::vector<cv::Point2d>& left,
                               const std::vector<cv::Point2d>& right,
                               std::vector<TriangulatedPoint>& out) const;
  /// Stateless, from distorted image pixels.
  TriangulatedPoint triangulate(const cv::Point2d& left_px, const cv::Point2d& right_px) const;
  /// True when the point passes the reprojection and depth gates.
  bool passes_geometry(const TriangulatedPoint& p) const;
  /// Symmetric epipolar distance of two undistorted points: the mean of each point's distance to
  /// the other's epipolar line. Unit: px.
  double epipolar_distance_px(const cv::Point2d& left_undistorted,
                              const cv::Point2d& right_undistorted) const;

  /// Triangulates the stereo observations of one frame with all gates, including the jump gate
  /// against this triangulator's previous estimates.
  Markers3d triangulate_markers(const StereoObservation& observation, Timestamp stamp);
  /// Forgets previous estimates.
  void reset();

 private:
  struct Memory {
    bool valid = false;
    Vector3 p_E = Vector3::Zero();
    Timestamp stamp{0};
    int rejected_in_row = 0;
  };

  const StereoRig& rig_;
  TriangulatorConfig config_;
  std::array<Memory, kMarkerCount> memory_;
  // Reused per frame.
  std::vector<cv::Point2d> px_left_, px_right_, und_left_, und_right_;
  std::vector<TriangulatedPoint> points_;
};

}  // namespace needlepick
