#include "app/bench_tracking.h"

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <limits>
#include <opencv2/tracking.hpp>
#include <ostream>
#include <random>
#include <stdexcept>

#include "app/data_paths.h"
#include "core/frames.h"
#include "core/statistics.h"
#include "core/time.h"
#include "firmware_sim/world/assistant_motion.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "kinematics/psm_kinematics_config.h"
#include "kinematics/psm_model.h"
#include "vision/needle_estimator.h"
#include "vision/needle_model.h"
#include "vision/perception.h"
#include "vision/stereo_rig.h"
#include "vision/triangulator.h"
#include "vision/vision_config.h"

namespace needlepick::app {
namespace {

using sim_world::RenderTruth;
using SteadyTime = std::chrono::steady_clock;

constexpr double kPi = 3.14159265358979323846;
constexpr double kFrameRateHz = 25.0;
const Duration kFramePeriod = std::chrono::milliseconds(40);

// Ground-truth thresholds of the evaluation. A marker counts as hidden when less than half of
// its band is visible in either eye: then no method can be expected to find its centroid, and
// any "detection" is either a guess or the occluder. A found marker is "correct" within 2 mm,
// well beyond every method's noise at 80 mm but below the 9.1 mm spacing of the markers, so a
// tracker stuck on the instrument or on a neighbouring band is never counted as recovered.
constexpr double kHiddenBelowVisibility = 0.5;
constexpr double kPartlyHiddenBelowVisibility = 0.95;
constexpr double kCorrectWithin_m = 0.002;

double seconds_between(SteadyTime::time_point a, SteadyTime::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// ---------------------------------------------------------------------------------------------
// Statistics.

/// {"count","mean","median","p95","p99","max"} of `v` times `scale` (null when empty: nlohmann
/// writes NaN as null, which says "no data" rather than inventing a number).
nlohmann::json summary(const std::vector<double>& v, double scale) {
  const auto scaled = [&](double x) { return x * scale; };
  return {{"count", v.size()},
          {"mean", scaled(mean_of(v))},
          {"median", scaled(percentile(v, 0.5))},
          {"p95", scaled(percentile(v, 0.95))},
          {"p99", scaled(percentile(v, 0.99))},
          {"max", scaled(v.empty() ? std::numeric_limits<double>::quiet_NaN()
                                   : *std::max_element(v.begin(), v.end()))}};
}

double fraction(std::size_t n, std::size_t of) {
  return of == 0 ? std::numeric_limits<double>::quiet_NaN()
                 : static_cast<double>(n) / static_cast<double>(of);
}

// ---------------------------------------------------------------------------------------------
// Ground truth of one frame, as the evaluation needs it.

struct FrameTruth {
  std::int64_t index = 0;
  std::array<Vector3, kMarkerCount> p_E_markers{};
  Pose X_EN = Pose::Identity();
  std::array<bool, kMarkerCount> hidden{};
  std::array<bool, kMarkerCount> partly_hidden{};
  bool any_hidden = false;
};

FrameTruth frame_truth(const RenderTruth& truth) {
  FrameTruth t;
  t.index = truth.frame_index;
  t.p_E_markers = truth.p_E_markers;
  t.X_EN = truth.X_EN;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const double visibility = std::min(truth.eye(Eye::kLeft).marker_visibility[i],
                                       truth.eye(Eye::kRight).marker_visibility[i]);
    t.hidden[i] = !truth.needle_present || visibility < kHiddenBelowVisibility;
    t.partly_hidden[i] = !t.hidden[i] && visibility < kPartlyHiddenBelowVisibility;
    t.any_hidden = t.any_hidden || t.hidden[i];
  }
  return t;
}

// ---------------------------------------------------------------------------------------------
// Scoring of one method against the truth.

/// Frames from a reappearance to the first correct detection; reappearances that end hidden
/// again, or with the sequence, before any correct detection count as not recovered.
class RecoveryCounter {
 public:
  void add(std::int64_t frame, bool hidden, bool correct) {
    if (hidden) {
      if (pending_from_ >= 0) ++not_recovered_;
      pending_from_ = -1;
      was_hidden_ = true;
      return;
    }
    if (was_hidden_) pending_from_ = frame;
    was_hidden_ = false;
    if (pending_from_ >= 0 && correct) {
      frames_.push_back(static_cast<double>(frame - pending_from_));
      pending_from_ = -1;
    }
  }
  nlohmann::json report() const {
    const std::size_t unfinished = not_recovered_ + (pending_from_ >= 0 ? 1 : 0);
    const auto within_2 = static_cast<std::size_t>(
        std::count_if(frames_.begin(), frames_.end(), [](double f) { return f <= 2.0; }));
    nlohmann::json j = summary(frames_, 1.0);
    j["events"] = frames_.size() + unfinished;
    j["not_recovered"] = unfinished;
    j["within_2_frames"] = within_2;
    return j;
  }

