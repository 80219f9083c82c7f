// One marker in one eye: a constant-velocity Kalman filter (cv::KalmanFilter, state x, y, vx, vy
// in px and px/s) on the band's centroid, the search window and association gate it predicts, and
// the band's recent whole length (against which a partly hidden band is recognised).
#pragma once

#include <opencv2/video/tracking.hpp>

#include "vision/marker_detector.h"
#include "vision/marker_tracker_config.h"

namespace needlepick {

class MarkerTrack {
 public:
  /// Uses the window, gate, coasting and noise fields of `config` (validated by the caller).
  explicit MarkerTrack(const MarkerTrackerConfig& config = {});
  // A copy would share the filter's matrices with the original (cv::Mat copies are shallow).
  MarkerTrack(const MarkerTrack&) = delete;
  MarkerTrack& operator=(const MarkerTrack&) = delete;
  MarkerTrack(MarkerTrack&&) = default;
  MarkerTrack& operator=(MarkerTrack&&) = default;

  /// Forgets the state (the track is neither initialised nor alive).
  void reset();
  /// Moves a started track's state `dt_s` seconds forward (Kalman predict).
  void predict(double dt_s);
  /// Associates `blob` with the track this frame: the filter is corrected with it when
  /// `continues`, restarted on it (zero velocity) otherwise. `truncated`: the band looked partly
  /// hidden in this eye, so its length does not update the remembered whole length.
  void update(const MarkerBlob& blob, bool continues, bool truncated);
  /// No blob this frame: a started track coasts on its prediction and is lost after more than
  /// `max_coast_frames` such frames in a row.
  void miss();
  /// Lost at once (e.g. its stereo pair keeps contradicting the other eye).
  void lose() { alive_ = false; }

  /// Whether `blob` continues this track: alive and, when `check_gate`, within the gate.
  bool continued_by(const MarkerBlob& blob, bool check_gate) const;
  /// The predicted window: the band's extent plus the margin and `window_sigma_scale` σ, at
  /// most `max_window_half_px` on each side; `widest` makes it the largest (manual recovery).
  cv::Rect window(bool widest) const;
  /// Largest distance of an associated detection from the prediction: max(gate_px, scale·σ).
  /// Unit: px.
  double gate_px() const;

  /// Has a state (alive or lost).
  bool initialised() const { return initialised_; }
  bool alive() const { return alive_; }
  /// Predicted centroid this frame (after predict()). Unit: px.
  const cv::Point2d& predicted_px() const { return predicted_px_; }
  /// Predicted position standard deviation (larger axis). Unit: px.
  double sigma_px() const { return sigma_px_; }
  /// Frames since the track was (re)started on a blob.
  int age_frames() const { return age_frames_; }
  /// The band's recent length when whole (0: not known yet). Unit: px.
  double whole_length_px() const { return whole_length_px_; }

 private:
  void start(const MarkerBlob& blob);

  MarkerTrackerConfig config_;
  cv::KalmanFilter kf_;
  cv::Mat measurement_;
  bool initialised_ = false;
  bool alive_ = false;
  int missed_ = 0;
  double half_extent_px_ = 6.0;
  int age_frames_ = 0;
  double whole_length_px_ = 0.0;
  cv::Point2d predicted_px_{0.0, 0.0};
  double sigma_px_ = 0.0;
};

}  // namespace needlepick
