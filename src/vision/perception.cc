#include "vision/perception.h"

#include <string>

namespace needlepick {

Perception::Perception(StereoRig rig, const VisionConfig& config)
    : rig_(std::make_unique<StereoRig>(std::move(rig))),
      model_(std::make_unique<NeedleModel>(config.needle)),
      config_(config),
      triangulator_(std::make_unique<Triangulator>(*rig_, config.triangulator)),
      tracker_(std::make_unique<MarkerTracker>(*rig_, *model_, *triangulator_, config.detector,
                                               config.tracker)),
      estimator_(std::make_unique<NeedleEstimator>(*model_, *rig_, config.estimator)),
      frame_check_(config.frame_check) {}

void estimate_needle(Triangulator& triangulator, NeedleEstimator& estimator,
                     const NeedleModel& model, PerceptionOutput& out, const cv::Mat* left_bgr,
                     const cv::Mat* right_bgr) {
  out.markers_E = triangulator.triangulate_markers(out.observation, out.capture_stamp);
  out.needle =
      estimator.update(out.markers_E, out.capture_stamp, &out.observation, left_bgr, right_bgr);
  const double gate_m = estimator.config().inconsistent_marker_m;
  if (gate_m <= 0.0 || out.needle.state == NeedleTrackState::kLost) return;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    Marker3d& m = out.markers_E[i];
    if (!m.valid) continue;
    const Vector3 fitted_E = out.needle.X_EN_measured * model.marker_N(kAllMarkers[i]);
    if ((m.p_E - fitted_E).norm() <= gate_m) continue;
    m.valid = false;
    m.p_E = Vector3::Zero();
    m.confidence = 0.0;
    m.rejection = MarkerRejection::kInconsistent;
  }
}

Result<PerceptionOutput> Perception::process(const StereoFrame& frame, const Clock* clock,
                                             Timestamp output_stamp) {
  const cv::Size size = rig_->image_size();
  if (frame.left.type() != CV_8UC3 || frame.right.type() != CV_8UC3 || frame.left.size() != size ||
      frame.right.size() != size) {
    return Status(StatusCode::kInvalidArgument,
                  "perception: frame " + std::to_string(frame.seq) +
                      " is not an 8-bit BGR pair of the calibrated size " +
                      std::to_string(size.width) + "x" + std::to_string(size.height));
  }
  if (Status checked = frame_check_.check(frame); !checked.is_ok()) {
    return Status(checked.code(), "perception: " + checked.message());
  }
  PerceptionOutput out;
  out.seq = frame.seq;
  out.capture_stamp = frame.capture_stamp;
  tracker_->step(frame.left, frame.right, frame.capture_stamp, out.observation);
  estimate_needle(*triangulator_, *estimator_, *model_, out, &frame.left, &frame.right);
  out.output_stamp = clock != nullptr ? clock->now() : output_stamp;
  out.latency =
      out.output_stamp > out.capture_stamp ? out.output_stamp - out.capture_stamp : Duration{0};
  return out;
}

Result<PerceptionOutput> Perception::step(const StereoFrame& frame, const Clock& clock) {
  return process(frame, &clock, Timestamp{0});
}

Result<PerceptionOutput> Perception::step(const StereoFrame& frame, Timestamp output_stamp) {
  return process(frame, nullptr, output_stamp);
}

void Perception::initialise_from_rois(const std::array<cv::Rect, kMarkerCount>& left_rois,
                                      const std::array<cv::Rect, kMarkerCount>& right_rois) {
  triangulator_->reset();
  estimator_->reset();
  tracker_->initialise_from_rois(left_rois, right_rois);
}

void Perception::reset() {
  frame_check_.reset();
  tracker_->reset();
  triangulator_->reset();
  estimator_->reset();
}

}  // namespace needlepick
