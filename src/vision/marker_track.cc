#include "vision/marker_track.h"

#include <algorithm>
#include <cmath>

namespace needlepick {

MarkerTrack::MarkerTrack(const MarkerTrackerConfig& config)
    : config_(config), measurement_(2, 1, CV_64F) {
  const double r = config.measurement_noise_px * config.measurement_noise_px;
  kf_.init(4, 2, 0, CV_64F);
  kf_.measurementMatrix = (cv::Mat_<double>(2, 4) << 1, 0, 0, 0, 0, 1, 0, 0);
  kf_.measurementNoiseCov = (cv::Mat_<double>(2, 2) << r, 0, 0, r);
  kf_.transitionMatrix = cv::Mat::eye(4, 4, CV_64F);
}

void MarkerTrack::reset() {
  initialised_ = false;
  alive_ = false;
  missed_ = 0;
}

void MarkerTrack::predict(double dt) {
  if (!initialised_) return;
  // White acceleration noise integrated over dt (the discrete constant-velocity model).
  const double q = config_.acceleration_noise_px_s2 * config_.acceleration_noise_px_s2;
  const double dt2 = dt * dt;
  const double a = q * dt2 * dt2 / 4.0;
  const double b = q * dt2 * dt / 2.0;
  const double c = q * dt2;
  kf_.transitionMatrix.at<double>(0, 2) = dt;
  kf_.transitionMatrix.at<double>(1, 3) = dt;
  kf_.processNoiseCov = (cv::Mat_<double>(4, 4) << a, 0, b, 0, 0, a, 0, b, b, 0, c, 0, 0, b, 0, c);
  const cv::Mat& s = kf_.predict();
  predicted_px_ = cv::Point2d(s.at<double>(0), s.at<double>(1));
  const cv::Mat& P = kf_.errorCovPre;
  sigma_px_ = std::sqrt(std::max(P.at<double>(0, 0), P.at<double>(1, 1)));
}

void MarkerTrack::start(const MarkerBlob& blob) {
  const double r = config_.measurement_noise_px * config_.measurement_noise_px;
  const double v = config_.initial_velocity_std_px_s * config_.initial_velocity_std_px_s;
  kf_.statePost = (cv::Mat_<double>(4, 1) << blob.centroid_px.x, blob.centroid_px.y, 0.0, 0.0);
  kf_.errorCovPost = (cv::Mat_<double>(4, 4) << r, 0, 0, 0, 0, r, 0, 0, 0, 0, v, 0, 0, 0, 0, v);
  predicted_px_ = blob.centroid_px;
  sigma_px_ = config_.measurement_noise_px;
}

void MarkerTrack::update(const MarkerBlob& blob, bool continues, bool truncated) {
  if (continues) {
    measurement_.at<double>(0) = blob.centroid_px.x;
    measurement_.at<double>(1) = blob.centroid_px.y;
    kf_.correct(measurement_);
  } else {
    start(blob);
  }
  age_frames_ = continues ? age_frames_ + 1 : 0;
  initialised_ = true;
  alive_ = true;
  missed_ = 0;
  half_extent_px_ = 0.5 * std::max(blob.bbox.width, blob.bbox.height);
  // The band's whole length in this eye: rises at once, follows foreshortening down over a
  // few frames, and is not updated by a partly hidden band.
  if (!continues) {
    whole_length_px_ = blob.length_px;
  } else if (!truncated) {
    whole_length_px_ = blob.length_px > whole_length_px_
                           ? blob.length_px
                           : 0.8 * whole_length_px_ + 0.2 * blob.length_px;
  }
}

void MarkerTrack::miss() {
  if (!initialised_) return;
  // Kalman predict() already moved the state forward; the track coasts on it.
  if (++missed_ > config_.max_coast_frames) alive_ = false;
}

bool MarkerTrack::continued_by(const MarkerBlob& blob, bool check_gate) const {
  return alive_ && (!check_gate || cv::norm(blob.centroid_px - predicted_px_) <= gate_px());
}

cv::Rect MarkerTrack::window(bool widest) const {
  double half = half_extent_px_ + config_.window_margin_px + config_.window_sigma_scale * sigma_px_;
  if (widest) half = config_.max_window_half_px;
  half = std::min(half, config_.max_window_half_px);
  const int x0 = static_cast<int>(std::floor(predicted_px_.x - half));
  const int y0 = static_cast<int>(std::floor(predicted_px_.y - half));
  const int side = static_cast<int>(std::ceil(2.0 * half)) + 1;
  return {x0, y0, side, side};
}

double MarkerTrack::gate_px() const {
  return std::max(config_.gate_px, config_.window_sigma_scale * sigma_px_);
}

}  // namespace needlepick
