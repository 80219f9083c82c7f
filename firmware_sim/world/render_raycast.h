// Ray casting of the renderer's static images: the workspace boards (rendered once per eye and
// cached) and the calibration chessboards (one per view). Every pixel is supersampled through
// the eye's exact distorted camera model, so square edges are anti-aliased and curved by the
// lens exactly as the projection of their 3D corners predicts — what sub-pixel corner detection
// needs to be checked against ground truth.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "core/frames.h"
#include "vision/stereo_rig.h"

namespace needlepick::sim_world {

/// Normalised viewing rays (x/z, y/z) of one eye over its distorted image, sampled on a grid
/// and interpolated bilinearly (the undistortion is smooth, so the interpolation error is far
/// below 0.01 px).
class EyeRays {
 public:
  EyeRays(const StereoRig& rig, Eye eye);

  /// Ray through the distorted image point (u, v), pixel centres at integers. Unit: px in,
  /// normalised image coordinates out.
  cv::Vec2d at(double u, double v) const;
  cv::Size image_size() const { return size_; }

 private:
  static constexpr int kStep_px = 4;
  cv::Size size_;
  int nodes_x_ = 0;
  int nodes_y_ = 0;
  std::vector<cv::Vec2d> grid_;
};

/// A flat board in the camera frame C: a checkered rectangle, an optional plain border around
/// it, everything else is transparent.
struct RayBoard {
  /// Board frame P in C: the checkered area spans [u_min, u_max] x [v_min, v_max] along x_P and
  /// y_P; the square with lower corner (u_min + a*s, v_min + b*s) is dark when (a + b) is even.
  Pose X_CP = Pose::Identity();
  double u_min_m = 0.0;
  double u_max_m = 0.0;
  double v_min_m = 0.0;
  double v_max_m = 0.0;
  double square_m = 0.01;
  /// Width of the plain border around the checkered area. Unit: m.
  double border_m = 0.0;
  /// Grey reflectances of the dark squares, light squares and the border, in [0, 1].
  double dark_albedo = 0.06;
  double light_albedo = 0.85;
  double border_albedo = 0.85;
};

/// Light and exposure of a ray-cast image: radiance = 255 * gain * albedo * cos(incidence) *
/// min((reference / distance)^2, max_falloff), distance measured from the light.
struct RayLight {
  /// Light position in C. Unit: m.
  Vector3 p_C_light = Vector3::Zero();
  double reference_distance_m = 0.08;
  double max_falloff = 2.5;
  /// Global gain (light level times exposure).
  double gain = 1.0;
};

/// Renders the boards seen from camera C into `out` (8-bit BGR, resized to the rays' image
/// size), with `supersampling`^2 rays per pixel; rays that hit no board read `background_bgr`
/// (grey levels).
void raycast_boards(const EyeRays& rays, const std::vector<RayBoard>& boards, const RayLight& light,
                    const cv::Vec3d& background_bgr, int supersampling, cv::Mat& out);

}  // namespace needlepick::sim_world
