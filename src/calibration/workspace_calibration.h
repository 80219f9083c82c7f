// Pose of the workspace board W in the left camera E (the paper's extrinsic calibration:
// a 10 mm chessboard defines W), from one left image with cv::solvePnP, with the accuracy
// figures the paper reports: reprojection error in the left image and, given the right image too,
// the distance between stereo-triangulated corners and the corners mapped through X_EW (the
// paper's 0.88 mm over 20 points).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "calibration/stereo_calibration.h"
#include "core/frames.h"
#include "core/status.h"
#include "vision/stereo_rig.h"

namespace needlepick {

/// Board frame W of the workspace board: origin at the first inner corner, x_W along the `cols`
/// direction, y_W along `rows`, z_W = x_W x y_W pointing out of the board's visible face (towards
/// the camera, into the free workspace); corner (i, j) at (i, j, 0) * square. The first corner
/// is the one next to the dark outer square (see calibrate_workspace).
struct WorkspaceCalibration {
  /// Pose of W in the left camera E.
  Pose X_EW = Pose::Identity();
  /// Detected inner corners in the left image (distorted pixels), index j * cols + i. Unit: px.
  std::vector<cv::Point2d> corners_left_px;
  /// RMS distance between the detected corners and the board corners projected through X_EW
  /// with the left camera's model. Unit: px.
  double reprojection_rms_px = 0.0;
  /// Stereo check (only when a right image was given): |triangulated p_E - X_EW p_W| over the
  /// corners. Units: m.
  bool has_stereo_check = false;
  int corner_count = 0;
  double corner_error_mean_m = 0.0;
  double corner_error_max_m = 0.0;
};

/// Board corner (i, j) in W. Unit: m.
Vector3 board_corner_W(const ChessboardSpec& board, int i, int j);

/// Estimates X_EW from `left` (8-bit grey or BGR) with the left camera of `rig`. When `right`
/// is not empty the board is also detected there and the corners are triangulated for the
/// stereo check. Whatever order OpenCV finds the corners in, they are renumbered so that z_W
/// faces the camera and, when the board allows it (cols + rows odd), the square beyond corner
/// (-1, -1) is dark; with cols + rows even the origin may be either end of the board. Fails with
/// kInvalidArgument when the board is not found ("... not found in the left image") or the
/// image size differs from the rig's.
Result<WorkspaceCalibration> calibrate_workspace(const cv::Mat& left, const cv::Mat& right,
                                                 const StereoRig& rig, const ChessboardSpec& board);

}  // namespace needlepick
