// X_EW from one (or two) synthetic images of a chessboard at a known pose. The images are drawn
// here with OpenCV (4x supersampled polygons through the rig's distorted projection) so that the
// calibration tests do not depend on the simulator's renderer.
#include "calibration/workspace_calibration.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <opencv2/imgproc.hpp>

using namespace needlepick;

namespace {

constexpr double kDegToRad = std::numbers::pi / 180.0;

StereoRig test_rig() {
  const cv::Mat D1 = (cv::Mat_<double>(1, 5) << -0.08, 0.03, 0.0005, -0.0003, 0.0);
  const cv::Mat D2 = (cv::Mat_<double>(1, 5) << -0.075, 0.025, -0.0004, 0.0002, 0.0);
  return StereoRig(cv::Matx33d(500, 0, 319.5, 0, 500, 239.5, 0, 0, 1), D1,
                   cv::Matx33d(502, 0, 322, 0, 501.5, 241, 0, 0, 1), D2, cv::Matx33d::eye(),
                   cv::Vec3d(-0.0055, 0, 0), cv::Size(640, 480));
}

/// The board of `board` at X_EW seen by one eye: dark squares where (a + b) is even for the
/// square a, b spanning corners (a - 1 .. a, b - 1 .. b), so the square beyond corner (-1, -1)
/// is dark, inside a one-square white border, on a grey background.
cv::Mat draw_board(const StereoRig& rig, Eye eye, const Pose& X_EW, const ChessboardSpec& board) {
  constexpr int kSuper = 4;
  constexpr int kShift = 3;
  const cv::Size size = rig.image_size();
  cv::Mat hi(size.height * kSuper, size.width * kSuper, CV_8UC1, cv::Scalar(70));
  // A quadrilateral in board squares, its edges subdivided so that distortion bends them.
  const auto polygon = [&](double x0, double y0, double x1, double y1) {
    const std::array<cv::Point2d, 4> c{{{x0, y0}, {x1, y0}, {x1, y1}, {x0, y1}}};
    std::vector<cv::Point3d> p_E;
    constexpr int kSteps = 16;
    for (int e = 0; e < 4; ++e) {
      for (int s = 0; s < kSteps; ++s) {
        const cv::Point2d q = c[e] + (c[(e + 1) % 4] - c[e]) * (static_cast<double>(s) / kSteps);
        const Vector3 p = X_EW * Vector3(q.x * board.square_m, q.y * board.square_m, 0.0);
        p_E.emplace_back(p.x(), p.y(), p.z());
      }
    }
    std::vector<cv::Point2d> px;
    rig.project(eye, p_E, px);
    std::vector<cv::Point> fixed;
    for (const cv::Point2d& p : px) {
      // Low-resolution pixel centre x maps to supersampled (x + 0.5) * S - 0.5.
      fixed.emplace_back(
          static_cast<int>(std::lround(((p.x + 0.5) * kSuper - 0.5) * (1 << kShift))),
          static_cast<int>(std::lround(((p.y + 0.5) * kSuper - 0.5) * (1 << kShift))));
    }
    return fixed;
  };
  const auto fill = [&](const std::vector<cv::Point>& poly, int grey) {
    const std::vector<std::vector<cv::Point>> polys{poly};
    cv::fillPoly(hi, polys, cv::Scalar(grey), cv::LINE_AA, kShift);
  };
  fill(polygon(-2.0, -2.0, board.cols + 1.0, board.rows + 1.0), 220);
  for (int b = 0; b <= board.rows; ++b) {
    for (int a = 0; a <= board.cols; ++a) {
      if ((a + b) % 2 == 0) fill(polygon(a - 1.0, b - 1.0, a, b), 20);
    }
  }
  cv::Mat image;
  cv::resize(hi, image, size, 0, 0, cv::INTER_AREA);
  return image;
}

/// The board 120 mm in front of the camera facing it (z_W towards the camera), tilted 25 degrees,
/// turned by `spin_rad` in its plane.
Pose board_pose(const ChessboardSpec& board, double spin_rad) {
  const Rotation R_EW =
      Eigen::AngleAxisd(25.0 * kDegToRad, Vector3(1.0, 0.3, 0.0).normalized()).matrix() *
      Eigen::AngleAxisd(std::numbers::pi, Vector3::UnitX()).matrix() *
      Eigen::AngleAxisd(spin_rad, Vector3::UnitZ()).matrix();
  const Vector3 p_W_centre(0.5 * (board.cols - 1) * board.square_m,
                           0.5 * (board.rows - 1) * board.square_m, 0.0);
  Pose X_EW = Pose::Identity();
  X_EW.linear() = R_EW;
  X_EW.translation() = Vector3(0.004, -0.003, 0.12) - R_EW * p_W_centre;
  return X_EW;
}

const ChessboardSpec kBoard{8, 5, 0.01};

}  // namespace

