#include "vision/needle_estimator.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <cmath>
#include <stdexcept>

namespace needlepick {
namespace {

using Matrix6 = Eigen::Matrix<double, 6, 6>;
/// Per partial frame, the rotation rate learnt from whole fits fades by this factor (the
/// assistant's wrist does not keep turning at a constant rate for long).
constexpr double kPartialRateDecay = 0.5;
/// Wire points (both eyes) that, with one stereo marker, make a frame count as constrained.
constexpr std::size_t kConstrainingWirePoints = 6;

Eigen::Matrix3d skew(const Vector3& v) {
  Eigen::Matrix3d S;
  S << 0.0, -v.z(), v.y(), v.z(), 0.0, -v.x(), -v.y(), v.x(), 0.0;
  return S;
}

/// Information matrix JᵀJ of point residuals R·m + t − p with respect to a right perturbation
/// [δp; δθ] of the pose (R drops out because it is orthonormal).
Matrix6 point_information(const Vector3& m_N) {
  const Eigen::Matrix3d S = skew(m_N);
  Matrix6 JtJ;
  JtJ.topLeftCorner<3, 3>().setIdentity();
  JtJ.topRightCorner<3, 3>() = -S;
  JtJ.bottomLeftCorner<3, 3>() = S;
  JtJ.bottomRightCorner<3, 3>() = -S * S;
  return JtJ;
}

/// Copies the valid, finite marker positions into `p_E` and returns how many there are.
std::size_t collect_valid_markers(const Markers3d& markers_E,
                                  std::array<Vector3, kMarkerCount>& p_E) {
  std::size_t count = 0;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    if (markers_E[i].valid && markers_E[i].p_E.allFinite()) {
      p_E[i] = markers_E[i].p_E;
      ++count;
    }
  }
  return count;
}

/// Summed point information of the valid markers (the partial fits' measurement term).
Matrix6 valid_marker_information(const NeedleModel& model, const Markers3d& markers_E) {
  Matrix6 information = Matrix6::Zero();
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    if (markers_E[i].valid) information += point_information(model.marker_N(kAllMarkers[i]));
  }
  return information;
}

void summarise(const Matrix6& cov, NeedleEstimate& est) {
  est.covariance = cov;
  est.position_std_m = std::sqrt(std::max(0.0, cov.topLeftCorner<3, 3>().trace()));
  est.normal_std_rad = std::sqrt(std::max(0.0, cov(3, 3) + cov(4, 4)));
}

}  // namespace

std::string_view needle_track_state_name(NeedleTrackState state) {
  switch (state) {
    case NeedleTrackState::kLost:
      return "lost";
    case NeedleTrackState::kPartial:
      return "partial";
    case NeedleTrackState::kTracked:
      return "tracked";
  }
  return "unknown";
}

NeedleEstimator::NeedleEstimator(const NeedleModel& model, const NeedleEstimatorConfig& config)
    : model_(model), config_(config) {
  auto require = [](bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(std::string("needle estimator: ") + what);
  };
  require(config.max_fit_residual_m > 0.0, "max_fit_residual_m must be > 0");
  require(config.doubtful_fit_residual_m > 0.0 &&
              config.doubtful_fit_residual_m <= config.max_fit_residual_m,
          "doubtful_fit_residual_m must be in (0, max_fit_residual_m]");
  require(config.measurement_std_floor_m > 0.0, "measurement_std_floor_m must be > 0");
  require(config.partial_max_age_s >= 0.0, "partial_max_age_s must be >= 0");
  require(config.single_marker_max_age_s >= 0.0, "single_marker_max_age_s must be >= 0");
  require(config.position_walk_m_per_sqrt_s > 0.0, "position_walk_m_per_sqrt_s must be > 0");
  require(config.rotation_walk_rad_per_sqrt_s > 0.0, "rotation_walk_rad_per_sqrt_s must be > 0");
  require(config.position_alpha > 0.0 && config.position_alpha <= 1.0,
          "position_alpha must be in (0, 1]");
  require(config.rotation_alpha > 0.0 && config.rotation_alpha <= 1.0,
          "rotation_alpha must be in (0, 1]");
  require(config.position_beta >= 0.0 && config.position_beta < 1.0,
          "position_beta must be in [0, 1)");
  require(config.rotation_beta >= 0.0 && config.rotation_beta < 1.0,
          "rotation_beta must be in [0, 1)");
  require(config.outlier_position_m > 0.0 && config.outlier_angle_rad > 0.0,
          "outlier thresholds must be > 0");
  require(config.outlier_reset_frames >= 1, "outlier_reset_frames must be >= 1");
  require(config.forget_after_s > 0.0, "forget_after_s must be > 0");
}

