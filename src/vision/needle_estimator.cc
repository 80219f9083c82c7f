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

NeedleEstimate NeedleEstimator::update(const Markers3d& markers_E, Timestamp stamp,
                                       const StereoObservation* observation,
                                       const cv::Mat* left_bgr, const cv::Mat* right_bgr) {
  NeedleEstimate est;
  est.stamp = stamp;
  std::size_t count = 0;
  std::array<Vector3, kMarkerCount> p_E;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    if (markers_E[i].valid && markers_E[i].p_E.allFinite()) {
      p_E[i] = markers_E[i].p_E;
      ++count;
    }
  }
  est.markers_used = count;

  double since_measurement = 0.0;
  if (initialised_) {
    since_measurement = stamp > last_measurement_ ? to_seconds(stamp - last_measurement_) : 0.0;
    if (since_measurement > config_.forget_after_s) reset();
  }
  const double dt = initialised_ && stamp > last_update_ ? to_seconds(stamp - last_update_) : 0.0;
  Pose X_pred = X_EN_;
  if (initialised_) predict(dt, X_pred);

  Pose X_meas = Pose::Identity();
  Matrix6 cov = Matrix6::Zero();
  double residual = 0.0;
  bool have = false;
  bool constrained = count >= 2;
  const bool images = image_fit_ != nullptr && observation != nullptr && config_.use_images;
  // The image fit is available for this frame (it needs a prior).
  const bool image_fit_possible =
      images && initialised_ && since_measurement <= config_.partial_max_age_s;
  bool whole = false;  // a three-marker fit is used
  bool three_acceptable = false;
  if (count == 3) {
    residual = fit_three(p_E, X_meas, cov);
    three_acceptable = residual <= config_.max_fit_residual_m && X_meas.matrix().allFinite();
    whole = three_acceptable;
    // A doubtful three-marker fit (one band partly hidden in a way the length test missed)
    // is left to the image fit, which weighs each eye's view of each band.
    if (whole && residual > config_.doubtful_fit_residual_m && image_fit_possible) whole = false;
  }
  // The image fit, where it applies; when it fails (a degenerate prior or observation), the
  // frame falls back to the point fits below instead of being lost.
  const bool try_image = !whole && image_fit_possible;
  ImagePoseFitResult fit;
  if (try_image) {
    fit = image_fit_->fit(*observation, X_pred, prior_covariance(since_measurement), left_bgr,
                          right_bgr);
  }
  if (whole) {
    have = true;
    est.state = NeedleTrackState::kTracked;
  } else if (count == 3 && !image_fit_possible) {
    est.state = NeedleTrackState::kTracked;  // a rejected fit and nothing to fall back on
  } else if (try_image && fit.ok) {
    // Four eye observations are two markers' worth, and one stereo marker with the wire on
    // both sides of it is as good; less only carries the pose for a while.
    constrained = fit.ok && (fit.observations >= 4 ||
                             (fit.observations >= 2 && fit.wire_points >= kConstrainingWirePoints));
    const bool recent_enough =
        constrained || (config_.single_marker_max_age_s > 0.0 && stamp >= last_constrained_ &&
                        to_seconds(stamp - last_constrained_) <= config_.single_marker_max_age_s);
    have = fit.ok && recent_enough;
    if (have) {
      X_meas = fit.X_EN;
      cov = fit.covariance;
      // The across-band RMS in pixels, as metres at the needle's depth.
      const double depth_m = std::max(X_pred.translation().z(), 1e-3);
      residual = fit.rms_across_px * depth_m / image_fit_->focal_length_px();
      est.markers_used = 0;
      est.wire_points_used = fit.wire_points;
      for (const auto& eyes : fit.used) est.markers_used += (eyes[0] || eyes[1]) ? 1 : 0;
    }
    est.state = NeedleTrackState::kPartial;
  } else if (count == 3 && three_acceptable) {
    // The image fit failed on a doubtful three-marker frame: the three-marker fit stands.
    whole = true;
    have = true;
    est.state = NeedleTrackState::kTracked;
  } else if (count == 2 && initialised_ && since_measurement <= config_.partial_max_age_s) {
    have = fit_two(markers_E, X_pred, X_meas, residual) && residual <= config_.max_fit_residual_m &&
           X_meas.matrix().allFinite();
    if (have) {
      // The rotation about the chord is not observed: fuse the two-point information with the
      // previous covariance, inflated by the time since (1 mm/s and 0.5 rad/s random walk).
      Matrix6 information = Matrix6::Zero();
      for (std::size_t i = 0; i < kMarkerCount; ++i) {
        if (markers_E[i].valid) information += point_information(model_.marker_N(kAllMarkers[i]));
      }
      const double floor2 = config_.measurement_std_floor_m * config_.measurement_std_floor_m;
      const double variance = std::max(residual * residual, floor2);
      cov = (information / variance + prior_covariance(since_measurement).inverse()).inverse();
    }
    est.state = NeedleTrackState::kPartial;
  } else if (count == 1 && initialised_ && config_.single_marker_max_age_s > 0.0 &&
             stamp >= last_constrained_ &&
             to_seconds(stamp - last_constrained_) <= config_.single_marker_max_age_s) {
    have = fit_one(markers_E, X_pred, X_meas) && X_meas.matrix().allFinite();
    if (have) {
      // Only the position of one point is observed: the prior, inflated by the time since the
      // last constrained frame, with that point's information added.
      const double floor2 = config_.measurement_std_floor_m * config_.measurement_std_floor_m;
      Matrix6 information = Matrix6::Zero();
      for (std::size_t i = 0; i < kMarkerCount; ++i) {
        if (markers_E[i].valid) information += point_information(model_.marker_N(kAllMarkers[i]));
      }
      const Matrix6 prior = prior_covariance(to_seconds(stamp - last_constrained_));
      cov = (information / floor2 + prior.inverse()).inverse();
    }
    est.state = NeedleTrackState::kPartial;
  }
  est.fit_residual_m = residual;
  if (!have) {
    est.state = NeedleTrackState::kLost;
    est.outlier = count >= 2;
    est.X_EN = X_EN_;
    est.X_EN_measured = X_EN_;
    return est;
  }

  bool restart = !initialised_;
  if (initialised_) {
    const Vector3 r_p = X_meas.translation() - X_pred.translation();
    const Vector3 r_w = rotation_log(X_meas.linear() * X_pred.linear().transpose());
    // A whole three-marker fit after frames the pose was only completed from the prior (or not
    // seen at all) outranks that prediction: it restarts the filter at once.
    const bool overrides_prediction = whole && !last_was_three_;
    if (overrides_prediction &&
        (r_p.norm() > config_.outlier_position_m || r_w.norm() > config_.outlier_angle_rad)) {
      restart = true;
    } else if (r_p.norm() > config_.outlier_position_m || r_w.norm() > config_.outlier_angle_rad) {
      // A one-marker frame never restarts the filter: it cannot tell a move from a wrong marker.
      if (count < 2 || ++outliers_in_row_ < config_.outlier_reset_frames) {
        est.state = NeedleTrackState::kLost;
        est.outlier = true;
        est.X_EN = X_pred;
        est.X_EN_measured = X_meas;
        est.fit_residual_m = residual;
        return est;
      }
      restart = true;
    } else {
      outliers_in_row_ = 0;
      X_EN_.translation() = X_pred.translation() + config_.position_alpha * r_p;
      // Renormalised so that rounding never accumulates into a non-rotation over long runs.
      X_EN_.linear() =
          Eigen::Quaterniond(rotation_exp(config_.rotation_alpha * r_w) * X_pred.linear())
              .normalized()
              .toRotationMatrix();
      if (dt > 0.0) {
        v_E_ += (config_.position_beta / dt) * r_p;
        // The rotation rate is learnt only from whole three-marker fits: a partial frame's
        // rotation leans on the prediction itself, and feeding it back makes the estimate spin
        // while markers stay hidden.
        if (whole) {
          w_E_ += (config_.rotation_beta / dt) * r_w;
        } else {
          w_E_ *= kPartialRateDecay;
        }
      }
    }
  }
  if (restart) {
    initialised_ = true;
    outliers_in_row_ = 0;
    X_EN_ = X_meas;
    v_E_.setZero();
    w_E_.setZero();
  }
  covariance_ = cov;
  last_update_ = stamp;
  last_measurement_ = stamp;
  if (constrained) last_constrained_ = stamp;
  last_was_three_ = whole;
  est.X_EN = X_EN_;
  est.X_EN_measured = X_meas;
  est.v_E = v_E_;
  est.w_E = w_E_;
  summarise(cov, est);
  return est;
}

}  // namespace needlepick
