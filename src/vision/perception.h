// The perception step: one StereoFrame in, one PerceptionOutput out, chaining
// marker detection and tracking → triangulation → needle pose estimation. A plain object with
// no threads, files or sockets; the pipeline owns those.
#pragma once

#include <array>
#include <memory>

#include "core/status.h"
#include "core/time.h"
#include "vision/frame_check.h"
#include "vision/marker_tracker.h"
#include "vision/needle_estimator.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"
#include "vision/stereo_source.h"
#include "vision/triangulator.h"
#include "vision/vision_config.h"

namespace needlepick {

/// Everything perception knows about one stereo pair.
struct PerceptionOutput {
  /// Copied from the frame.
  std::uint64_t seq = 0;
  Timestamp capture_stamp{0};
  /// When the output was produced, on the same clock as capture_stamp.
  Timestamp output_stamp{0};
  /// output_stamp − capture_stamp (never negative).
  Duration latency{0};
  /// 2D observations per marker and eye.
  StereoObservation observation;
  /// Triangulated markers in E, indexed by MarkerId.
  Markers3d markers_E;
  /// Needle pose and flags (tracked / partial / lost).
  NeedleEstimate needle;
};

/// The estimation half of a perception step, shared by Perception and the threaded pipeline
/// (which tracks on another thread): triangulates `out.observation`, taken at
/// `out.capture_stamp`, into `out.markers_E`; updates `out.needle` from them and the
/// observation; then invalidates the markers that contradict this frame's fit
/// (NeedleEstimatorConfig::inconsistent_marker_m, MarkerRejection::kInconsistent).
/// `left_bgr`/`right_bgr`: the frame's images, for the image fit (may be null).
void estimate_needle(Triangulator& triangulator, NeedleEstimator& estimator,
                     const NeedleModel& model, PerceptionOutput& out,
                     const cv::Mat* left_bgr = nullptr, const cv::Mat* right_bgr = nullptr);

class Perception {
 public:
  /// Throws std::invalid_argument when a stage rejects its configuration (start-up only).
  Perception(StereoRig rig, const VisionConfig& config = {});
  Perception(const Perception&) = delete;
  Perception& operator=(const Perception&) = delete;

  /// Processes one frame; reads `clock` once at the end for the latency. Never throws; a frame
  /// that is not 8-bit BGR of the calibrated size gives kInvalidArgument, a frozen camera
  /// kUnavailable and out-of-sync eyes kInvalidArgument (see frame_check.h): such a frame
  /// leaves the tracking state untouched and produces no output.
  Result<PerceptionOutput> step(const StereoFrame& frame, const Clock& clock);
  /// Same, with the output time given (e.g. by a lock-step runner that models processing).
  Result<PerceptionOutput> step(const StereoFrame& frame, Timestamp output_stamp);

  /// The paper's manual initialisation: a box around each marker in each eye (by MarkerId).
  void initialise_from_rois(const std::array<cv::Rect, kMarkerCount>& left_rois,
                            const std::array<cv::Rect, kMarkerCount>& right_rois);
  /// Forgets all tracking state.
  void reset();

  const StereoRig& rig() const { return *rig_; }
  const NeedleModel& model() const { return *model_; }
  const VisionConfig& config() const { return config_; }
  const FrameCheck& frame_check() const { return frame_check_; }

 private:
  Result<PerceptionOutput> process(const StereoFrame& frame, const Clock* clock,
                                   Timestamp output_stamp);

  // Heap-held so that the references the stages keep stay valid if Perception is moved into
  // a container by its owner.
  std::unique_ptr<StereoRig> rig_;
  std::unique_ptr<NeedleModel> model_;
  VisionConfig config_;
  std::unique_ptr<Triangulator> triangulator_;
  std::unique_ptr<MarkerTracker> tracker_;
  std::unique_ptr<NeedleEstimator> estimator_;
  FrameCheck frame_check_;
};

}  // namespace needlepick