NeedleEstimator::NeedleEstimator(const NeedleModel& model, const StereoRig& rig,
                                 const NeedleEstimatorConfig& config)
    : NeedleEstimator(model, config) {
  image_fit_ = std::make_unique<ImagePoseFit>(rig, model, config.image_fit);
}

Matrix6 NeedleEstimator::prior_covariance(double age_s) const {
  // Random walks since the last measurement, on top of its covariance.
  const double floor2 = config_.measurement_std_floor_m * config_.measurement_std_floor_m;
  const double age = std::max(age_s, 1e-3);
  const double walk_p = config_.position_walk_m_per_sqrt_s;
  const double walk_w = config_.rotation_walk_rad_per_sqrt_s;
  Matrix6 prior = covariance_;
  prior.topLeftCorner<3, 3>() += Eigen::Matrix3d::Identity() * (walk_p * walk_p * age + floor2);
  prior.bottomRightCorner<3, 3>() += Eigen::Matrix3d::Identity() * (walk_w * walk_w * age + 1e-4);
  return prior;
}

void NeedleEstimator::reset() {
  initialised_ = false;
  X_EN_ = Pose::Identity();
  v_E_.setZero();
  w_E_.setZero();
  covariance_.setZero();
  outliers_in_row_ = 0;
  last_was_three_ = false;
}

double NeedleEstimator::fit_three(const std::array<Vector3, kMarkerCount>& p_E, Pose& X_EN,
                                  Matrix6& covariance) const {
  Eigen::Matrix3d src, dst;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    src.col(static_cast<Eigen::Index>(i)) = model_.marker_N(kAllMarkers[i]);
    dst.col(static_cast<Eigen::Index>(i)) = p_E[i];
  }
  const Eigen::Matrix4d T = Eigen::umeyama(src, dst, false);
  X_EN = Pose::Identity();
  X_EN.linear() = T.topLeftCorner<3, 3>();
  X_EN.translation() = T.topRightCorner<3, 1>();
  double sum_sq = 0.0;
  Matrix6 information = Matrix6::Zero();
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    sum_sq += (X_EN * model_.marker_N(kAllMarkers[i]) - p_E[i]).squaredNorm();
    information += point_information(model_.marker_N(kAllMarkers[i]));
  }
  // 9 residual components, 6 pose parameters: 3 degrees of freedom per-axis variance estimate.
  const double variance =
      std::max(sum_sq / 3.0, config_.measurement_std_floor_m * config_.measurement_std_floor_m);
  covariance = variance * information.inverse();
  return std::sqrt(sum_sq / 3.0);
}

bool NeedleEstimator::fit_two(const Markers3d& markers_E, const Pose& X_prior, Pose& X_EN,
                              double& residual) const {
  std::array<std::size_t, 2> ids{};
  std::size_t n = 0;
  for (std::size_t i = 0; i < kMarkerCount && n < 2; ++i) {
    if (markers_E[i].valid) ids[n++] = i;
  }
  if (n != 2) return false;
  const Vector3 q_a = X_prior * model_.marker_N(kAllMarkers[ids[0]]);
  const Vector3 q_b = X_prior * model_.marker_N(kAllMarkers[ids[1]]);
  const Vector3& p_a = markers_E[ids[0]].p_E;
  const Vector3& p_b = markers_E[ids[1]].p_E;
  if ((q_b - q_a).norm() < 1e-9 || (p_b - p_a).norm() < 1e-9) return false;
  // Smallest rotation taking the predicted chord onto the measured one, about its midpoint.
  const Rotation R_delta =
      Eigen::Quaterniond::FromTwoVectors(q_b - q_a, p_b - p_a).toRotationMatrix();
  const Vector3 q_c = 0.5 * (q_a + q_b);
  const Vector3 p_c = 0.5 * (p_a + p_b);
  Pose delta = Pose::Identity();
  delta.linear() = R_delta;
  delta.translation() = p_c - R_delta * q_c;
  X_EN = delta * X_prior;
  residual = 0.5 * std::abs((p_b - p_a).norm() - (q_b - q_a).norm());
  return true;
}