 private:
  bool was_hidden_ = false;
  std::int64_t pending_from_ = -1;
  std::size_t not_recovered_ = 0;
  std::vector<double> frames_;
};

class MethodScore {
 public:
  /// `model`: gives the markers' positions implied by a needle pose ("fully tracked" frames).
  void add(const FrameTruth& truth, const NeedleModel& model, const Markers3d& markers,
           const NeedleEstimate& needle, double work_s) {
    ++frames_;
    work_s_.push_back(work_s);
    (truth.any_hidden ? work_occluded_s_ : work_clear_s_).push_back(work_s);
    bool all_valid = true, all_correct = true;
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      PerMarker& pm = per_marker_[i];
      const Marker3d& m = markers[i];
      bool correct = false;
      if (m.valid) {
        const double e = (m.p_E - truth.p_E_markers[i]).norm();
        errors_m_.push_back(e);
        pm.errors_m.push_back(e);
        ++pm.detected;
        correct = e <= kCorrectWithin_m;
        if (correct) {
          ++pm.correct;
        } else {
          ++wrong_;
        }
        if (truth.hidden[i]) ++pm.claimed_while_hidden;
      }
      all_valid = all_valid && m.valid;
      all_correct = all_correct && correct;
      pm.recovery.add(truth.index, truth.hidden[i], correct);
    }
    if (all_valid) ++detected_;
    if (all_correct) ++correct_;
    if (!truth.any_hidden) {
      ++unoccluded_frames_;
      if (all_valid) ++detected_unoccluded_;
    }
    all_recovery_.add(truth.index, truth.any_hidden, all_correct);
    const auto hidden =
        static_cast<std::size_t>(std::count(truth.hidden.begin(), truth.hidden.end(), true));
    ByHidden& bh = by_hidden_[hidden];
    ++bh.frames;
    if (all_valid) ++bh.all_found;
    if (needle.state != NeedleTrackState::kLost) ++bh.needle_tracked;

    switch (needle.state) {
      case NeedleTrackState::kTracked:
        ++needle_tracked_;
        break;
      case NeedleTrackState::kPartial:
        ++needle_partial_;
        break;
      case NeedleTrackState::kLost:
        break;
    }
    // Fully tracked: the output knows where all three markers are (measured, or implied by the
    // needle pose while some are hidden), each within kCorrectWithin_m of the truth.
    bool fully = needle.state != NeedleTrackState::kLost;
    for (std::size_t i = 0; i < kMarkerCount && fully; ++i) {
      const Vector3 p_E =
          markers[i].valid ? markers[i].p_E : Vector3(needle.X_EN * model.marker_N(kAllMarkers[i]));
      fully = (p_E - truth.p_E_markers[i]).norm() <= kCorrectWithin_m;
    }
    if (fully) {
      ++by_hidden_[hidden].fully_tracked;
      ++fully_tracked_;
      if (truth.any_hidden) ++fully_tracked_occluded_;
    }
    if (truth.any_hidden) ++occluded_frames_;
    if (needle.state != NeedleTrackState::kLost) {
      needle_position_m_.push_back((needle.X_EN.translation() - truth.X_EN.translation()).norm());
      const double c =
          std::clamp(needle.X_EN.linear().col(2).dot(truth.X_EN.linear().col(2)), -1.0, 1.0);
      needle_normal_rad_.push_back(std::acos(c));
      if (needle.state == NeedleTrackState::kTracked)
        needle_normal_tracked_rad_.push_back(std::acos(c));
    }
  }

  double pairs_per_s() const {
    double total = 0.0;
    for (double w : work_s_) total += w;
    return total > 0.0 ? static_cast<double>(frames_) / total : 0.0;
  }

