// An OpenCV peer of our tracker in the tracking benchmark (tracking_bench.h): one
// single-object tracker (CSRT or KCF) per marker per eye, initialised on ground-truth boxes,
// its box centres triangulated and fitted exactly as our pipeline does (same Triangulator
// gates, same NeedleEstimator).
#pragma once

#include <array>
#include <opencv2/core.hpp>
#include <opencv2/tracking.hpp>
#include <string>

#include "core/time.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "vision/needle_estimator.h"
#include "vision/needle_model.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"
#include "vision/vision_config.h"

namespace needlepick::bench {

/// OpenCV trackers the benchmark can run beside ours.
inline constexpr const char* kPeerNames[] = {"csrt", "kcf"};

/// A new OpenCV tracker by name (one of kPeerNames). Throws std::invalid_argument naming
/// "peers" for another name.
cv::Ptr<cv::Tracker> make_peer_tracker(const std::string& name);

/// The centre of an integer box in OpenCV's pixel convention (pixel centres at integers).
cv::Point2d box_centre(const cv::Rect& box);

/// One OpenCV peer: six trackers (three markers, two eyes) and our triangulation and fit.
class PeerTracker {
 public:
  using Boxes = std::array<std::array<cv::Rect, kMarkerCount>, 2>;  // [eye][marker]

  PeerTracker(std::string name, const StereoRig& rig, const NeedleModel& model,
              const VisionConfig& config);

  const std::string& name() const { return name_; }

  /// (Re)creates every tracker on the first frame pair with its box.
  void initialise(const cv::Mat& left, const cv::Mat& right, const Boxes& boxes);

  /// Tracks one frame pair: the markers in E and the needle estimate fitted to them.
  void step(const cv::Mat& left, const cv::Mat& right, Timestamp stamp, Markers3d& markers_E,
            NeedleEstimate& needle);

 private:
  std::string name_;
  Triangulator triangulator_;
  NeedleEstimator estimator_;
  std::array<std::array<cv::Ptr<cv::Tracker>, kMarkerCount>, 2> trackers_;
  Boxes boxes_{};
};

/// The initial box of a peer tracker: the projected marker band (its centreline sampled along
/// the arc, grown by the wire's projected radius and 1 px each side), centred on the true marker
/// centre, with each side at least `min_side_px_at_640` (scaled with the image width) so that
/// a correlation filter gets the context it needs around a 13 x 5 px band.
PeerTracker::Boxes initial_boxes(const StereoRig& rig, const NeedleModel& model,
                                 const sim_world::RenderTruth& truth, double min_side_px_at_640);

/// The default smallest side of a peer's initial box at 640 px width. From a sweep over
/// 8–64 px on the default sequence (docs/tracking.md): CSRT hardly depends on it (its own
/// padding supplies the context), so it gets the tight band box the protocol names; KCF reports
/// failure within a few frames below about 48 px and gets that. Unit: px.
double default_peer_box_px(const std::string& peer);

}  // namespace needlepick::bench
