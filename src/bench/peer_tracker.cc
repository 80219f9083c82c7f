#include "bench/peer_tracker.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

namespace needlepick::bench {

cv::Ptr<cv::Tracker> make_peer_tracker(const std::string& name) {
  if (name == "csrt") return cv::TrackerCSRT::create();
  if (name == "kcf") return cv::TrackerKCF::create();
  throw std::invalid_argument("peers: unknown tracker '" + name + "'");
}

cv::Point2d box_centre(const cv::Rect& box) {
  return {box.x + 0.5 * (box.width - 1), box.y + 0.5 * (box.height - 1)};
}

PeerTracker::PeerTracker(std::string name, const StereoRig& rig, const NeedleModel& model,
                         const VisionConfig& config)
    : name_(std::move(name)),
      triangulator_(rig, config.triangulator),
      estimator_(model, config.estimator) {}

void PeerTracker::initialise(const cv::Mat& left, const cv::Mat& right, const Boxes& boxes) {
  for (std::size_t eye = 0; eye < 2; ++eye) {
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      trackers_[eye][i] = make_peer_tracker(name_);
      trackers_[eye][i]->init(eye == 0 ? left : right, boxes[eye][i]);
      boxes_[eye][i] = boxes[eye][i];
    }
  }
}

void PeerTracker::step(const cv::Mat& left, const cv::Mat& right, Timestamp stamp,
                       Markers3d& markers_E, NeedleEstimate& needle) {
  StereoObservation obs;
  obs.mode = TrackerMode::kTracking;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    StereoMarkerObservation& o = obs.markers[i];
    std::array<MarkerObservation*, 2> sides{&o.left, &o.right};
    for (std::size_t eye = 0; eye < 2; ++eye) {
      cv::Rect box = boxes_[eye][i];
      const bool ok = trackers_[eye][i]->update(eye == 0 ? left : right, box);
      if (ok) boxes_[eye][i] = box;
      sides[eye]->found = ok;
      sides[eye]->p_px = ok ? box_centre(box) : cv::Point2d(0.0, 0.0);
      sides[eye]->area_px = ok ? box.area() : 0.0;
      // The OpenCV trackers expose no score; the triangulator's gates judge the pair.
      sides[eye]->confidence = ok ? 1.0 : 0.0;
    }
    o.stereo = o.left.found && o.right.found;
    o.confidence = o.stereo ? 1.0 : 0.0;
    if (o.stereo) ++obs.stereo_count;
  }
  markers_E = triangulator_.triangulate_markers(obs, stamp);
  needle = estimator_.update(markers_E, stamp);
}

PeerTracker::Boxes initial_boxes(const StereoRig& rig, const NeedleModel& model,
                                 const sim_world::RenderTruth& truth, double min_side_px_at_640) {
  const double scale = static_cast<double>(rig.image_size().width) / 640.0;
  const int min_side_px = static_cast<int>(std::lround(min_side_px_at_640 * scale));
  const double half_band = 0.5 * model.config().marker_band_length_m / model.config().arc_length_m;
  PeerTracker::Boxes boxes{};
  for (Eye eye : {Eye::kLeft, Eye::kRight}) {
    for (MarkerId id : kAllMarkers) {
      const double s0 = model.config().marker_arc_fractions[index_of(id)];
      double x_min = 1e9, x_max = -1e9, y_min = 1e9, y_max = -1e9;
      constexpr int kSamples = 9;
      for (int k = 0; k < kSamples; ++k) {
        const double s = s0 - half_band + 2.0 * half_band * k / (kSamples - 1);
        const Vector3 p_E = needle_point(truth.X_EN, model, s);
        const cv::Point2d px = rig.project(eye, p_E);
        const double r_px = 0.5 * model.config().wire_diameter_m * rig.K(eye)(0, 0) /
                            std::max(rig.depth_m(eye, p_E), 1e-3);
        x_min = std::min(x_min, px.x - r_px);
        x_max = std::max(x_max, px.x + r_px);
        y_min = std::min(y_min, px.y - r_px);
        y_max = std::max(y_max, px.y + r_px);
      }
      const cv::Point2d centre = truth.eye(eye).marker_px[index_of(id)];
      const int w = std::max(min_side_px, static_cast<int>(std::ceil(x_max - x_min)) + 2);
      const int h = std::max(min_side_px, static_cast<int>(std::ceil(y_max - y_min)) + 2);
      // Centred on the true marker centre under box_centre's convention.
      const int x0 = static_cast<int>(std::lround(centre.x - 0.5 * (w - 1)));
      const int y0 = static_cast<int>(std::lround(centre.y - 0.5 * (h - 1)));
      boxes[static_cast<std::size_t>(eye)][index_of(id)] = cv::Rect(x0, y0, w, h);
    }
  }
  return boxes;
}

double default_peer_box_px(const std::string& peer) { return peer == "kcf" ? 48.0 : 8.0; }

}  // namespace needlepick::bench