  nlohmann::json report() const {
    const nlohmann::json errors = summary(errors_m_, 1e3);
    const nlohmann::json needle_position = summary(needle_position_m_, 1e3);
    const nlohmann::json needle_normal = summary(needle_normal_rad_, 180.0 / kPi);
    nlohmann::json markers = nlohmann::json::object();
    for (MarkerId id : kAllMarkers) {
      const PerMarker& pm = per_marker_[index_of(id)];
      markers[std::string(marker_name(id))] = {{"detected", pm.detected},
                                               {"correct", pm.correct},
                                               {"claimed_while_hidden", pm.claimed_while_hidden},
                                               {"error_mm", summary(pm.errors_m, 1e3)},
                                               {"recovery_frames", pm.recovery.report()}};
    }
    // Recovery over all marker reappearances, pooled.
    std::size_t events = 0, not_recovered = 0, within_2 = 0;
    double worst = 0.0, sum = 0.0;
    std::size_t recovered = 0;
    for (const PerMarker& pm : per_marker_) {
      const nlohmann::json r = pm.recovery.report();
      events += r["events"].get<std::size_t>();
      not_recovered += r["not_recovered"].get<std::size_t>();
      within_2 += r["within_2_frames"].get<std::size_t>();
      const auto n = r["count"].get<std::size_t>();
      if (n > 0) {
        recovered += n;
        sum += r["mean"].get<double>() * static_cast<double>(n);
        worst = std::max(worst, r["max"].get<double>());
      }
    }
    nlohmann::json by_hidden = nlohmann::json::array();
    for (const ByHidden& bh : by_hidden_) {
      by_hidden.push_back({{"frames", bh.frames},
                           {"all_markers_found", bh.all_found},
                           {"needle_tracked", bh.needle_tracked},
                           {"fully_tracked", bh.fully_tracked}});
    }
    const double nan = std::numeric_limits<double>::quiet_NaN();
    return {
        {"pairs_per_s", pairs_per_s()},
        {"detected_fraction", fraction(detected_, frames_)},
        {"correct_fraction", fraction(correct_, frames_)},
        {"detected_fraction_unoccluded", fraction(detected_unoccluded_, unoccluded_frames_)},
        {"marker_error_mm", errors},
        {"wrong_marker_detections", wrong_},
        {"needle_position_error_mm", needle_position},
        {"needle_normal_error_deg", needle_normal},
        {"needle_normal_error_deg_three_markers", summary(needle_normal_tracked_rad_, 180.0 / kPi)},
        {"needle_tracked_fraction", fraction(needle_tracked_ + needle_partial_, frames_)},
        {"fully_tracked_fraction", fraction(fully_tracked_, frames_)},
        {"fully_tracked_fraction_occluded", fraction(fully_tracked_occluded_, occluded_frames_)},
        {"needle_states",
         {{"tracked", needle_tracked_},
          {"partial", needle_partial_},
          {"lost", frames_ - needle_tracked_ - needle_partial_}}},
        {"latency_ms", summary(work_s_, 1e3)},
        {"latency_ms_clear_frames", summary(work_clear_s_, 1e3)},
        {"latency_ms_occluded_frames", summary(work_occluded_s_, 1e3)},
        {"recovery_frames",
         {{"events", events},
          {"recovered", recovered},
          {"not_recovered", not_recovered},
          {"within_2_frames", within_2},
          {"mean", recovered > 0 ? sum / static_cast<double>(recovered) : nan},
          {"max", recovered > 0 ? worst : nan}}},
        {"all_markers_recovery_frames", all_recovery_.report()},
        {"by_hidden_markers", by_hidden},
        {"markers", markers}};
  }

 private:
  struct PerMarker {
    std::size_t detected = 0;
    std::size_t correct = 0;
    std::size_t claimed_while_hidden = 0;
    std::vector<double> errors_m;
    RecoveryCounter recovery;
  };

  std::size_t frames_ = 0;
  std::size_t detected_ = 0;
  std::size_t correct_ = 0;
  std::size_t wrong_ = 0;
  std::size_t unoccluded_frames_ = 0;
  std::size_t detected_unoccluded_ = 0;
  std::size_t needle_tracked_ = 0;
  std::size_t needle_partial_ = 0;
  std::size_t fully_tracked_ = 0;
  std::size_t fully_tracked_occluded_ = 0;
  std::size_t occluded_frames_ = 0;
  std::vector<double> work_s_;
  std::vector<double> work_clear_s_;
  std::vector<double> work_occluded_s_;
  std::vector<double> errors_m_;
  std::vector<double> needle_position_m_;
  std::vector<double> needle_normal_rad_;
  std::vector<double> needle_normal_tracked_rad_;  // three-marker frames only
  std::array<PerMarker, kMarkerCount> per_marker_{};
  RecoveryCounter all_recovery_;
  // Indexed by the number of hidden markers in the frame.
  struct ByHidden {
    std::size_t frames = 0;
    std::size_t all_found = 0;
    std::size_t needle_tracked = 0;
    std::size_t fully_tracked = 0;
  };
  std::array<ByHidden, kMarkerCount + 1> by_hidden_{};
};

// ---------------------------------------------------------------------------------------------
// An OpenCV peer: one single-object tracker per marker per eye, box centres triangulated and
// fitted exactly as our pipeline does (same Triangulator gates, same NeedleEstimator).

cv::Ptr<cv::Tracker> make_peer_tracker(const std::string& name) {
  if (name == "csrt") return cv::TrackerCSRT::create();
  if (name == "kcf") return cv::TrackerKCF::create();
  throw std::invalid_argument("peers: unknown tracker '" + name + "'");
}

/// The centre of an integer box in OpenCV's pixel convention (pixel centres at integers).
cv::Point2d box_centre(const cv::Rect& box) {
  return {box.x + 0.5 * (box.width - 1), box.y + 0.5 * (box.height - 1)};
}

class PeerTracker {
 public:
  using Boxes = std::array<std::array<cv::Rect, kMarkerCount>, 2>;  // [eye][marker]