bool NeedleEstimator::fit_one(const Markers3d& markers_E, const Pose& X_prior, Pose& X_EN) const {
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    if (!markers_E[i].valid) continue;
    X_EN = X_prior;
    X_EN.translation() += markers_E[i].p_E - X_prior * model_.marker_N(kAllMarkers[i]);
    return true;
  }
  return false;
}

void NeedleEstimator::predict(double dt, Pose& X_pred) const {
  X_pred = Pose::Identity();
  X_pred.linear() = rotation_exp(w_E_ * dt) * X_EN_.linear();
  X_pred.translation() = X_EN_.translation() + v_E_ * dt;
}

/// One frame's inputs and timing against the filter, shared by the steps of update().
struct NeedleEstimator::Frame {
  const Markers3d& markers_E;
  Timestamp stamp;
  const StereoObservation* observation;
  const cv::Mat* left_bgr;
  const cv::Mat* right_bgr;
  /// The valid, finite marker positions (only those entries are set) and how many there are.
  std::array<Vector3, kMarkerCount> p_E{};
  std::size_t count = 0;
  /// Seconds since the last accepted measurement (0 when not initialised).
  double since_measurement_s = 0.0;
  /// Seconds since the last update (0 when not initialised).
  double dt_s = 0.0;
  /// The filter's pose predicted to `stamp`.
  Pose X_pred = Pose::Identity();
};

/// One frame's pose measurement, from whichever fit applies, before the filter's outlier gate.
struct NeedleEstimator::Measurement {
  Pose X_EN = Pose::Identity();
  Matrix6 covariance = Matrix6::Zero();
  double residual_m = 0.0;
  /// A measurement was made and is usable.
  bool have = false;
  /// Two or more markers' worth: refreshes the one-marker age limit.
  bool constrained = false;
  /// A three-marker fit is used (the only kind the rotation rate is learnt from).
  bool whole = false;
};

NeedleEstimate NeedleEstimator::update(const Markers3d& markers_E, Timestamp stamp,
                                       const StereoObservation* observation,
                                       const cv::Mat* left_bgr, const cv::Mat* right_bgr) {
  NeedleEstimate est;
  est.stamp = stamp;
  Frame frame{markers_E, stamp, observation, left_bgr, right_bgr};
  frame.count = collect_valid_markers(markers_E, frame.p_E);
  est.markers_used = frame.count;
  start_frame(frame);

  const Measurement meas = measure(frame, est);
  est.fit_residual_m = meas.residual_m;
  if (!meas.have) {
    est.state = NeedleTrackState::kLost;
    est.outlier = frame.count >= 2;
    est.X_EN = X_EN_;
    est.X_EN_measured = X_EN_;
    return est;
  }
  if (!correct(frame, meas, est)) return est;

  covariance_ = meas.covariance;
  last_update_ = stamp;
  last_measurement_ = stamp;
  if (meas.constrained) last_constrained_ = stamp;
  last_was_three_ = meas.whole;
  est.X_EN = X_EN_;
  est.X_EN_measured = meas.X_EN;
  est.v_E = v_E_;
  est.w_E = w_E_;
  summarise(meas.covariance, est);
  return est;
}

void NeedleEstimator::start_frame(Frame& frame) {
  if (initialised_) {
    frame.since_measurement_s =
        frame.stamp > last_measurement_ ? to_seconds(frame.stamp - last_measurement_) : 0.0;
    if (frame.since_measurement_s > config_.forget_after_s) reset();
  }
  frame.dt_s =
      initialised_ && frame.stamp > last_update_ ? to_seconds(frame.stamp - last_update_) : 0.0;
  frame.X_pred = X_EN_;
  if (initialised_) predict(frame.dt_s, frame.X_pred);
}

