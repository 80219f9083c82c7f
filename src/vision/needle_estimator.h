// 6D needle pose X_EN from the triangulated markers: a rigid fit of the needle
// model's marker positions (frame N, see needle_model.h) to the measured ones, an uncertainty
// from the fit residual, and an alpha-beta (constant-velocity) filter over time that rejects
// outliers. Two-marker frames update the previous pose with the smallest motion that explains
// them (the rotation about the line through the two markers is kept from the prediction);
// one-marker frames, for a short time, only translate the prediction onto the marker. Given the
// cameras and the 2D observation, such frames are instead fitted to what the images show of the
// bands (one-eye markers, band directions, partly hidden bands; image_pose_fit.h), regularised
// by the prediction; a frame counts as constrained when it shows two markers' worth (four eye
// observations).
#pragma once

#include <Eigen/Core>
#include <array>
#include <memory>

#include "core/frames.h"
#include "core/time.h"
#include "vision/image_pose_fit.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"

namespace needlepick {

struct NeedleEstimatorConfig {
  /// A three-marker fit whose RMS residual exceeds this is rejected. Unit: m. Default 0.0015.
  double max_fit_residual_m = 0.0015;
  /// A three-marker fit with an RMS residual above this (but within max_fit_residual_m) is
  /// handed to the image fit when that is available. Unit: m. Default 0.0005.
  double doubtful_fit_residual_m = 0.0005;
  /// Lower bound of the per-point 3D noise used in the covariance, so a lucky zero residual
  /// never claims perfect certainty. Unit: m. Default 0.0002.
  double measurement_std_floor_m = 0.0002;
  /// A two-marker frame is used only if the last pose is younger than this. Unit: s.
  /// Default 0.5.
  double partial_max_age_s = 0.5;
  /// A one-marker frame (two hidden, e.g. under the instrument) translates the predicted pose
  /// onto that marker, keeping the predicted rotation, but only this long after the last frame
  /// with two or more markers. 0 disables. Unit: s. Default 0.5.
  double single_marker_max_age_s = 0.5;
  /// How far the needle may drift from the filter's prediction per square root of time while
  /// it is not fully seen: the random walks that widen the prior of partial frames (a marker
  /// seen in one eye, the rotation about a visible chord). The rotation walk is what lets the
  /// image data turn the estimate; it is kept low because, seen nearly face-on, the needle's
  /// rotation about the chord between two visible bands shows only as depth, and a loose prior
  /// lets the pose wander on image noise while the assistant holds the needle still (0.5
  /// rad/√s gave 93.8 % fully tracked frames on bench seeds 21–40, 0.1 gives 96.6 %; see
  /// docs/tracking.md). Units: m/√s and rad/√s. Defaults 0.001 and 0.1.
  double position_walk_m_per_sqrt_s = 0.001;
  double rotation_walk_rad_per_sqrt_s = 0.1;
  /// Alpha-beta gains of the pose filter, in (0, 1]; alpha 1 and beta 0 disable smoothing.
  /// Defaults: position 0.7/0.3, rotation 0.6/0.2.
  double position_alpha = 0.7;
  double position_beta = 0.3;
  double rotation_alpha = 0.6;
  double rotation_beta = 0.2;
  /// A measurement this far from the prediction is an outlier: the prediction is output
  /// instead. Units: m and rad. Defaults 0.005 m and 0.35 rad (20°).
  double outlier_position_m = 0.005;
  double outlier_angle_rad = 0.35;
  /// After this many consecutive outliers the filter restarts from the measurement (the
  /// needle really moved). Default 3.
  int outlier_reset_frames = 3;
  /// Without any usable measurement for this long the filter forgets the needle. Unit: s.
  /// Default 1.0.
  double forget_after_s = 1.0;
  /// Frames with fewer than three triangulated markers are fitted to the marker bands in the
  /// images (image_pose_fit.h) when the estimator has the cameras and the observation; false
  /// keeps the point-only completion described above. Default true.
  bool use_images = true;
  ImagePoseFitConfig image_fit;
  /// A triangulated marker farther than this from where this frame's fit (X_EN_measured) puts
  /// it is reported invalid (MarkerRejection::kInconsistent; see estimate_needle() in
  /// perception.h); 0 disables.
  /// Unit: m. Default 0.0015.
  double inconsistent_marker_m = 0.0015;
};

enum class NeedleTrackState {
  kLost,     // no pose this frame (X_EN holds the last one, if any, for display only)
  kPartial,  // one or two markers, pose completed from the previous estimate
  kTracked,  // all three markers fitted
};
std::string_view needle_track_state_name(NeedleTrackState state);

/// One frame's needle estimate.
struct NeedleEstimate {
  NeedleTrackState state = NeedleTrackState::kLost;
  /// Filtered pose of N in E (metres). Identity until the first fit.
  Pose X_EN = Pose::Identity();
  /// This frame's unfiltered fit (equals X_EN when smoothing is off or at a restart).
  Pose X_EN_measured = Pose::Identity();
  /// Covariance of the measured pose under a right perturbation X·exp([δp; δθ]) expressed in N:
  /// [δp (m); δθ (rad)]. Zero when lost.
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Zero();
  /// Standard deviation of the origin's position (m) and of the plane normal's direction (rad).
  double position_std_m = 0.0;
  double normal_std_rad = 0.0;
  /// RMS distance between the fitted model markers and the measured ones. Unit: m.
  double fit_residual_m = 0.0;
  std::size_t markers_used = 0;
  /// Points of the bare wire the image fit used (partial frames with images only).
  std::size_t wire_points_used = 0;
  /// The measurement disagreed with the prediction and was not used.
  bool outlier = false;
  /// Linear (m/s, in E) and angular (rad/s, in E) velocity estimated by the filter.
  Vector3 v_E = Vector3::Zero();
  Vector3 w_E = Vector3::Zero();
  Timestamp stamp{0};
};

class NeedleEstimator {
 public:
  /// Keeps a reference to `model`. Throws std::invalid_argument on a bad config.
  NeedleEstimator(const NeedleModel& model, const NeedleEstimatorConfig& config = {});
  /// With the cameras (kept by reference): partial frames use the image fit when update() is
  /// given the observation.
  NeedleEstimator(const NeedleModel& model, const StereoRig& rig,
                  const NeedleEstimatorConfig& config = {});