  PeerTracker(std::string name, const StereoRig& rig, const NeedleModel& model,
              const VisionConfig& config)
      : name_(std::move(name)),
        triangulator_(rig, config.triangulator),
        estimator_(model, config.estimator) {}

  const std::string& name() const { return name_; }

  void initialise(const cv::Mat& left, const cv::Mat& right, const Boxes& boxes) {
    for (std::size_t eye = 0; eye < 2; ++eye) {
      for (std::size_t i = 0; i < kMarkerCount; ++i) {
        trackers_[eye][i] = make_peer_tracker(name_);
        trackers_[eye][i]->init(eye == 0 ? left : right, boxes[eye][i]);
        boxes_[eye][i] = boxes[eye][i];
      }
    }
  }

  void step(const cv::Mat& left, const cv::Mat& right, Timestamp stamp, Markers3d& markers_E,
            NeedleEstimate& needle) {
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
                                 const RenderTruth& truth, double min_side_px_at_640) {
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

// ---------------------------------------------------------------------------------------------
// The occlusion script: where the PSM instrument is at each instant.
//
// Most of the time the instrument is parked beside the needle (40 mm to one side of it, 15 mm
// up, as a second tool waits in the field). Every 2–3 s it sweeps in from that side towards one
// of the markers (chosen at random), between the camera and the needle (15–30 mm in front of
// it), dwells over that marker for 0.3–1.0 s while drifting a few millimetres across it, and
// retreats the way it came. Coming from the side, it passes over the nearer markers on the way,
// so one or two markers are hidden at a time. The geometry follows the needle's current ground
// truth, so the episodes hit the markers wherever the assistant moves the needle. The
// instrument's joints come from the analytic PSM arm solution for the wrist point, so the shaft
// really runs through the RCM.

constexpr double kMoveS = 0.25;           // sweep in / retreat, each
constexpr double kParkLateral_m = 0.040;  // beside the needle
constexpr double kParkUp_m = 0.015;
constexpr double kParkDepth_m = 0.020;  // in front of the needle, towards the camera
constexpr double kDriftHalf_m = 0.0015;
// The tool's axis crosses the marker's line of sight this far before the end of the shaft, so
// that the 8 mm shaft itself (not the thinner wrist) covers the marker.
constexpr double kShaftBeyond_m = 0.006;

struct OcclusionEpisode {
  double t_start_s = 0.0;
  double dwell_s = 0.0;
  std::size_t target = 0;
  double depth_m = 0.0;
  double end_s() const { return t_start_s + 2.0 * kMoveS + dwell_s; }
};

class OcclusionScript {
 public:
  OcclusionScript(bool enabled, std::uint64_t seed, double duration_s) {
    std::mt19937_64 rng(seed ^ 0x6f63636c7564ULL);  // "occlud": independent of the scene's
    std::uniform_real_distribution<double> u(0.0, 1.0);
    side_ = u(rng) < 0.5 ? -1.0 : 1.0;
    if (!enabled) return;
    double t = 1.0 + u(rng);  // the first frames stay clear: the peers initialise on frame 0
    while (t < duration_s) {
      OcclusionEpisode e;
      e.t_start_s = t;
      e.dwell_s = 0.3 + 0.7 * u(rng);
      e.target = static_cast<std::size_t>(std::min(2.0, std::floor(3.0 * u(rng))));
      e.depth_m = 0.015 + 0.015 * u(rng);
      episodes_.push_back(e);
      t += 2.0 + u(rng);
    }
  }

  double side() const { return side_; }
  std::size_t episodes_started_before(double t_s) const {
    return static_cast<std::size_t>(
        std::count_if(episodes_.begin(), episodes_.end(),
                      [&](const OcclusionEpisode& e) { return e.t_start_s <= t_s; }));
  }

  /// The wrist point (end of the shaft) at time t, in E. `p_E_markers`: the true markers;
  /// `up_E`: the workspace's up direction in E; `p_E_rcm`: where the shaft enters.
  Vector3 wrist_E(double t_s, const std::array<Vector3, kMarkerCount>& p_E_markers,
                  const Vector3& up_E, const Vector3& p_E_rcm) const {
    const Vector3 centre = (p_E_markers[0] + p_E_markers[1] + p_E_markers[2]) / 3.0;
    const Vector3 view = centre.normalized();
    const Vector3 e_lat = view.cross(up_E).normalized();
    const Vector3 e_up = e_lat.cross(view);
    // (lateral, up, depth in front of the needle) of the tool's axis point.
    Vector3 park(side_ * kParkLateral_m, kParkUp_m, kParkDepth_m);
    Vector3 at = park;
    for (const OcclusionEpisode& e : episodes_) {
      if (t_s < e.t_start_s || t_s >= e.end_s()) continue;
      // The point on the target marker's line of sight at the episode's depth.
      const Vector3& p = p_E_markers[e.target];
      const Vector3 on_ray = p - e.depth_m * p.normalized();
      const Vector3 base = centre - e.depth_m * view;
      const double x = (on_ray - base).dot(e_lat);
      const double h = (on_ray - base).dot(e_up);
      const Vector3 in(x + side_ * kDriftHalf_m, h, e.depth_m);
      const Vector3 out(x - side_ * kDriftHalf_m, h, e.depth_m);
      const double tau = t_s - e.t_start_s;
      if (tau < kMoveS) {
        at = park + sim_world::min_jerk(tau / kMoveS) * (in - park);
      } else if (tau < kMoveS + e.dwell_s) {
        at = in + ((tau - kMoveS) / e.dwell_s) * (out - in);
      } else {
        at = out + sim_world::min_jerk((tau - kMoveS - e.dwell_s) / kMoveS) * (park - out);
      }
      break;
    }
    const Vector3 axis_point = centre - at.z() * view + at.x() * e_lat + at.y() * e_up;
    return axis_point + kShaftBeyond_m * (axis_point - p_E_rcm).normalized();
  }

  /// The episodes starting before `t_s`: start, dwell, target marker, depth in front.
  nlohmann::json schedule_json(double t_s) const {
    nlohmann::json list = nlohmann::json::array();
    for (const OcclusionEpisode& e : episodes_) {
      if (e.t_start_s >= t_s) continue;
      list.push_back({{"start_s", e.t_start_s},
                      {"dwell_s", e.dwell_s},
                      {"target", marker_name(kAllMarkers[e.target])},
                      {"depth_mm", e.depth_m * 1e3}});
    }
    return list;
  }

 private:
  double side_ = 1.0;
  std::vector<OcclusionEpisode> episodes_;
};

/// Joint positions that put the wrist point at p_R_wrist (branch "B", the one the real arm
/// uses), wrist straight. Returns false when that needs a joint out of its limits (then q is
/// clamped into them).
bool instrument_joints(const PsmModel& model, const Vector3& p_R_wrist, JointPositions& q) {
  q = JointPositions();
  for (const ArmSolution& arm : model.arm_solutions(p_R_wrist)) {
    if (arm.branch != "B") continue;
    q[0] = arm.outer_yaw_rad;
    q[1] = arm.outer_pitch_rad;
    q[2] = arm.insertion_m;
  }
  if (model.check_limits(q).is_ok()) return true;
  q = model.clamp_to_limits(q);
  return false;
}

/// One line of --frames-out: for each marker (tip, middle, tail) whether it is hidden, its
/// visibility in each eye, the measured error (null when not measured) and the error of the
/// position implied by the needle pose (null when lost); errors in mm.
nlohmann::json frame_record(const FrameTruth& ft, const RenderTruth& truth,
                            const NeedleModel& model, const PerceptionOutput& out) {
  nlohmann::json markers = nlohmann::json::array();
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const Marker3d& m = out.markers_E[i];
    const StereoMarkerObservation& o = out.observation.markers[i];
    nlohmann::json j = {
        {"hidden", ft.hidden[i]},
        {"visibility",
         {truth.eye(Eye::kLeft).marker_visibility[i], truth.eye(Eye::kRight).marker_visibility[i]}},
        {"found", {o.left.found, o.right.found}},
        {"truncated", {o.left.truncated, o.right.truncated}},
        {"length_px", {o.left.length_px, o.right.length_px}},
        {"measured_mm", nullptr},
        {"implied_mm", nullptr}};
    if (m.valid) j["measured_mm"] = (m.p_E - ft.p_E_markers[i]).norm() * 1e3;
    if (out.needle.state != NeedleTrackState::kLost) {
      j["implied_mm"] =
          (out.needle.X_EN * model.marker_N(kAllMarkers[i]) - ft.p_E_markers[i]).norm() * 1e3;
    }
    markers.push_back(j);
  }
  const double c =
      std::clamp(out.needle.X_EN.linear().col(2).dot(ft.X_EN.linear().col(2)), -1.0, 1.0);
  // How obliquely the camera sees the needle: the angle between its plane's normal and the line
  // of sight to its origin (0: face-on, where a tilt shows only as depth).
  const Vector3 n_E = ft.X_EN.linear().col(2);
  const Vector3 sight_E = ft.X_EN.translation().normalized();
  const double view_deg = std::acos(std::min(1.0, std::abs(n_E.dot(sight_E)))) * 180.0 / kPi;
  return {{"frame", ft.index},
          {"needle", needle_track_state_name(out.needle.state)},
          {"markers_used", out.needle.markers_used},
          {"wire_points", out.needle.wire_points_used},
          {"view_deg", view_deg},
          {"search", static_cast<int>(out.observation.mode)},
          {"outlier", out.needle.outlier},
          {"normal_error_deg", std::acos(c) * 180.0 / kPi},
          {"markers", markers}};
}

std::filesystem::path or_default(const std::filesystem::path& p,
                                 const std::filesystem::path& fallback) {
  return p.empty() ? fallback : p;
}

/// Smallest side of a peer's initial box at 640 px width. From a sweep over 8–64 px on the
/// default sequence (docs/tracking.md): CSRT hardly depends on it (its own padding supplies the
/// context), so it gets the tight band box the protocol names; KCF reports failure within a few
/// frames below about 48 px and gets that.
double peer_box_px(const BenchTrackingOptions& options, const std::string& peer) {
  if (options.peer_box_px > 0.0) return options.peer_box_px;
  return peer == "kcf" ? 48.0 : 8.0;
}

/// Sets OpenCV's worker threads for the run and restores them afterwards.
class OpenCvThreads {
 public:
  explicit OpenCvThreads(int threads) : previous_(cv::getNumThreads()) {
    cv::setNumThreads(threads);
  }
  ~OpenCvThreads() { cv::setNumThreads(previous_); }
  OpenCvThreads(const OpenCvThreads&) = delete;
  OpenCvThreads& operator=(const OpenCvThreads&) = delete;