TEST_CASE("calibrate_workspace recovers a known board pose", "[calibration][workspace]") {
  const StereoRig rig = test_rig();
  // Turned by half a turn the board looks the same to findChessboardCorners except for the
  // colour of its outer squares, which must still put W's origin on the same corner; whatever
  // order OpenCV numbers the corners in, W must come out the same.
  const double spin =
      GENERATE(0.0, 10.0 * kDegToRad, 90.0 * kDegToRad, 180.0 * kDegToRad, -100.0 * kDegToRad);
  const Pose X_EW_true = board_pose(kBoard, spin);
  const cv::Mat left = draw_board(rig, Eye::kLeft, X_EW_true, kBoard);
  const cv::Mat right = draw_board(rig, Eye::kRight, X_EW_true, kBoard);

  const Result<WorkspaceCalibration> c = calibrate_workspace(left, right, rig, kBoard);
  REQUIRE(c);
  CAPTURE(spin, c->reprojection_rms_px, c->corner_error_mean_m);
  CHECK((c->X_EW.translation() - X_EW_true.translation()).norm() < 2e-4);
  CHECK(rotation_angle_between(c->X_EW.linear(), X_EW_true.linear()) < 0.1 * kDegToRad);
  CHECK(c->reprojection_rms_px < 0.1);
  CHECK(c->corners_left_px.size() == 40);
  REQUIRE(c->has_stereo_check);
  CHECK(c->corner_count == 40);
  CHECK(c->corner_error_mean_m < 3e-4);
  CHECK(c->corner_error_max_m < 1e-3);
  // Every board corner lands where the truth puts it.
  for (int j = 0; j < kBoard.rows; ++j) {
    for (int i = 0; i < kBoard.cols; ++i) {
      const Vector3 p_W = board_corner_W(kBoard, i, j);
      CHECK((c->X_EW * p_W - X_EW_true * p_W).norm() < 3e-4);
    }
  }
}

TEST_CASE("calibrate_workspace without a right image skips the stereo check",
          "[calibration][workspace]") {
  const StereoRig rig = test_rig();
  const Pose X_EW_true = board_pose(kBoard, 0.0);
  const Result<WorkspaceCalibration> c =
      calibrate_workspace(draw_board(rig, Eye::kLeft, X_EW_true, kBoard), cv::Mat(), rig, kBoard);
  REQUIRE(c);
  CHECK_FALSE(c->has_stereo_check);
  CHECK(c->corner_count == 0);
  CHECK((c->X_EW.translation() - X_EW_true.translation()).norm() < 2e-4);
}

TEST_CASE("calibrate_workspace says which image lacks the board", "[calibration][workspace]") {
  const StereoRig rig = test_rig();
  const cv::Mat blank(rig.image_size(), CV_8UC1, cv::Scalar(128));
  const cv::Mat board = draw_board(rig, Eye::kLeft, board_pose(kBoard, 0.0), kBoard);

  SECTION("left") {
    const Result<WorkspaceCalibration> c = calibrate_workspace(blank, cv::Mat(), rig, kBoard);
    REQUIRE_FALSE(c);
    CHECK(c.status().code() == StatusCode::kInvalidArgument);
    CHECK_THAT(c.status().message(), Catch::Contains("not found in the left image"));
  }
  SECTION("right") {
    const Result<WorkspaceCalibration> c = calibrate_workspace(board, blank, rig, kBoard);
    REQUIRE_FALSE(c);
    CHECK_THAT(c.status().message(), Catch::Contains("not found in the right image"));
  }
  SECTION("wrong pattern size") {
    const Result<WorkspaceCalibration> c =
        calibrate_workspace(board, cv::Mat(), rig, ChessboardSpec{9, 6, 0.01});
    REQUIRE_FALSE(c);
    CHECK_THAT(c.status().message(), Catch::Contains("9x6 not found"));
  }
  SECTION("a smaller pattern than the board") {
    const Result<WorkspaceCalibration> c =
        calibrate_workspace(board, cv::Mat(), rig, ChessboardSpec{5, 4, 0.01});
    REQUIRE_FALSE(c);
    CHECK(c.status().code() == StatusCode::kInvalidArgument);
  }
  SECTION("image size differs from the calibration") {
    const cv::Mat small(240, 320, CV_8UC1, cv::Scalar(128));
    const Result<WorkspaceCalibration> c = calibrate_workspace(small, cv::Mat(), rig, kBoard);
    REQUIRE_FALSE(c);
    CHECK_THAT(c.status().message(), Catch::Contains("image size"));
  }
}
