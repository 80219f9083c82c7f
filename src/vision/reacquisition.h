// Search windows for lost markers: around where the rigid needle puts them. The last frame that
// saw all three markers is moved by the smallest rigid motion that takes its markers still
// tracked in both eyes to where their tracks predict them now, and each lost marker is
// projected into each eye that lost it. A reappearing marker is so recovered on the next frame
// without searching whole images (which costs 5–10x a windowed frame at 1080p).
#pragma once

#include <array>
#include <opencv2/core/types.hpp>

#include "core/frames.h"
#include "vision/marker_track.h"
#include "vision/needle_model.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"

namespace needlepick {

/// Tracks indexed [eye][marker] (Eye, MarkerId).
using EyeTracks = std::array<std::array<MarkerTrack, kMarkerCount>, 2>;

class Reacquisition {
 public:
  /// Keeps references to `rig` and `triangulator` (its stateless functions only), which must
  /// outlive it. `half_px`: half-size of a window (reacquire_half_px). Unit: px.
  Reacquisition(const StereoRig& rig, const Triangulator& triangulator, double half_px);

  /// Plans this frame's windows for the markers lost in some eye of `tracks`, from the last
  /// triple `triple_E` (frame E, m); `have_triple` false: none. Returns false (with no usable
  /// plan) when no marker is alive in both eyes, or a lost marker's window would be off the
  /// image or not finite.
  bool plan(const EyeTracks& tracks, bool have_triple,
            const std::array<Vector3, kMarkerCount>& triple_E, cv::Size image_size);
  /// No windows this frame.
  void clear();

  /// The window of `marker` in `eye` (empty: none this frame).
  const cv::Rect& window(std::size_t eye, std::size_t marker) const {
    return windows_[eye][marker];
  }
  bool active(std::size_t eye, std::size_t marker) const { return !windows_[eye][marker].empty(); }
  /// Its centre, the marker's predicted image position. Unit: px.
  const cv::Point2d& centre_px(std::size_t eye, std::size_t marker) const {
    return centres_px_[eye][marker];
  }
  double half_px() const { return half_px_; }

 private:
  const StereoRig& rig_;
  const Triangulator& triangulator_;
  double half_px_;
  std::array<std::array<cv::Rect, kMarkerCount>, 2> windows_{};
  std::array<std::array<cv::Point2d, kMarkerCount>, 2> centres_px_{};
};

}  // namespace needlepick
