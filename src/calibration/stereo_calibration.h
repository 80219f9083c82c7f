// Stereo endoscope calibration from chessboard image pairs with OpenCV (Zhang's method through
// cv::calibrateCamera, then cv::stereoCalibrate and cv::stereoRectify), with the per-view
// diagnostics a user needs to trust the result.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "core/status.h"

namespace needlepick {

struct ChessboardSpec {
  /// Inner corners per row and per column (OpenCV's pattern size).
  int cols = 9;
  int rows = 6;
  /// Side of one square. Unit: m.
  double square_m = 0.003;
};

struct StereoImagePair {
  std::filesystem::path left;
  std::filesystem::path right;
};

struct StereoCalibrationOptions {
  /// Views whose reprojection error exceeds this many times the median are flagged. Default 2.
  double outlier_factor = 2.0;
  /// Recalibrate without the flagged views. Default false (report only).
  bool drop_outlier_views = false;
};

/// Per-pair diagnostics.
struct ViewReport {
  std::string left;
  std::string right;
  bool used = false;
  /// Why a pair was not used ("board not found in the right image", …); empty when used.
  std::string rejected_reason;
  /// RMS reprojection error of this view in each camera's own calibration. Unit: px.
  double error_left_px = 0.0;
  double error_right_px = 0.0;
  bool outlier = false;
};

/// Everything written to the stereo calibration file (OpenCV conventions: p_F = R·p_E + T, with
/// E the left and F the right camera; T in metres).
struct StereoCalibration {
  cv::Size image_size;
  cv::Mat K1, D1, K2, D2, R, T, E, F, R1, R2, P1, P2, Q;
  /// RMS reprojection errors. Unit: px.
  double rms_px = 0.0;
  double rms_left_px = 0.0;
  double rms_right_px = 0.0;
  int pairs_used = 0;
  std::vector<ViewReport> views;
  double baseline_m() const;
};

/// Detects the board in every pair (sub-pixel corners), calibrates each camera, then the pair.
/// Fails with a message listing every pair and why it was rejected when fewer than 3 pairs have
/// the board in both images.
Result<StereoCalibration> calibrate_stereo(const std::vector<StereoImagePair>& pairs,
                                           const ChessboardSpec& board,
                                           const StereoCalibrationOptions& options = {});

/// Writes OpenCV FileStorage YAML: K1 D1 K2 D2 R T E F R1 R2 P1 P2 Q image_size, plus metadata
/// (rms_px, rms_left_px, rms_right_px, pairs_used, baseline_m, board). Throws on I/O failure.
void save_stereo_calibration(const std::filesystem::path& path, const StereoCalibration& c,
                             const ChessboardSpec& board);

/// Writes ROS camera_info YAML files for each eye (as dVRK video pipelines use them).
void save_ros_camera_info(const std::filesystem::path& dir, const StereoCalibration& c);

/// Finds the board's inner corners in an 8-bit grey image and refines them to sub-pixel accuracy
/// (OpenCV's order, index j * cols + i). The refinement window follows the corner spacing so that
/// it never reaches the neighbouring corners on small or distant boards. False when not found.
bool find_chessboard_corners(const cv::Mat& grey, const ChessboardSpec& board,
                             std::vector<cv::Point2f>& corners);

/// Sorted paths matching a shell glob; empty when nothing matches.
std::vector<std::filesystem::path> glob_paths(const std::string& pattern);

}  // namespace needlepick