 private:
  int previous_;
};

}  // namespace

void validate(const BenchTrackingOptions& o) {
  if (o.frames < 2 || o.frames > 100000) {
    throw std::invalid_argument("frames must be in [2, 100000], got " + std::to_string(o.frames));
  }
  if (o.resolution.width < 160 || o.resolution.height < 120 || o.resolution.width > 1920 ||
      o.resolution.height > 1080) {
    throw std::invalid_argument("resolution must be from 160x120 up to 1920x1080, got " +
                                std::to_string(o.resolution.width) + "x" +
                                std::to_string(o.resolution.height));
  }
  if (o.threads < 1 || o.threads > 64) {
    throw std::invalid_argument("threads must be in [1, 64], got " + std::to_string(o.threads));
  }
  if (!(o.peer_box_px == 0.0 || (o.peer_box_px >= 4.0 && o.peer_box_px <= 200.0))) {
    throw std::invalid_argument("peer-box-px must be 0 (per-tracker default) or in [4, 200]");
  }
  for (std::size_t i = 0; i < o.peers.size(); ++i) {
    const std::string& p = o.peers[i];
    if (std::find(std::begin(kPeerNames), std::end(kPeerNames), p) == std::end(kPeerNames)) {
      throw std::invalid_argument("peers: unknown tracker '" + p + "' (known: csrt, kcf)");
    }
    if (std::find(o.peers.begin(), o.peers.begin() + static_cast<long>(i), p) !=
        o.peers.begin() + static_cast<long>(i)) {
      throw std::invalid_argument("peers: '" + p + "' given twice");
    }
  }
}

nlohmann::json run_tracking_benchmark(const BenchTrackingOptions& options) {
  validate(options);
  const auto wall_start = SteadyTime::now();
  const OpenCvThreads threads(options.threads);

  // Configuration: the simulated scene, the TRUE camera (shared by renderer and trackers: the
  // calibration error budget is the calibration's subject (docs/calibration.md), not this
  // benchmark's), perception settings.
  const std::filesystem::path& config_dir = data_paths().config;
  sim_world::SceneConfig scene_config = sim_world::load_scene_config(
      or_default(options.scene_config, sim_world::default_scene_config_path(config_dir)));
  if (options.start_in_motion) scene_config.assistant.waypoints.initial_hold_s = 0.0;
  // The instrument only passes in front of the needle; it must never take it over.
  scene_config.grasper.releases_on_psm_grasp = false;
  const sim_world::SyntheticSourceConfig source_config = sim_world::load_synthetic_source_config(
      or_default(options.renderer_config, sim_world::default_renderer_config_path(config_dir)),
      config_dir);
  const std::filesystem::path camera_path =
      or_default(options.camera_calibration, source_config.camera_calibration);
  const StereoRig rig =
      sim_world::rig_for_resolution(StereoRig::load(camera_path), options.resolution);
  const VisionConfig vision_config =
      load_vision_config(or_default(options.vision_config, default_vision_config_path(config_dir)));
  const PsmModel psm(load_psm_kinematics(
      or_default(options.psm_kinematics, default_psm_kinematics_path(config_dir))));
  const NeedleModel needle_model(vision_config.needle);

  sim_world::Scene scene(scene_config, options.seed);
  sim_world::StereoRenderer renderer(scene_config, rig, source_config.renderer,
                                     options.seed * 0x9e3779b97f4a7c15ULL + 1);
  const double duration_s = options.frames / kFrameRateHz;
  const OcclusionScript script(options.occlusion, options.seed, duration_s);
  const Pose X_ER = scene.X_RE().inverse();
  const Vector3 p_E_rcm = X_ER.translation();
  const Vector3 up_E = scene.X_WE().linear().transpose() * Vector3::UnitZ();

  Perception ours(rig, vision_config);
  std::vector<PeerTracker> peers;
  peers.reserve(options.peers.size());
  for (const std::string& name : options.peers) {
    peers.emplace_back(name, rig, needle_model, vision_config);
  }

  MethodScore ours_score;
  std::vector<MethodScore> peer_scores(peers.size());
  // Indexed by TrackerMode.
  std::array<std::size_t, 4> mode_counts{};
  std::vector<double> render_s, peer_init_s;
  std::array<std::size_t, kMarkerCount + 1> frames_by_hidden{};
  std::array<std::size_t, kMarkerCount> hidden_frames{};
  std::size_t partly_hidden_marker_frames = 0;
  std::size_t occluded_frames = 0;
  std::size_t clamped_instrument_frames = 0;

  std::ofstream frames_out;
  if (!options.frames_out.empty()) {
    frames_out.open(options.frames_out);
    if (!frames_out) {
      throw std::invalid_argument("frames-out: cannot write '" + options.frames_out.string() + "'");
    }
  }

  cv::Mat left, right;
  RenderTruth truth;
  Markers3d peer_markers;
  NeedleEstimate peer_needle;
  const std::int64_t progress_every = std::max<std::int64_t>(1, options.frames / 10);
  for (std::int64_t k = 0; k < options.frames; ++k) {
    // The scene at this frame's time, the instrument per the script, one render.
    const Timestamp stamp = kFramePeriod * k;
    const double t_s = to_seconds(stamp);
    scene.step(stamp);
    const Vector3 p_E_wrist = script.wrist_E(t_s, scene.marker_centres_E(), up_E, p_E_rcm);
    JointPositions q;
    if (!instrument_joints(psm, scene.X_RE() * p_E_wrist, q)) ++clamped_instrument_frames;
    scene.set_instrument(sim_world::instrument_state(psm, q, 0.0));
    const auto r0 = SteadyTime::now();
    renderer.render(sim_world::render_state(scene), k, left, right, truth);
    render_s.push_back(seconds_between(r0, SteadyTime::now()));

    StereoFrame frame;
    frame.left = left;
    frame.right = right;
    frame.capture_stamp = stamp;
    frame.seq = static_cast<std::uint64_t>(k);
    frame.left_source_stamp = frame.right_source_stamp = stamp;
    frame.left_index = frame.right_index = k;

    // Ours: the whole Perception step (detection/tracking, triangulation, pose), timed alone.
    // Stamps are simulated time so that its filters see the true 40 ms frame period; its
    // latency is the wall time of the step (the frame is handed over when the step starts).
    const auto o0 = SteadyTime::now();
    const Result<PerceptionOutput> out = ours.step(frame, stamp);
    const double ours_s = seconds_between(o0, SteadyTime::now());
    if (!out) throw std::runtime_error("perception: " + out.status().message());

    if (k == 0) {
      // Frame 0 initialises the peers from ground truth; it is not scored for anyone.
      for (PeerTracker& p : peers) {
        const PeerTracker::Boxes boxes =
            initial_boxes(rig, needle_model, truth, peer_box_px(options, p.name()));
        const auto i0 = SteadyTime::now();
        p.initialise(left, right, boxes);
        peer_init_s.push_back(seconds_between(i0, SteadyTime::now()));
      }
      continue;
    }

    const FrameTruth ft = frame_truth(truth);
    ours_score.add(ft, needle_model, out->markers_E, out->needle, ours_s);
    ++mode_counts[static_cast<std::size_t>(out->observation.mode)];
    if (frames_out.is_open()) {
      frames_out << frame_record(ft, truth, needle_model, *out).dump() << '\n';
    }
    for (std::size_t i = 0; i < peers.size(); ++i) {
      const auto p0 = SteadyTime::now();
      peers[i].step(left, right, stamp, peer_markers, peer_needle);
      const double peer_s = seconds_between(p0, SteadyTime::now());
      peer_scores[i].add(ft, needle_model, peer_markers, peer_needle, peer_s);
    }

    std::size_t hidden = 0;
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      if (ft.hidden[i]) ++hidden_frames[i];
      if (ft.partly_hidden[i]) ++partly_hidden_marker_frames;
      hidden += ft.hidden[i] ? 1 : 0;
    }
    ++frames_by_hidden[hidden];
    if (ft.any_hidden) ++occluded_frames;

    if (options.progress != nullptr && (k % progress_every == 0 || k + 1 == options.frames)) {
      *options.progress << "bench tracking: frame " << k + 1 << "/" << options.frames
                        << ", hidden markers " << hidden << ", ours " << ours_s * 1e3 << " ms\n";
    }
  }