bool NeedleEstimator::single_marker_recent(Timestamp stamp) const {
  return config_.single_marker_max_age_s > 0.0 && stamp >= last_constrained_ &&
         to_seconds(stamp - last_constrained_) <= config_.single_marker_max_age_s;
}

NeedleEstimator::Measurement NeedleEstimator::measure(const Frame& frame,
                                                      NeedleEstimate& est) const {
  Measurement meas;
  meas.constrained = frame.count >= 2;
  const bool images = image_fit_ != nullptr && frame.observation != nullptr && config_.use_images;
  // The image fit is available for this frame (it needs a prior).
  const bool image_fit_possible =
      images && initialised_ && frame.since_measurement_s <= config_.partial_max_age_s;
  bool three_acceptable = false;
  if (frame.count == 3) {
    meas.residual_m = fit_three(frame.p_E, meas.X_EN, meas.covariance);
    three_acceptable =
        meas.residual_m <= config_.max_fit_residual_m && meas.X_EN.matrix().allFinite();
    meas.whole = three_acceptable;
    // A doubtful three-marker fit (one band partly hidden in a way the length test missed)
    // is left to the image fit, which weighs each eye's view of each band.
    if (meas.whole && meas.residual_m > config_.doubtful_fit_residual_m && image_fit_possible) {
      meas.whole = false;
    }
  }
  // The image fit, where it applies; when it fails (a degenerate prior or observation), the
  // frame falls back to the point fits below instead of being lost.
  const bool try_image = !meas.whole && image_fit_possible;
  ImagePoseFitResult fit;
  if (try_image) {
    fit = image_fit_->fit(*frame.observation, frame.X_pred,
                          prior_covariance(frame.since_measurement_s), frame.left_bgr,
                          frame.right_bgr);
  }
  if (meas.whole) {
    meas.have = true;
    est.state = NeedleTrackState::kTracked;
  } else if (frame.count == 3 && !image_fit_possible) {
    est.state = NeedleTrackState::kTracked;  // a rejected fit and nothing to fall back on
  } else if (try_image && fit.ok) {
    measure_from_image(frame, fit, meas, est);
    est.state = NeedleTrackState::kPartial;
  } else if (frame.count == 3 && three_acceptable) {
    // The image fit failed on a doubtful three-marker frame: the three-marker fit stands.
    meas.whole = true;
    meas.have = true;
    est.state = NeedleTrackState::kTracked;
  } else if (frame.count == 2 && initialised_ &&
             frame.since_measurement_s <= config_.partial_max_age_s) {
    measure_two(frame, meas);
    est.state = NeedleTrackState::kPartial;
  } else if (frame.count == 1 && initialised_ && single_marker_recent(frame.stamp)) {
    measure_one(frame, meas);
    est.state = NeedleTrackState::kPartial;
  }
  return meas;
}

void NeedleEstimator::measure_from_image(const Frame& frame, const ImagePoseFitResult& fit,
                                         Measurement& meas, NeedleEstimate& est) const {
  // Four eye observations are two markers' worth, and one stereo marker with the wire on
  // both sides of it is as good; less only carries the pose for a while.
  meas.constrained =
      fit.ok && (fit.observations >= 4 ||
                 (fit.observations >= 2 && fit.wire_points >= kConstrainingWirePoints));
  const bool recent_enough = meas.constrained || single_marker_recent(frame.stamp);
  meas.have = fit.ok && recent_enough;
  if (!meas.have) return;
  meas.X_EN = fit.X_EN;
  meas.covariance = fit.covariance;
  // The across-band RMS in pixels, as metres at the needle's depth.
  const double depth_m = std::max(frame.X_pred.translation().z(), 1e-3);
  meas.residual_m = fit.rms_across_px * depth_m / image_fit_->focal_length_px();
  est.markers_used = 0;
  est.wire_points_used = fit.wire_points;
  for (const auto& eyes : fit.used) est.markers_used += (eyes[0] || eyes[1]) ? 1 : 0;
}

