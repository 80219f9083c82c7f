// Stereo tracking-by-detection of the three needle markers.
//
// The parts: MarkerTrack (one marker in one eye), StereoMatcher (epipolar pairing and the partly
// hidden band test), MarkerIdentifier (names from geometry and memory) and Reacquisition
// (windows for lost markers). Each frame the tracker chooses one SearchMode, reported in the
// observation.
//
// Automatic mode: a full-image search initialises; afterwards each marker in each eye is
// predicted by a constant-velocity Kalman filter (cv::KalmanFilter) and detected only inside its
// predicted window. Identities come from the needle geometry: candidate left/right pairs are
// matched by the epipolar constraint, triangulated, and the triple (or pair) whose pairwise
// distances match the model's tip–middle, middle–tail and tip–tail distances wins; the model's
// unequal gaps make tip and tail distinguishable. A frame with one marker hidden keeps the other
// two identities (coasting tracks in tracking mode; 3D continuity with the last positions in a
// full search). A lost marker is looked for in a re-acquisition window around where the rigid
// needle puts it: the last frame that saw all three markers, moved by the smallest rigid motion
// that takes its visible markers to where they are predicted now, projected into each eye. So a
// reappearing marker is recovered on the next frame without searching whole images (which costs
// 5–10x a windowed frame at 1080p). Whole images are searched when nothing is tracked, when no
// prediction exists, when the windowed result is geometrically inconsistent, and every
// `full_search_every_frames` frames while a marker stays lost (in case the prediction is off).
// With every marker hidden in at least one eye (the instrument between the eyes' lines of
// sight), no pair can be triangulated and the whole images name nothing: the markers still seen
// by one eye are then followed in their own windows, keeping their identities, so the needle
// estimator keeps their rays; the whole images are searched every such frame.
//
// A band partly hidden by the instrument in one eye has its centroid moved along the band by
// half the hidden length; at this baseline one pixel of disparity is ~2.3 mm of depth at 80 mm,
// so such a pair would triangulate millimetres off. A band clearly shorter in one eye than in
// the other, and than that eye saw it lately (a band pointing almost at the camera is
// foreshortened differently in the two eyes, but not suddenly), is therefore not paired: both eyes'
// observations are reported (the shorter one flagged `truncated`) for the needle estimator's image
// fit, which trusts such a centroid only across the band, but nothing is triangulated from them.
//
// Manual mode (the paper's procedure): tracking starts from user ROIs, identities are the ROI
// labels, and lost markers are searched in windows grown around their last position, never in
// the whole image.
#pragma once

#include <array>
#include <vector>

#include "core/time.h"
#include "vision/marker_detector.h"
#include "vision/marker_identifier.h"
#include "vision/marker_track.h"
#include "vision/marker_tracker_config.h"
#include "vision/needle_model.h"
#include "vision/reacquisition.h"
#include "vision/stereo_matcher.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"

namespace needlepick {

class MarkerTracker {
 public:
  /// Keeps references to `rig`, `model` and `triangulator` (used only for its stateless
  /// functions), which must outlive the tracker. Throws std::invalid_argument on a bad config.
  MarkerTracker(const StereoRig& rig, const NeedleModel& model, const Triangulator& triangulator,
                const MarkerDetectorConfig& detector_config = {},
                const MarkerTrackerConfig& config = {});

  const MarkerTrackerConfig& config() const { return config_; }

  /// Processes one synchronised pair of 8-bit BGR images taken at `stamp`; `out` is overwritten.
  void step(const cv::Mat& left, const cv::Mat& right, Timestamp stamp, StereoObservation& out);

  /// Manual initialisation: a box around each marker (indexed by MarkerId) in each eye. The
  /// next step searches only these boxes. Works in either mode.
  void initialise_from_rois(const std::array<cv::Rect, kMarkerCount>& left_rois,
                            const std::array<cv::Rect, kMarkerCount>& right_rois);
  /// Forgets all tracks and identities.
  void reset();

 private:
  /// This frame's whole-image search: its naming of blobs_ while `current`.
  struct WholeSearch {
    MarkerAssignment assignment;
    std::size_t named = 0;
    bool current = false;
  };

  SearchMode step_manual(const cv::Mat& left, const cv::Mat& right, StereoObservation& out);
  SearchMode step_automatic(const cv::Mat& left, const cv::Mat& right, StereoObservation& out);
  /// `one_eye_only`: no stereo pair is left; succeed with any marker seen by one eye (its live
  /// track only, no re-acquisition).
  bool track_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                        StereoObservation& out, bool one_eye_only = false);
  void detect_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                         MarkerAssignment& assignment);
  /// Drops the least expected marker until the rest agree with the model; returns whether they do.
  bool drop_least_expected(MarkerAssignment& assignment, StereoObservation& out);
  /// Nothing paired: re-associates the eye of the youngest one-eye track without it (see .cc).
  bool retry_without_youngest(MarkerAssignment& assignment, StereoObservation& out);
  /// Detects in whole images and names markers by geometry (and identity memory); returns how
  /// many were named in both eyes. Touches no track.
  std::size_t search_whole_images(const cv::Mat& left, const cv::Mat& right, WholeSearch& whole);
  void drop_inconsistent_tracks(const StereoObservation& out);
  void roi_search(const cv::Mat& left, const cv::Mat& right, StereoObservation& out);
  /// `skip`: a marker left out (kMarkerCount: none).
  void associate_in_windows(std::size_t eye, std::array<int, kMarkerCount>& chosen,
                            std::array<double, kMarkerCount>& innovation,
                            std::size_t skip = kMarkerCount) const;
  /// Fills `out` from `assignment`, checks epipolar and 3D consistency; returns false when the
  /// 3D geometry contradicts the model.
  bool build_observation(const MarkerAssignment& assignment, bool check_geometry,
                         StereoObservation& out);
  /// Fills one marker's per-eye observations from the assigned blobs.
  void observe_in_eyes(std::size_t marker, const MarkerAssignment& assignment,
                       StereoMarkerObservation& o) const;
  /// Flags the eye in which the band is partly hidden; returns false when the pair must not be
  /// triangulated for that reason.
  bool pair_is_whole(std::size_t marker, const MarkerBlob& left, const MarkerBlob& right,
                     StereoMarkerObservation& o);
  void update_tracks(const MarkerAssignment& assignment, bool reinitialise);

  MarkerTrackerConfig config_;
  bool manual_ = false;
  MarkerDetector detector_;
  StereoMatcher matcher_;
  MarkerIdentifier identifier_;
  Reacquisition reacquisition_;
  EyeTracks tracks_;  // [eye][marker]
  int frames_with_lost_ = 0;
  // Consecutive frames each marker was tracked in both eyes without a valid stereo pair.
  std::array<int, kMarkerCount> unpaired_frames_{};
  /// [eye][marker]: flagged partly hidden in this frame's observation.
  std::array<std::array<bool, kMarkerCount>, 2> truncated_now_{};
  bool have_stamp_ = false;
  Timestamp last_stamp_{0};
  Timestamp stamp_{0};
  bool rois_pending_ = false;
  std::array<std::array<cv::Rect, kMarkerCount>, 2> rois_;

  // Per-frame buffers, reused.
  std::array<std::vector<MarkerBlob>, 2> blobs_;
  std::vector<cv::Rect> windows_;
  std::vector<PairCandidate> pairs_;
  std::vector<cv::Point2d> pair_left_, pair_right_;
  std::vector<MatchedPair> matched_;
};

}  // namespace needlepick