  nlohmann::json ours_json = ours_score.report();
  ours_json["search_modes"] = {
      {"full_search", mode_counts[static_cast<std::size_t>(TrackerMode::kFullSearch)]},
      {"windowed", mode_counts[static_cast<std::size_t>(TrackerMode::kTracking)]},
      {"window_recovery", mode_counts[static_cast<std::size_t>(TrackerMode::kWindowSearch)]},
      {"idle", mode_counts[static_cast<std::size_t>(TrackerMode::kIdle)]}};
  nlohmann::json peers_json = nlohmann::json::object();
  nlohmann::json ratios = nlohmann::json::object();
  for (std::size_t i = 0; i < peers.size(); ++i) {
    nlohmann::json j = peer_scores[i].report();
    j["init_ms"] = peer_init_s[i] * 1e3;
    j["initial_box_min_side_px"] =
        peer_box_px(options, peers[i].name()) * options.resolution.width / 640.0;
    peers_json[peers[i].name()] = j;
    const double peer_rate = peer_scores[i].pairs_per_s();
    ratios["ours_over_" + peers[i].name()] = peer_rate > 0.0
                                                 ? ours_score.pairs_per_s() / peer_rate
                                                 : std::numeric_limits<double>::quiet_NaN();
  }
  nlohmann::json hidden_json = nlohmann::json::object();
  for (MarkerId id : kAllMarkers)
    hidden_json[std::string(marker_name(id))] = hidden_frames[index_of(id)];