void NeedleEstimator::measure_two(const Frame& frame, Measurement& meas) const {
  meas.have = fit_two(frame.markers_E, frame.X_pred, meas.X_EN, meas.residual_m) &&
              meas.residual_m <= config_.max_fit_residual_m && meas.X_EN.matrix().allFinite();
  if (!meas.have) return;
  // The rotation about the chord is not observed: fuse the two-point information with the
  // previous covariance, inflated by the time since (1 mm/s and 0.5 rad/s random walk).
  const Matrix6 information = valid_marker_information(model_, frame.markers_E);
  const double floor2 = config_.measurement_std_floor_m * config_.measurement_std_floor_m;
  const double variance = std::max(meas.residual_m * meas.residual_m, floor2);
  meas.covariance =
      (information / variance + prior_covariance(frame.since_measurement_s).inverse()).inverse();
}

void NeedleEstimator::measure_one(const Frame& frame, Measurement& meas) const {
  meas.have = fit_one(frame.markers_E, frame.X_pred, meas.X_EN) && meas.X_EN.matrix().allFinite();
  if (!meas.have) return;
  // Only the position of one point is observed: the prior, inflated by the time since the
  // last constrained frame, with that point's information added.
  const double floor2 = config_.measurement_std_floor_m * config_.measurement_std_floor_m;
  const Matrix6 information = valid_marker_information(model_, frame.markers_E);
  const Matrix6 prior = prior_covariance(to_seconds(frame.stamp - last_constrained_));
  meas.covariance = (information / floor2 + prior.inverse()).inverse();
}

bool NeedleEstimator::correct(const Frame& frame, const Measurement& meas, NeedleEstimate& est) {
  bool restart = !initialised_;
  if (initialised_) {
    const Vector3 r_p = meas.X_EN.translation() - frame.X_pred.translation();
    const Vector3 r_w = rotation_log(meas.X_EN.linear() * frame.X_pred.linear().transpose());
    // A whole three-marker fit after frames the pose was only completed from the prior (or not
    // seen at all) outranks that prediction: it restarts the filter at once.
    const bool overrides_prediction = meas.whole && !last_was_three_;
    if (overrides_prediction &&
        (r_p.norm() > config_.outlier_position_m || r_w.norm() > config_.outlier_angle_rad)) {
      restart = true;
    } else if (r_p.norm() > config_.outlier_position_m || r_w.norm() > config_.outlier_angle_rad) {
      // A one-marker frame never restarts the filter: it cannot tell a move from a wrong marker.
      if (frame.count < 2 || ++outliers_in_row_ < config_.outlier_reset_frames) {
        est.state = NeedleTrackState::kLost;
        est.outlier = true;
        est.X_EN = frame.X_pred;
        est.X_EN_measured = meas.X_EN;
        est.fit_residual_m = meas.residual_m;
        return false;
      }
      restart = true;
    } else {
      outliers_in_row_ = 0;
      blend(frame, meas.whole, r_p, r_w);
    }
  }
  if (restart) {
    initialised_ = true;
    outliers_in_row_ = 0;
    X_EN_ = meas.X_EN;
    v_E_.setZero();
    w_E_.setZero();
  }
  return true;
}

void NeedleEstimator::blend(const Frame& frame, bool whole, const Vector3& r_p,
                            const Vector3& r_w) {
  X_EN_.translation() = frame.X_pred.translation() + config_.position_alpha * r_p;
  // Renormalised so that rounding never accumulates into a non-rotation over long runs.
  X_EN_.linear() =
      Eigen::Quaterniond(rotation_exp(config_.rotation_alpha * r_w) * frame.X_pred.linear())
          .normalized()
          .toRotationMatrix();
  if (frame.dt_s > 0.0) {
    v_E_ += (config_.position_beta / frame.dt_s) * r_p;
    // The rotation rate is learnt only from whole three-marker fits: a partial frame's
    // rotation leans on the prediction itself, and feeding it back makes the estimate spin
    // while markers stay hidden.
    if (whole) {
      w_E_ += (config_.rotation_beta / frame.dt_s) * r_w;
    } else {
      w_E_ *= kPartialRateDecay;
    }
  }
}

}  // namespace needlepick
