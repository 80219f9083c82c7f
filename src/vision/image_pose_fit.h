// Needle pose from the marker bands as the two eyes see them, given a prior.
//
// When the instrument hides one or two markers, the triangulated points no longer fix the pose:
// with two, the rotation about their chord is free; with one, every rotation is. The images say
// more than the triangulated points do:
//  - a marker seen by only one eye still fixes a ray (two constraints);
//  - a band's direction in the image is the projected tangent of the needle there (one
//    constraint per eye, two for a band seen by both: the 3D tangent);
//  - the bare wire between the bands, where it is not hidden, is a bright bar whose position
//    across the arc is one constraint per point (this is what fixes the rotation about a lone
//    visible band);
//  - a band partly hidden in one eye has a centroid displaced *along* the band only; across the
//    band the centroid is still exact. The along-band weight is lowered by how much shorter the
//    band looks than the model says it should at the prior pose.
// This step minimises those image residuals plus the prior's Mahalanobis term (Gauss–Newton over
// a right perturbation of the pose, X·exp([δp; δθ]) in N, the estimator's convention), so what
// the images do not observe stays at the prior. Observations whose across-band residual stays
// beyond `outlier_sigma` after a first fit (a wrong identity, the instrument's reflection) are
// dropped and the fit repeated once.
//
// Hand-written: OpenCV's solvePnP has no prior, no line/direction residuals and no anisotropic
// weights, and a six-parameter Gauss–Newton with a handful of residuals is a few lines of Eigen.
#pragma once

#include <Eigen/Core>
#include <array>

#include "core/frames.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"

namespace needlepick {

struct ImagePoseFitConfig {
  /// Standard deviation of a whole band's centroid, across and along the band. The default is
  /// what the triangulated markers show on the simulated endoscope (0.1–0.2 mm of depth error at
  /// 80 mm is 0.05–0.1 px of disparity). Unit: px. Default 0.15.
  double centroid_std_px = 0.15;
  /// Floor of the standard deviation of a band's image direction. Unit: rad. Default 0.04.
  double axis_std_floor_rad = 0.04;
  /// Bands shorter than this in an image give no direction. Unit: px. Default 5.
  double min_axis_length_px = 5.0;
  /// An observation whose across-band residual exceeds this many standard deviations after the
  /// first fit is dropped. Default 5.
  double outlier_sigma = 5.0;
  /// Gauss–Newton iterations per fit. Default 5.
  int iterations = 5;
  /// The bare wire between the bands, when the images are given: this many points along the
  /// arc (those within `wire_band_clearance` arc fractions of a band are skipped) are looked for
  /// across the projected arc, within ±wire_search_px of where the prior puts them, as a bright
  /// colourless bar whose min(B, G, R) is at least `wire_min_contrast` levels above the image's
  /// on both sides. Each found
  /// point constrains the pose across the arc (std `wire_std_px`). 0 samples disables.
  /// Defaults 24, 0.03, 8 px, 30, 0.5 px.
  int wire_samples = 24;
  double wire_band_clearance = 0.03;
  double wire_search_px = 8.0;
  double wire_min_contrast = 30.0;
  double wire_std_px = 0.5;
};

/// Throws std::invalid_argument naming the field.
void validate(const ImagePoseFitConfig& config);

struct ImagePoseFitResult {
  bool ok = false;
  Pose X_EN = Pose::Identity();
  /// Posterior covariance of [δp (m); δθ (rad)] under a right perturbation in N.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  /// Eye observations (marker × eye) used after outlier rejection.
  std::size_t observations = 0;
  /// [marker][eye]: used in the fit.
  std::array<std::array<bool, 2>, kMarkerCount> used{};
  /// RMS of the across-band residuals of the used observations. Unit: px.
  double rms_across_px = 0.0;
  /// Wire points found in the images and used after outlier rejection.
  std::size_t wire_points = 0;
};

class ImagePoseFit {
 public:
  /// Keeps references to `rig` and `model`. Throws std::invalid_argument on a bad config.
  ImagePoseFit(const StereoRig& rig, const NeedleModel& model,
               const ImagePoseFitConfig& config = {});

  /// Fits the pose to every eye observation in `observation` (found in that eye), starting
  /// from and regularised by `X_prior` with covariance `prior_covariance` (same convention as
  /// the result's; must be positive definite). `ok` is false when nothing was observed, the
  /// prior is not invertible or the fit produced a non-finite pose.
  /// `left_bgr`/`right_bgr` (optional, 8-bit BGR of the rig's size): the frame, for the wire.
  ImagePoseFitResult fit(const StereoObservation& observation, const Pose& X_prior,
                         const Eigen::Matrix<double, 6, 6>& prior_covariance,
                         const cv::Mat* left_bgr = nullptr,
                         const cv::Mat* right_bgr = nullptr) const;
  /// The left eye's horizontal focal length, to express pixel residuals in metres.
  double focal_length_px() const { return rig_.K1()(0, 0); }

 private:
  const StereoRig& rig_;
  const NeedleModel& model_;
  ImagePoseFitConfig config_;
  Pose X_FE_;
};

}  // namespace needlepick
