// Stereo tracking-by-detection of the three needle markers.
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
#include <opencv2/video/tracking.hpp>
#include <string>
#include <vector>

#include "core/time.h"
#include "vision/marker_detector.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"

namespace needlepick {

struct MarkerTrackerConfig {
  /// "automatic" or "manual" (see the file comment). Default "automatic".
  std::string initialisation = "automatic";
  /// Added to a marker's predicted extent on each side of its search window. Unit: px.
  /// Default 10.
  double window_margin_px = 10.0;
  /// The window also grows by this many predicted position standard deviations. Default 4.
  double window_sigma_scale = 4.0;
  /// Largest half-size of a search window. Unit: px. Default 120.
  double max_window_half_px = 120.0;
  /// A marker unseen for more than this many consecutive frames is lost. Default 2.
  int max_coast_frames = 2;
  /// Standard deviation of the image-plane acceleration (Kalman process noise). Unit: px/s².
  /// Default 3000.
  double acceleration_noise_px_s2 = 3000.0;
  /// Standard deviation of a centroid measurement. Unit: px. Default 0.5.
  double measurement_noise_px = 0.5;
  /// Initial velocity uncertainty of a new track. Unit: px/s. Default 500.
  double initial_velocity_std_px_s = 500.0;
  /// A detection farther than max(gate_px, window_sigma_scale·σ) from the prediction is not
  /// associated with the track. Unit: px. Default 15.
  double gate_px = 15.0;
  /// Largest symmetric epipolar distance of a left/right pair. Unit: px. Default 2.0.
  double epipolar_tolerance_px = 2.0;
  /// Largest difference between a triangulated inter-marker distance and the model's.
  /// Unit: m. Default 0.0015.
  double distance_tolerance_m = 0.0015;
  /// A marker's last 3D position resolves the identities of a two-marker frame for this long.
  /// Unit: s. Default 3 (long enough to re-identify the needle after a one-second occlusion
  /// or camera outage while the jaws hide a third marker; the distance gate below keeps it
  /// from naming a needle that moved away).
  double identity_memory_s = 3.0;
  /// ... but only when the marker is within this distance of it. Unit: m. Default 0.01.
  double identity_memory_gate_m = 0.01;
  /// Half-size of the window in which a lost marker is re-acquired around its rigid
  /// prediction. Unit: px. Default 60.
  double reacquire_half_px = 60.0;
  /// While a marker stays lost, whole images are searched on every this many frames (1: every
  /// frame, the old behaviour). Default 5.
  int full_search_every_frames = 5;
  /// A band whose length in one eye is below this fraction of its length in the other eye is
  /// taken as partly hidden there and not triangulated (see the file comment); 0 disables.
  /// The lengths of whole bands agree within ~5 %. In [0, 1]. Default 0.9.
  double truncation_length_ratio = 0.9;
  /// Frame period assumed when stamps do not increase. Unit: s. Default 0.04.
  double nominal_frame_period_s = 0.04;
};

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
  struct Track {
    cv::KalmanFilter kf;
    bool initialised = false;  // has a state (alive or lost)
    bool alive = false;
    int missed = 0;
    double half_extent_px = 6.0;
    /// Frames since the track was (re)started on a blob.
    int age_frames = 0;
    /// The band's recent length when whole (0: not known yet). Unit: px.
    double whole_length_px = 0.0;
    cv::Point2d predicted{0.0, 0.0};
    double sigma_px = 0.0;
    /// A lost track's re-acquisition window for this frame (empty: none).
    cv::Rect reacquire;
    cv::Point2d reacquire_centre{0.0, 0.0};
  };
  struct IdentityMemory {
    bool valid = false;
    Vector3 p_E = Vector3::Zero();
    Timestamp stamp{0};
  };
  struct PairCandidate {
    int left = -1;
    int right = -1;
    double epipolar_px = 0.0;
    Vector3 p_E = Vector3::Zero();
  };
  /// Result of associating blobs with identities in one frame.
  struct Assignment {
    std::array<int, kMarkerCount> left{-1, -1, -1};
    std::array<int, kMarkerCount> right{-1, -1, -1};
    std::array<double, kMarkerCount> innovation_left{};
    std::array<double, kMarkerCount> innovation_right{};
  };

  /// Some marker was triangulated no longer than `seconds` ago.
  bool stereo_seen_within(double seconds) const;
  /// `one_eye_only`: no stereo pair is left; succeed with any marker seen by one eye (its live
  /// track only, no re-acquisition).
  bool track_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                        StereoObservation& out, bool one_eye_only = false);
  /// Detects in whole images and names markers by geometry (and identity memory); returns how
  /// many were named in both eyes. Touches no track.
  std::size_t search_whole_images(const cv::Mat& left, const cv::Mat& right, Assignment& best);
  void drop_inconsistent_tracks(const StereoObservation& out);
  bool roi_search(const cv::Mat& left, const cv::Mat& right, StereoObservation& out);
  /// `skip`: a marker left out (kMarkerCount: none).
  void associate_in_windows(int eye, std::array<int, kMarkerCount>& chosen,
                            std::array<double, kMarkerCount>& innovation,
                            std::size_t skip = kMarkerCount);
  /// Fills `out` from `assignment`, checks epipolar and 3D consistency; returns false when the
  /// 3D geometry contradicts the model.
  bool build_observation(const Assignment& assignment, bool check_geometry, StereoObservation& out);
  /// Flags the eye in which the band is partly hidden; returns false when the pair must not be
  /// triangulated for that reason.
  bool pair_is_whole(std::size_t marker, const MarkerBlob& left, const MarkerBlob& right,
                     StereoMarkerObservation& o);
  void update_tracks(const Assignment& assignment, bool reinitialise);
  void predict_all(double dt);
  /// Sets each lost track's re-acquisition window; returns false when a lost marker has none.
  bool plan_reacquisition(cv::Size image_size);
  cv::Rect window_of(const Track& track, bool manual) const;
  void init_track(Track& track, const MarkerBlob& blob);
  double model_distance(std::size_t a, std::size_t b) const;

  const StereoRig& rig_;
  const NeedleModel& model_;
  const Triangulator& triangulator_;
  MarkerTrackerConfig config_;
  bool manual_ = false;
  MarkerDetector detector_;
  std::array<std::array<Track, kMarkerCount>, 2> tracks_;  // [eye][marker]
  std::array<IdentityMemory, kMarkerCount> memory_;
  /// The markers of the last frame where all three were triangulated.
  bool have_triple_ = false;
  std::array<Vector3, kMarkerCount> last_triple_E_{};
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
  std::array<std::vector<cv::Point2d>, 2> px_;
  std::array<std::vector<cv::Point2d>, 2> undistorted_;
  std::vector<cv::Rect> windows_;
  std::vector<PairCandidate> pairs_;
  std::vector<cv::Point2d> pair_left_, pair_right_;
  std::vector<TriangulatedPoint> pair_points_;
  cv::Mat measurement_;
};

}  // namespace needlepick
