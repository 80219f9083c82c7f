// Calibrated stereo endoscope: a pinhole camera with OpenCV distortion per eye and the pose of
// the left eye E in the right eye F, as `cv::stereoCalibrate` reports it (p_F = R·p_E + T, so
// R and T are X_FE). Loaded from the OpenCV FileStorage YAML that `needlepick calibrate stereo`
// writes (fields K1 D1 K2 D2 R T image_size, optionally R1 R2 P1 P2 Q).
#pragma once

#include <cstddef>
#include <filesystem>
#include <opencv2/core.hpp>
#include <optional>
#include <vector>

#include "core/frames.h"

namespace needlepick {

/// Rectification of the rig (cv::stereoRectify): R1/R2 rotate E/F into the rectified frames,
/// P1/P2 project rectified points to rectified pixels, Q reprojects disparity to depth.
struct StereoRectification {
  cv::Matx33d R1 = cv::Matx33d::eye();
  cv::Matx33d R2 = cv::Matx33d::eye();
  cv::Matx34d P1;
  cv::Matx34d P2;
  cv::Matx44d Q;
};

/// Which eye of the rig.
enum class Eye { kLeft = 0, kRight = 1 };
/// Indices of the eyes in per-eye arrays ([eye]).
inline constexpr std::size_t kLeftEye = 0;
inline constexpr std::size_t kRightEye = 1;

class StereoRig {
 public:
  /// K: 3x3 camera matrices (pixels). D: distortion coefficients (1xN or Nx1, N in
  /// {4, 5, 8, 12, 14}, OpenCV order). R_FE, t_FE: pose of E in F (metres). Rectification is
  /// computed with cv::stereoRectify (zero disparity at infinity, alpha 0) unless given.
  /// Throws std::invalid_argument naming the field on any invalid input.
  StereoRig(const cv::Matx33d& K1, const cv::Mat& D1, const cv::Matx33d& K2, const cv::Mat& D2,
            const cv::Matx33d& R_FE, const cv::Vec3d& t_FE, cv::Size image_size,
            std::optional<StereoRectification> rectification = std::nullopt);

  /// Loads and validates a FileStorage YAML (or XML/JSON) file. Any problem — missing node,
  /// wrong matrix size, non-finite value, R not a rotation, non-positive focal length, zero
  /// baseline, or `image_size` different from `expected_size` when given — throws a
  /// ConfigError naming the file and the field.
  static StereoRig load(const std::filesystem::path& path,
                        std::optional<cv::Size> expected_size = std::nullopt);
  /// Writes K1 D1 K2 D2 R T image_size R1 R2 P1 P2 Q (+ baseline_m, informative).
  void save(const std::filesystem::path& path) const;

  const cv::Matx33d& K(Eye eye) const { return eye == Eye::kLeft ? K1_ : K2_; }
  const cv::Mat& D(Eye eye) const { return eye == Eye::kLeft ? D1_ : D2_; }
  const cv::Matx33d& K1() const { return K1_; }
  const cv::Matx33d& K2() const { return K2_; }
  const cv::Mat& D1() const { return D1_; }
  const cv::Mat& D2() const { return D2_; }
  /// OpenCV's R and T: p_F = R_FE·p_E + t_FE. Unit of t: m.
  const cv::Matx33d& R_FE() const { return R_FE_; }
  const cv::Vec3d& t_FE() const { return t_FE_; }
  /// The same as an Eigen pose.
  Pose X_FE() const;
  /// Distance between the optical centres. Unit: m.
  double baseline_m() const { return cv::norm(t_FE_); }
  cv::Size image_size() const { return image_size_; }
  const StereoRectification& rectification() const { return rectification_; }
  /// Fundamental matrix between *undistorted* pixel coordinates: x_F^T·F·x_E = 0.
  const cv::Matx33d& fundamental() const { return F_; }
  /// Projection matrices K1[I|0] and K2[R|t] for undistorted pixel coordinates.
  const cv::Matx34d& projection(Eye eye) const { return eye == Eye::kLeft ? P_left_ : P_right_; }

  /// Undistort-and-rectify maps for cv::remap, computed on demand (they are large).
  void rectification_maps(Eye eye, cv::Mat& map_x, cv::Mat& map_y, int map_type = CV_32FC1) const;

  /// Projects points given in E (metres) into an eye's distorted image (pixels), with
  /// cv::projectPoints. Points behind the eye still produce numbers; check depth if it matters.
  void project(Eye eye, const std::vector<cv::Point3d>& p_E, std::vector<cv::Point2d>& px) const;
  cv::Point2d project(Eye eye, const Vector3& p_E) const;
  /// Depth of a point of E along an eye's optical axis. Unit: m.
  double depth_m(Eye eye, const Vector3& p_E) const;
  /// Removes lens distortion: distorted pixels → undistorted pixels of the same camera matrix.
  /// Iterates to 1e-10 px so that round trips are exact to well below a micrometre.
  void undistort(Eye eye, const std::vector<cv::Point2d>& px, std::vector<cv::Point2d>& out) const;
  /// Distorted pixels → rectified pixels (rows of corresponding points agree).
  void rectify(Eye eye, const std::vector<cv::Point2d>& px, std::vector<cv::Point2d>& out) const;

 private:
  cv::Matx33d K1_, K2_;
  cv::Mat D1_, D2_;
  cv::Matx33d R_FE_;
  cv::Vec3d t_FE_;
  cv::Size image_size_;
  StereoRectification rectification_;
  cv::Matx33d F_;
  cv::Matx34d P_left_, P_right_;
  cv::Vec3d rvec_FE_;
};

}  // namespace needlepick