  const std::size_t evaluated = static_cast<std::size_t>(options.frames - 1);
  return {{"frames", options.frames},
          {"resolution", {options.resolution.width, options.resolution.height}},
          {"seed", options.seed},
          {"opencv_threads", options.threads},
          {"evaluated_frames", evaluated},
          {"ours", ours_json},
          {"peers", peers_json},
          {"speed_ratio", ratios},
          {"occlusion",
           {{"enabled", options.occlusion},
            {"episodes", script.episodes_started_before(duration_s)},
            {"schedule", script.schedule_json(duration_s)},
            {"approach_side", script.side() > 0.0 ? "+lateral" : "-lateral"},
            {"frames_with_occlusion", occluded_frames},
            {"occluded_fraction", fraction(occluded_frames, evaluated)},
            {"frames_by_hidden_markers", frames_by_hidden},
            {"hidden_marker_frames", hidden_json},
            {"partly_hidden_marker_frames", partly_hidden_marker_frames},
            {"hidden_below_visibility", kHiddenBelowVisibility},
            {"instrument_clamped_frames", clamped_instrument_frames}}},
          {"render_ms", summary(render_s, 1e3)},
          {"camera",
           {{"calibration", camera_path.string()},
            {"fx_px", rig.K1()(0, 0)},
            {"baseline_m", rig.baseline_m()}}},
          {"correct_within_mm", kCorrectWithin_m * 1e3},
          {"wall_time_s", seconds_between(wall_start, SteadyTime::now())}};
}

}  // namespace needlepick::app
