// Synthetic stereo images for the vision tests: a needle with green marker bands drawn at the
// projections of known 3D geometry over a textured, noisy, pinkish tissue background, with
// optional tissue-coloured, grey and specular distractors and a grey instrument occluding
// chosen markers. Independent of firmware_sim's renderer on purpose: the tests must not depend
// on the code whose output they will later check.
#pragma once

#include <array>
#include <cstdint>
#include <opencv2/core.hpp>

#include "core/frames.h"
#include "vision/needle_model.h"
#include "vision/stereo_rig.h"
#include "vision/stereo_source.h"

namespace needlepick::test {

/// The shipped nominal endoscope calibration (config/cameras/sim_endoscope.yaml).
StereoRig load_test_rig();

struct SceneOptions {
  std::uint32_t seed = 1;
  /// Per-pixel Gaussian noise. Unit: grey levels (0–255).
  double noise_std = 3.0;
  /// Gaussian blur sigma applied last (0 = none). Unit: px.
  double blur_sigma_px = 0.7;
  /// Brightness scale of the whole scene (the paper ran the light at 30/100).
  double brightness = 1.0;
  /// Markers hidden under a grey instrument shaft, by MarkerId.
  std::array<bool, kMarkerCount> occluded{false, false, false};
  /// Pink, red, grey and white blobs scattered over the background.
  bool distractors = false;
  /// Tissue texture and vessels on the background (off: a uniform pink).
  bool texture = true;
  /// Whether to draw the needle at all.
  bool needle = true;
};

/// Renders the pair for needle pose X_EN.
void render_scene(const StereoRig& rig, const NeedleModel& model, const Pose& X_EN,
                  const SceneOptions& options, cv::Mat& left, cv::Mat& right);

/// A pose with the needle plane facing the left camera at `centre_E`, then tilted out of plane
/// about E's x and y axes and spun in plane about its own normal. Angles in rad.
Pose needle_pose(const Vector3& centre_E, double tilt_x_rad, double tilt_y_rad, double spin_rad);

StereoFrame make_frame(const cv::Mat& left, const cv::Mat& right, std::uint64_t seq,
                       Timestamp stamp);

}  // namespace needlepick::test
