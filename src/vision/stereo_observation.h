// The 2D result of marker tracking for one stereo pair: where each identified marker is in
// each eye ("2D obs").
#pragma once

#include <array>
#include <cstddef>
#include <opencv2/core/types.hpp>

#include "vision/needle_model.h"

namespace needlepick {

/// One marker in one eye.
struct MarkerObservation {
  bool found = false;
  /// Centroid in the eye's distorted image. Unit: px. Zero when not found.
  cv::Point2d p_px{0.0, 0.0};
  /// Unit: px².
  double area_px = 0.0;
  /// Detection confidence in [0, 1] (greenness and agreement with the prediction).
  double confidence = 0.0;
  /// Length of the band along its axis (MarkerBlob::length_px). Unit: px.
  double length_px = 0.0;
  /// Unit direction of the band in the image (MarkerBlob::axis; sign arbitrary).
  cv::Point2d axis{1.0, 0.0};
  /// The band looked partly hidden in this eye (clearly shorter than in the other one and than
  /// this eye saw it lately): p_px is the visible part's centroid, the pair is not triangulated,
  /// and the image fit trusts it across the band only (see marker_tracker.h).
  bool truncated = false;
};

/// One marker in both eyes.
struct StereoMarkerObservation {
  MarkerObservation left;
  MarkerObservation right;
  /// Found in both eyes and the pair satisfies the epipolar constraint.
  bool stereo = false;
  /// Symmetric epipolar distance of the pair. Unit: px.
  double epipolar_error_px = 0.0;
  /// Confidence of the stereo pair in [0, 1].
  double confidence = 0.0;
};

/// How the tracker searched this frame.
enum class TrackerMode {
  kIdle,         // manual initialisation requested and no ROI given yet
  kTracking,     // predicted windows only
  kFullSearch,   // whole images (automatic initialisation or recovery)
  kWindowSearch  // other windows: ROIs, manual recovery, one-eye tracks (SearchMode says which)
};

/// The search strategy the tracker chose for this frame (see marker_tracker.h).
enum class SearchMode {
  kNone,              // manual initialisation requested and no ROI given yet
  kRois,              // the user's boxes (manual initialisation)
  kPredictedWindows,  // each track's predicted window; lost markers in re-acquisition windows
  kGrownWindows,      // manual mode: lost markers in the largest window around their last place
  kOneEyeWindows,     // every marker hidden in some eye: one-eye tracks followed in their windows
  kWholeImages        // whole images, identities from the needle geometry and memory
};

/// The coarser TrackerMode that a search strategy reports.
constexpr TrackerMode tracker_mode(SearchMode search) {
  switch (search) {
    case SearchMode::kNone:
      return TrackerMode::kIdle;
    case SearchMode::kPredictedWindows:
      return TrackerMode::kTracking;
    case SearchMode::kWholeImages:
      return TrackerMode::kFullSearch;
    case SearchMode::kRois:
    case SearchMode::kGrownWindows:
    case SearchMode::kOneEyeWindows:
      return TrackerMode::kWindowSearch;
  }
  return TrackerMode::kIdle;
}

struct StereoObservation {
  /// Indexed by MarkerId.
  std::array<StereoMarkerObservation, kMarkerCount> markers{};
  TrackerMode mode = TrackerMode::kIdle;
  /// The strategy behind `mode`.
  SearchMode search = SearchMode::kNone;
  /// Markers with `stereo` set.
  std::size_t stereo_count = 0;
  /// Green blobs the detector returned in each eye this frame.
  std::size_t candidates_left = 0;
  std::size_t candidates_right = 0;
};

}  // namespace needlepick
