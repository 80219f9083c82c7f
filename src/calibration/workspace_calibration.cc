#include "calibration/workspace_calibration.h"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>
#include <string>

namespace needlepick {
namespace {

/// A detection that no board pose reprojects this well is not the board asked for (a
/// partial match of a larger board, say); good detections are at a tenth of a pixel or so.
constexpr double kMaxReprojectionRms_px = 2.0;

cv::Mat to_grey(const cv::Mat& image) {
  if (image.channels() == 1) return image;
  cv::Mat grey;
  cv::cvtColor(image, grey, image.channels() == 4 ? cv::COLOR_BGRA2GRAY : cv::COLOR_BGR2GRAY);
  return grey;
}

/// Mean grey level of a small patch around board point (x, y) (in squares), mapped through H.
double grey_at(const cv::Mat& grey, const cv::Matx33d& H, double x, double y) {
  const cv::Vec3d h = H * cv::Vec3d(x, y, 1.0);
  const cv::Point2d c(h[0] / h[2], h[1] / h[2]);
  // A fifth of a square around the point, measured in pixels through the homography.
  const cv::Vec3d h2 = H * cv::Vec3d(x + 0.2, y, 1.0);
  const double radius = std::max(1.0, std::hypot(h2[0] / h2[2] - c.x, h2[1] / h2[2] - c.y));
  const cv::Rect box(static_cast<int>(c.x - radius), static_cast<int>(c.y - radius),
                     static_cast<int>(2 * radius) + 1, static_cast<int>(2 * radius) + 1);
  const cv::Rect clipped = box & cv::Rect(0, 0, grey.cols, grey.rows);
  if (clipped.area() == 0) return -1.0;
  return cv::mean(grey(clipped))[0];
}

Result<std::vector<cv::Point2f>> detect(const cv::Mat& image, const ChessboardSpec& board,
                                        const char* eye) {
  const cv::Mat grey = to_grey(image);
  std::vector<cv::Point2f> corners;
  if (!find_chessboard_corners(grey, board, corners)) {
    return Status(StatusCode::kInvalidArgument, "chessboard " + std::to_string(board.cols) + "x" +
                                                    std::to_string(board.rows) +
                                                    " not found in the " + eye + " image");
  }
  // OpenCV numbers the corners from any of the board's ends, and W must not depend on that.
  // First the handedness: z_W = x_W x y_W points out of the visible face, towards the camera
  // (into the free workspace, as the simulator's boards), so +x then +y turn counter-clockwise
  // as seen on the screen (a negative cross product, image y pointing down); otherwise the rows
  // are numbered backwards.
  const cv::Point2f along_x = corners[static_cast<std::size_t>(board.cols - 1)] - corners[0];
  const cv::Point2f along_y =
      corners[static_cast<std::size_t>((board.rows - 1) * board.cols)] - corners[0];
  if (along_x.x * along_y.y - along_x.y * along_y.x > 0.0f) {
    std::vector<cv::Point2f> flipped;
    flipped.reserve(corners.size());
    for (int j = board.rows - 1; j >= 0; --j) {
      for (int i = 0; i < board.cols; ++i) {
        flipped.push_back(corners[static_cast<std::size_t>(j * board.cols + i)]);
      }
    }
    corners = std::move(flipped);
  }
  // Then the origin: with cols + rows odd a half turn swaps the colours of the outer squares, so
  // the dark square beyond corner (-1, -1) fixes it. (With cols + rows even the board looks the
  // same both ways and OpenCV's choice stands.)
  if ((board.cols + board.rows) % 2 == 1) {
    std::vector<cv::Point2f> board_xy;
    for (int j = 0; j < board.rows; ++j) {
      for (int i = 0; i < board.cols; ++i) {
        board_xy.emplace_back(static_cast<float>(i), static_cast<float>(j));
      }
    }
    const cv::Matx33d H(cv::findHomography(board_xy, corners));
    const double first = grey_at(grey, H, -0.5, -0.5);
    const double last = grey_at(grey, H, board.cols - 0.5, board.rows - 0.5);
    if (first >= 0.0 && last >= 0.0 && first > last) std::reverse(corners.begin(), corners.end());
  }
  return corners;
}

}  // namespace

Vector3 board_corner_W(const ChessboardSpec& board, int i, int j) {
  return Vector3(i * board.square_m, j * board.square_m, 0.0);
}

Result<WorkspaceCalibration> calibrate_workspace(const cv::Mat& left, const cv::Mat& right,
                                                 const StereoRig& rig,
                                                 const ChessboardSpec& board) {
  if (left.empty()) return Status(StatusCode::kInvalidArgument, "the left image is empty");
  if (left.size() != rig.image_size() || (!right.empty() && right.size() != rig.image_size())) {
    return Status(StatusCode::kInvalidArgument,
                  "image size differs from the stereo calibration's " +
                      std::to_string(rig.image_size().width) + "x" +
                      std::to_string(rig.image_size().height));
  }
  const auto left_corners = detect(left, board, "left");
  if (!left_corners) return left_corners.status();

  std::vector<cv::Point3d> object_points;
  for (int j = 0; j < board.rows; ++j) {
    for (int i = 0; i < board.cols; ++i) {
      const Vector3 p = board_corner_W(board, i, j);
      object_points.emplace_back(p.x(), p.y(), p.z());
    }
  }
  WorkspaceCalibration out;
  for (const cv::Point2f& c : *left_corners) out.corners_left_px.emplace_back(c.x, c.y);

  // solvePnP undistorts with D1 itself; the planar IPPE start refined by Levenberg-Marquardt
  // avoids the iterative solver's occasional mirrored local minimum on a plane.
  const cv::Mat K1(rig.K1());
  cv::Mat rvec, tvec;
  if (!cv::solvePnP(object_points, out.corners_left_px, K1, rig.D1(), rvec, tvec, false,
                    cv::SOLVEPNP_IPPE)) {
    return Status(StatusCode::kInvalidArgument, "solvePnP failed on the left image");
  }
  cv::solvePnPRefineLM(object_points, out.corners_left_px, K1, rig.D1(), rvec, tvec);
  cv::Matx33d R;
  cv::Rodrigues(rvec, R);
  Eigen::Matrix3d R_EW;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) R_EW(r, c) = R(r, c);
  }
  out.X_EW.linear() = R_EW;
  out.X_EW.translation() = Vector3(tvec.at<double>(0), tvec.at<double>(1), tvec.at<double>(2));

  std::vector<cv::Point2d> projected;
  cv::projectPoints(object_points, rvec, tvec, K1, rig.D1(), projected);
  double sum_sq = 0.0;
  for (std::size_t k = 0; k < projected.size(); ++k) {
    const cv::Point2d d = projected[k] - out.corners_left_px[k];
    sum_sq += d.dot(d);
  }
  out.reprojection_rms_px = std::sqrt(sum_sq / static_cast<double>(projected.size()));
  if (out.reprojection_rms_px > kMaxReprojectionRms_px) {
    return Status(StatusCode::kInvalidArgument,
                  "the board pose does not fit the detected corners (reprojection RMS " +
                      std::to_string(out.reprojection_rms_px) +
                      " px): wrong --board size, or a different board in the image");
  }

  if (right.empty()) return out;
  const auto right_corners = detect(right, board, "right");
  if (!right_corners) return right_corners.status();
  std::vector<cv::Point2d> right_px(right_corners->begin(), right_corners->end());
  std::vector<cv::Point2d> left_u, right_u;
  rig.undistort(Eye::kLeft, out.corners_left_px, left_u);
  rig.undistort(Eye::kRight, right_px, right_u);
  cv::Mat homogeneous;
  cv::triangulatePoints(cv::Mat(rig.projection(Eye::kLeft)), cv::Mat(rig.projection(Eye::kRight)),
                        left_u, right_u, homogeneous);
  homogeneous.convertTo(homogeneous, CV_64F);
  double sum = 0.0;
  for (int k = 0; k < homogeneous.cols; ++k) {
    const double w = homogeneous.at<double>(3, k);
    const Vector3 p_E_triangulated(homogeneous.at<double>(0, k) / w,
                                   homogeneous.at<double>(1, k) / w,
                                   homogeneous.at<double>(2, k) / w);
    const cv::Point3d& o = object_points[static_cast<std::size_t>(k)];
    const double e = (p_E_triangulated - out.X_EW * Vector3(o.x, o.y, o.z)).norm();
    sum += e;
    out.corner_error_max_m = std::max(out.corner_error_max_m, e);
  }
  out.has_stereo_check = true;
  out.corner_count = homogeneous.cols;
  out.corner_error_mean_m = sum / homogeneous.cols;
  return out;
}

}  // namespace needlepick