  const NeedleEstimatorConfig& config() const { return config_; }

  /// `observation`: the 2D observation the markers were triangulated from (nullptr: points
  /// only); `left_bgr`/`right_bgr`: the frame, for the image fit's wire term (optional).
  NeedleEstimate update(const Markers3d& markers_E, Timestamp stamp,
                        const StereoObservation* observation = nullptr,
                        const cv::Mat* left_bgr = nullptr, const cv::Mat* right_bgr = nullptr);
  void reset();

  /// Stateless rigid fit of the model markers to three measured points (Umeyama without
  /// scaling, via Eigen). Returns the RMS residual (m) and fills the covariance.
  double fit_three(const std::array<Vector3, kMarkerCount>& p_E, Pose& X_EN,
                   Eigen::Matrix<double, 6, 6>& covariance) const;

 private:
  bool fit_two(const Markers3d& markers_E, const Pose& X_EN_prior, Pose& X_EN,
               double& residual) const;
  bool fit_one(const Markers3d& markers_E, const Pose& X_EN_prior, Pose& X_EN) const;
  void predict(double dt, Pose& X_pred) const;
  /// The last measurement's covariance grown by `age` seconds of random walk.
  Eigen::Matrix<double, 6, 6> prior_covariance(double age_s) const;

  struct Frame;
  struct Measurement;
  /// Steps of update(). Forgets a stale track, then times the frame and predicts the pose to it.
  void start_frame(Frame& frame);
  /// The frame's measurement from the fit that applies (three points, images, two, one); sets
  /// the estimate's state and, for the image fit, what it used.
  Measurement measure(const Frame& frame, NeedleEstimate& est) const;
  /// The image fit's result as the measurement, if it constrains the pose or the last
  /// constrained frame is recent enough.
  void measure_from_image(const Frame& frame, const ImagePoseFitResult& fit, Measurement& meas,
                          NeedleEstimate& est) const;
  /// Two markers: the chord fit onto the prediction, fused with the grown prior covariance.
  void measure_two(const Frame& frame, Measurement& meas) const;
  /// One marker: the prediction translated onto it, with the prior grown since the last
  /// constrained frame.
  void measure_one(const Frame& frame, Measurement& meas) const;
  /// The outlier gate and filter correction. False when the frame is rejected as an outlier
  /// (`est` then says so and the filter keeps its state apart from the outlier count).
  bool correct(const Frame& frame, const Measurement& meas, NeedleEstimate& est);
  /// The alpha-beta correction by the innovation (r_p, r_w) from the prediction.
  void blend(const Frame& frame, bool whole, const Vector3& r_p, const Vector3& r_w);
  /// A one-marker frame at `stamp` is still close enough to the last constrained frame.
  bool single_marker_recent(Timestamp stamp) const;

  const NeedleModel& model_;
  NeedleEstimatorConfig config_;
  std::unique_ptr<ImagePoseFit> image_fit_;
  bool initialised_ = false;
  Pose X_EN_ = Pose::Identity();
  Vector3 v_E_ = Vector3::Zero();
  Vector3 w_E_ = Vector3::Zero();
  Eigen::Matrix<double, 6, 6> covariance_ = Eigen::Matrix<double, 6, 6>::Zero();
  Timestamp last_update_{0};
  Timestamp last_measurement_{0};
  /// Last update from two or more markers.
  Timestamp last_constrained_{0};
  int outliers_in_row_ = 0;
  /// The last accepted update was a three-marker fit.
  bool last_was_three_ = false;
};

}  // namespace needlepick
