// Configuration of the stereo marker tracker (marker_tracker.h) and of its parts: the per-eye
// track (marker_track.h), the stereo matcher, the identifier and the re-acquisition windows.
#pragma once

#include <string>

namespace needlepick {

struct MarkerTrackerConfig {
  /// "automatic" or "manual" (see marker_tracker.h). Default "automatic".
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
  /// taken as partly hidden there and not triangulated (see marker_tracker.h); 0 disables.
  /// The lengths of whole bands agree within ~5 %. In [0, 1]. Default 0.9.
  double truncation_length_ratio = 0.9;
  /// Frame period assumed when stamps do not increase. Unit: s. Default 0.04.
  double nominal_frame_period_s = 0.04;
};

/// Throws std::invalid_argument naming the first bad field.
void validate(const MarkerTrackerConfig& config);

}  // namespace needlepick
