#include "vision/marker_tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "core/field_check.h"

namespace needlepick {
namespace {

constexpr int kLeft = 0;
constexpr int kRight = 1;
constexpr std::array<Eye, 2> kEyes = {Eye::kLeft, Eye::kRight};
/// Cap on epipolar-consistent candidate pairs examined by a full search, so that a scene full of
/// green clutter cannot make the identity search explode (C(24,3)·6 ≈ 12k distance checks).
constexpr std::size_t kMaxPairCandidates = 24;
/// Greenness at which a blob counts as fully confident. Typical marker bands score 0.2–0.5.
constexpr double kConfidentGreenness = 0.25;

constexpr std::array<std::array<std::size_t, 3>, 6> kPermutations = {
    {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}}};

double gaussian_score(double x, double scale) { return std::exp(-0.5 * (x / scale) * (x / scale)); }

}  // namespace

MarkerTracker::MarkerTracker(const StereoRig& rig, const NeedleModel& model,
                             const Triangulator& triangulator,
                             const MarkerDetectorConfig& detector_config,
                             const MarkerTrackerConfig& config)
    : rig_(rig),
      model_(model),
      triangulator_(triangulator),
      config_(config),
      detector_(detector_config),
      measurement_(2, 1, CV_64F) {
  const FieldCheck require("marker tracker");
  require(config.initialisation == "automatic" || config.initialisation == "manual",
          "initialisation", "must be automatic or manual");
  require(config.window_margin_px >= 0.0, "window_margin_px", "must be >= 0");
  require(config.window_sigma_scale >= 0.0, "window_sigma_scale", "must be >= 0");
  require(config.max_window_half_px >= 4.0, "max_window_half_px", "must be >= 4");
  require(config.max_coast_frames >= 0, "max_coast_frames", "must be >= 0");
  require(config.acceleration_noise_px_s2 > 0.0, "acceleration_noise_px_s2", "must be > 0");
  require(config.measurement_noise_px > 0.0, "measurement_noise_px", "must be > 0");
  require(config.initial_velocity_std_px_s > 0.0, "initial_velocity_std_px_s", "must be > 0");
  require(config.gate_px > 0.0, "gate_px", "must be > 0");
  require(config.epipolar_tolerance_px > 0.0, "epipolar_tolerance_px", "must be > 0");
  require(config.distance_tolerance_m > 0.0, "distance_tolerance_m", "must be > 0");
  require(config.identity_memory_s >= 0.0, "identity_memory_s", "must be >= 0");
  require(config.identity_memory_gate_m > 0.0, "identity_memory_gate_m", "must be > 0");
  require(config.reacquire_half_px >= 4.0, "reacquire_half_px", "must be >= 4");
  require(config.full_search_every_frames >= 1, "full_search_every_frames", "must be >= 1");
  require(config.truncation_length_ratio >= 0.0 && config.truncation_length_ratio <= 1.0,
          "truncation_length_ratio", "must be in [0, 1]");
  require(config.nominal_frame_period_s > 0.0, "nominal_frame_period_s", "must be > 0");
  manual_ = config.initialisation == "manual";
  const double r = config.measurement_noise_px * config.measurement_noise_px;
  for (auto& eye_tracks : tracks_) {
    for (Track& t : eye_tracks) {
      t.kf.init(4, 2, 0, CV_64F);
      t.kf.measurementMatrix = (cv::Mat_<double>(2, 4) << 1, 0, 0, 0, 0, 1, 0, 0);
      t.kf.measurementNoiseCov = (cv::Mat_<double>(2, 2) << r, 0, 0, r);
      t.kf.transitionMatrix = cv::Mat::eye(4, 4, CV_64F);
    }
  }
}

void MarkerTracker::reset() {
  for (auto& eye_tracks : tracks_) {
    for (Track& t : eye_tracks) {
      t.initialised = false;
      t.alive = false;
      t.missed = 0;
    }
  }
  memory_ = {};
  have_triple_ = false;
  frames_with_lost_ = 0;
  unpaired_frames_ = {};
  have_stamp_ = false;
  rois_pending_ = false;
}

void MarkerTracker::initialise_from_rois(const std::array<cv::Rect, kMarkerCount>& left_rois,
                                         const std::array<cv::Rect, kMarkerCount>& right_rois) {
  reset();
  rois_[kLeft] = left_rois;
  rois_[kRight] = right_rois;
  rois_pending_ = true;
}

double MarkerTracker::model_distance(std::size_t a, std::size_t b) const {
  return model_.marker_distance_m(kAllMarkers[a], kAllMarkers[b]);
}

void MarkerTracker::predict_all(double dt) {
  const double q = config_.acceleration_noise_px_s2 * config_.acceleration_noise_px_s2;
  const double dt2 = dt * dt;
  const double a = q * dt2 * dt2 / 4.0;
  const double b = q * dt2 * dt / 2.0;
  const double c = q * dt2;
  for (auto& eye_tracks : tracks_) {
    for (Track& t : eye_tracks) {
      if (!t.initialised) continue;
      t.kf.transitionMatrix.at<double>(0, 2) = dt;
      t.kf.transitionMatrix.at<double>(1, 3) = dt;
      t.kf.processNoiseCov =
          (cv::Mat_<double>(4, 4) << a, 0, b, 0, 0, a, 0, b, b, 0, c, 0, 0, b, 0, c);
      const cv::Mat& s = t.kf.predict();
      t.predicted = cv::Point2d(s.at<double>(0), s.at<double>(1));
      const cv::Mat& P = t.kf.errorCovPre;
      t.sigma_px = std::sqrt(std::max(P.at<double>(0, 0), P.at<double>(1, 1)));
    }
  }
}

cv::Rect MarkerTracker::window_of(const Track& t, bool manual) const {
  double half =
      t.half_extent_px + config_.window_margin_px + config_.window_sigma_scale * t.sigma_px;
  if (manual && !t.alive) half = config_.max_window_half_px;
  half = std::min(half, config_.max_window_half_px);
  const int x0 = static_cast<int>(std::floor(t.predicted.x - half));
  const int y0 = static_cast<int>(std::floor(t.predicted.y - half));
  const int side = static_cast<int>(std::ceil(2.0 * half)) + 1;
  return {x0, y0, side, side};
}

void MarkerTracker::init_track(Track& t, const MarkerBlob& blob) {
  const double r = config_.measurement_noise_px * config_.measurement_noise_px;
  const double v = config_.initial_velocity_std_px_s * config_.initial_velocity_std_px_s;
  t.kf.statePost = (cv::Mat_<double>(4, 1) << blob.centroid_px.x, blob.centroid_px.y, 0.0, 0.0);
  t.kf.errorCovPost = (cv::Mat_<double>(4, 4) << r, 0, 0, 0, 0, r, 0, 0, 0, 0, v, 0, 0, 0, 0, v);
  t.predicted = blob.centroid_px;
  t.sigma_px = config_.measurement_noise_px;
}

void MarkerTracker::step(const cv::Mat& left, const cv::Mat& right, Timestamp stamp,
                         StereoObservation& out) {
  CV_Assert(left.type() == CV_8UC3 && right.type() == CV_8UC3 && left.size() == right.size());
  out = StereoObservation{};
  double dt = config_.nominal_frame_period_s;
  if (have_stamp_ && stamp > last_stamp_) dt = std::min(to_seconds(stamp - last_stamp_), 1.0);
  have_stamp_ = true;
  last_stamp_ = stamp;
  stamp_ = stamp;
  predict_all(dt);

  if (rois_pending_) {
    rois_pending_ = false;
    roi_search(left, right, out);
    out.mode = TrackerMode::kWindowSearch;
  } else if (manual_) {
    bool any = false;
    bool all_alive = true;
    for (const auto& eye_tracks : tracks_) {
      for (const Track& t : eye_tracks) {
        any = any || t.initialised;
        all_alive = all_alive && t.alive;
      }
    }
    if (!any) {
      out.mode = TrackerMode::kIdle;
      return;
    }
    track_in_windows(left, right, true, out);
    out.mode = all_alive ? TrackerMode::kTracking : TrackerMode::kWindowSearch;
  } else {
    bool all_alive = true;
    bool any_stereo_alive = false;
    bool any_alive = false;
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const bool l = tracks_[kLeft][m].alive, r = tracks_[kRight][m].alive;
      all_alive = all_alive && l && r;
      any_stereo_alive = any_stereo_alive || (l && r);
      any_alive = any_alive || l || r;
    }
    frames_with_lost_ = all_alive ? 0 : frames_with_lost_ + 1;
    const bool periodic_full =
        !all_alive && frames_with_lost_ % config_.full_search_every_frames == 0;
    const bool windowed = all_alive || (any_stereo_alive && plan_reacquisition(left.size()));
    std::size_t stereo_alive = 0;
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      stereo_alive += tracks_[kLeft][m].alive && tracks_[kRight][m].alive ? 1 : 0;
    }
    // The periodic whole-image search (in case the rigid prediction of a lost marker is off)
    // replaces the windowed tracking only when it identifies more markers than are tracked:
    // a whole-image search cannot name a lone marker, the windows can.
    Assignment whole;
    // `whole` and blobs_ hold this frame's whole-image search (the windows overwrite blobs_).
    bool whole_current = false;
    std::size_t named = 0;
    const auto search_whole = [&] {
      named = search_whole_images(left, right, whole);
      whole_current = true;
      return named;
    };
    const auto track_windows = [&](bool one_eye_only) {
      whole_current = false;
      return track_in_windows(left, right, false, out, one_eye_only);
    };
    bool use_whole = !windowed;
    if (windowed && periodic_full) use_whole = search_whole() > stereo_alive;
    if (!use_whole && track_windows(false)) {
      out.mode = TrackerMode::kTracking;
    } else if (any_alive && have_triple_ && stereo_seen_within(config_.identity_memory_s) &&
               (whole_current ? named : search_whole()) == 0 && track_windows(true)) {
      // Every marker hidden in at least one eye (the instrument between the eyes' lines of
      // sight), some still seen by one eye: the whole images name nothing, but those tracks
      // keep their identities and give the needle estimator their rays. Only for as long as
      // identities are remembered (a one-eye track has nothing to check it against). Whole
      // images are searched every such frame, so a stereo pair the search can name (three
      // markers, or one near where it was last triangulated) takes over at once.
      out.mode = TrackerMode::kWindowSearch;
    } else {
      if (!whole_current) search_whole();
      build_observation(whole, false, out);
      update_tracks(whole, true);
      out.mode = TrackerMode::kFullSearch;
    }
  }
  drop_inconsistent_tracks(out);
}

bool MarkerTracker::stereo_seen_within(double seconds) const {
  for (const IdentityMemory& mem : memory_) {
    if (mem.valid && stamp_ >= mem.stamp && to_seconds(stamp_ - mem.stamp) <= seconds) return true;
  }
  return false;
}

void MarkerTracker::drop_inconsistent_tracks(const StereoObservation& out) {
  // A marker tracked in both eyes whose pair keeps failing the epipolar and geometry checks is
  // following two different things (after a camera outage during which the needle moved, each
  // eye's window can lock onto another band): neither track counts as alive any more, so the
  // marker is re-acquired (and, if every marker goes, the images searched whole) instead of
  // staying unpaired for ever.
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    Track& l = tracks_[kLeft][m];
    Track& r = tracks_[kRight][m];
    // A band partly hidden in one eye is not paired on purpose; both eyes still see it.
    const bool truncated = out.markers[m].left.truncated || out.markers[m].right.truncated;
    if (!(l.alive && r.alive) || out.markers[m].stereo || truncated) {
      unpaired_frames_[m] = 0;
      continue;
    }
    if (++unpaired_frames_[m] > config_.max_coast_frames) {
      l.alive = false;
      r.alive = false;
      unpaired_frames_[m] = 0;
    }
  }
}

bool MarkerTracker::plan_reacquisition(cv::Size image_size) {
  for (auto& eye_tracks : tracks_) {
    for (Track& t : eye_tracks) t.reacquire = cv::Rect();
  }
  if (!have_triple_) return false;
  // Where the visible markers are now (triangulated Kalman predictions) and were in the triple.
  std::array<Vector3, kMarkerCount> now_E{};
  std::array<bool, kMarkerCount> visible{};
  std::size_t n_visible = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const Track& l = tracks_[kLeft][m];
    const Track& r = tracks_[kRight][m];
    if (!l.alive || !r.alive) continue;
    const TriangulatedPoint p = triangulator_.triangulate(l.predicted, r.predicted);
    if (!p.p_E.allFinite()) continue;
    now_E[m] = p.p_E;
    visible[m] = true;
    ++n_visible;
  }
  if (n_visible == 0) return false;
  // The smallest rigid motion taking the triple's visible markers to now: with two markers, the
  // rotation between their connecting vectors about their midpoint; with one, a translation.
  Vector3 from_centre = Vector3::Zero(), to_centre = Vector3::Zero();
  std::array<std::size_t, 2> seen{};
  std::size_t k = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    if (!visible[m]) continue;
    from_centre += last_triple_E_[m];
    to_centre += now_E[m];
    if (k < seen.size()) seen[k] = m;
    ++k;
  }
  from_centre /= static_cast<double>(n_visible);
  to_centre /= static_cast<double>(n_visible);
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  if (n_visible >= 2) {
    const Vector3 a = last_triple_E_[seen[1]] - last_triple_E_[seen[0]];
    const Vector3 b = now_E[seen[1]] - now_E[seen[0]];
    if (a.norm() > 1e-6 && b.norm() > 1e-6) {
      R = Eigen::Quaterniond::FromTwoVectors(a, b).toRotationMatrix();
    }
  }
  const cv::Rect image(0, 0, image_size.width, image_size.height);
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const bool lost = !tracks_[kLeft][m].alive || !tracks_[kRight][m].alive;
    if (!lost) continue;
    const Vector3 p_E = to_centre + R * (last_triple_E_[m] - from_centre);
    for (std::size_t e = 0; e < 2; ++e) {
      Track& t = tracks_[e][m];
      if (t.alive) continue;  // still tracked in this eye: its own window is used
      const cv::Point2d c = rig_.project(kEyes[e], p_E);
      if (!std::isfinite(c.x) || !std::isfinite(c.y)) return false;
      const double half = config_.reacquire_half_px;
      const cv::Rect w(
          static_cast<int>(std::floor(c.x - half)), static_cast<int>(std::floor(c.y - half)),
          static_cast<int>(std::ceil(2.0 * half)) + 1, static_cast<int>(std::ceil(2.0 * half)) + 1);
      if ((w & image).empty()) return false;  // predicted outside the image
      t.reacquire = w;
      t.reacquire_centre = c;
    }
  }
  return true;
}

void MarkerTracker::associate_in_windows(int eye, std::array<int, kMarkerCount>& chosen,
                                         std::array<double, kMarkerCount>& innovation,
                                         std::size_t skip) {
  struct Option {
    double distance;
    std::size_t marker;
    int blob;
    bool reacquiring;
  };
  std::array<Option, kMarkerCount * 16> options{};
  std::size_t n_options = 0;
  const std::vector<MarkerBlob>& blobs = blobs_[static_cast<std::size_t>(eye)];
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const Track& t = tracks_[static_cast<std::size_t>(eye)][m];
    chosen[m] = -1;
    innovation[m] = 0.0;
    if (m == skip) continue;
    const bool reacquiring = !manual_ && !t.alive && !t.reacquire.empty();
    if (!t.initialised || (!manual_ && !t.alive && !reacquiring)) continue;
    const double gate = (manual_ && !t.alive) ? config_.max_window_half_px
                        : reacquiring
                            ? config_.reacquire_half_px * std::sqrt(2.0)
                            : std::max(config_.gate_px, config_.window_sigma_scale * t.sigma_px);
    const cv::Point2d centre = reacquiring ? t.reacquire_centre : t.predicted;
    for (std::size_t b = 0; b < blobs.size() && n_options < options.size(); ++b) {
      const double d = cv::norm(blobs[b].centroid_px - centre);
      if (d <= gate) options[n_options++] = {d, m, static_cast<int>(b), reacquiring};
    }
  }
  // Live tracks choose first: a lost marker's wide re-acquisition window must not take the blob
  // a neighbouring marker is being tracked on (with two markers hidden under the instrument,
  // the nearest green blob to the rigid prediction is often the visible neighbour).
  std::sort(options.begin(), options.begin() + static_cast<std::ptrdiff_t>(n_options),
            [](const Option& a, const Option& b) {
              if (a.reacquiring != b.reacquiring) return !a.reacquiring;
              return a.distance < b.distance;
            });
  std::array<bool, 64> blob_used{};
  for (std::size_t i = 0; i < n_options; ++i) {
    const Option& o = options[i];
    const auto b = static_cast<std::size_t>(o.blob);
    if (chosen[o.marker] >= 0 || b >= blob_used.size() || blob_used[b]) continue;
    chosen[o.marker] = o.blob;
    innovation[o.marker] = o.distance;
    blob_used[b] = true;
  }
}

bool MarkerTracker::track_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                                     StereoObservation& out, bool one_eye_only) {
  if (one_eye_only) {
    // Without a stereo marker there is no rigid prediction: only live tracks are followed.
    for (auto& eye_tracks : tracks_) {
      for (Track& t : eye_tracks) t.reacquire = cv::Rect();
    }
  }
  Assignment assignment;
  for (int eye = 0; eye < 2; ++eye) {
    const auto e = static_cast<std::size_t>(eye);
    windows_.clear();
    for (const Track& t : tracks_[e]) {
      const bool search = t.initialised && (manual || t.alive);
      windows_.push_back(search ? window_of(t, manual) : (manual ? cv::Rect() : t.reacquire));
    }
    detector_.detect_in_windows(eye == kLeft ? left : right, windows_, blobs_[e]);
    associate_in_windows(eye, eye == kLeft ? assignment.left : assignment.right,
                         eye == kLeft ? assignment.innovation_left : assignment.innovation_right);
  }
  bool consistent = build_observation(assignment, true, out);
  // A pair that contradicts the model's distances is usually one marker gone wrong (a band
  // partly hidden, or a window that caught the instrument's reflection): the markers that agree
  // with their predictions are kept, dropping the least expected one at a time.
  for (std::size_t drops = 0; !consistent && drops + 1 < kMarkerCount; ++drops) {
    double worst = -1.0;
    std::size_t worst_m = kMarkerCount;
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      if (assignment.left[m] < 0 && assignment.right[m] < 0) continue;
      double surprise = 0.0;
      for (int eye = 0; eye < 2; ++eye) {
        const Track& t = tracks_[static_cast<std::size_t>(eye)][m];
        const double gate = std::max(config_.gate_px, config_.window_sigma_scale * t.sigma_px);
        const double innovation =
            eye == kLeft ? assignment.innovation_left[m] : assignment.innovation_right[m];
        // A marker being re-acquired is the least trusted: its prediction is the rigid guess.
        surprise = std::max(surprise, t.alive ? innovation / gate : 1e3);
      }
      // ... and so is a band of unequal length in the two eyes (partly hidden in one).
      if (assignment.left[m] >= 0 && assignment.right[m] >= 0) {
        const double l = blobs_[kLeft][static_cast<std::size_t>(assignment.left[m])].length_px;
        const double r = blobs_[kRight][static_cast<std::size_t>(assignment.right[m])].length_px;
        surprise += 10.0 * std::abs(l - r) / std::max({l, r, 1e-9});
      }
      if (surprise > worst) {
        worst = surprise;
        worst_m = m;
      }
    }
    if (worst_m == kMarkerCount) break;
    assignment.left[worst_m] = -1;
    assignment.right[worst_m] = -1;
    consistent = build_observation(assignment, true, out);
  }
  if (!manual && !one_eye_only && consistent && out.stereo_count == 0) {
    // Nothing paired, one marker seen by the left eye only and another by the right eye only:
    // the younger of the two one-eye tracks has usually taken the blob the other marker's
    // second eye should have (a hidden marker re-acquired on its visible neighbour). Without it,
    // that eye is associated again.
    int young_eye = -1;
    std::size_t young_m = kMarkerCount;
    std::array<bool, 2> one_eye_somewhere{};
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const bool l = assignment.left[m] >= 0, r = assignment.right[m] >= 0;
      if (l != r) one_eye_somewhere[l ? kLeft : kRight] = true;
    }
    if (one_eye_somewhere[kLeft] && one_eye_somewhere[kRight]) {
      int youngest = std::numeric_limits<int>::max();
      for (std::size_t m = 0; m < kMarkerCount; ++m) {
        const bool l = assignment.left[m] >= 0, r = assignment.right[m] >= 0;
        if (l == r) continue;
        const int e = l ? kLeft : kRight;
        const int age = tracks_[static_cast<std::size_t>(e)][m].age_frames;
        if (age < youngest) {
          youngest = age;
          young_eye = e;
          young_m = m;
        }
      }
    }
    if (young_eye >= 0) {
      Assignment retry = assignment;
      associate_in_windows(young_eye, young_eye == kLeft ? retry.left : retry.right,
                           young_eye == kLeft ? retry.innovation_left : retry.innovation_right,
                           young_m);
      StereoObservation again;
      if (build_observation(retry, true, again) && again.stereo_count > 0) {
        assignment = retry;
        out = again;
      } else {
        consistent = build_observation(assignment, true, out);
      }
    }
  }
  std::size_t one_eye_found = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    one_eye_found += (assignment.left[m] >= 0) != (assignment.right[m] >= 0) ? 1 : 0;
  }
  const bool enough = out.stereo_count > 0 || (one_eye_only && one_eye_found >= 1);
  if (!consistent || (!manual && !enough)) {
    if (!manual) return false;
    // Manual mode never searches whole images; an inconsistent frame is simply not used.
    out.markers = {};
    out.stereo_count = 0;
    update_tracks(Assignment{}, false);
    return true;
  }
  update_tracks(assignment, false);
  return true;
}

bool MarkerTracker::roi_search(const cv::Mat& left, const cv::Mat& right, StereoObservation& out) {
  Assignment assignment;
  std::vector<MarkerBlob> found;
  for (int eye = 0; eye < 2; ++eye) {
    const auto e = static_cast<std::size_t>(eye);
    blobs_[e].clear();
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      detector_.detect_in_windows(eye == kLeft ? left : right, {rois_[e][m]}, found);
      if (found.empty()) continue;
      const auto largest = std::max_element(
          found.begin(), found.end(),
          [](const MarkerBlob& a, const MarkerBlob& b) { return a.area_px < b.area_px; });
      (eye == kLeft ? assignment.left : assignment.right)[m] = static_cast<int>(blobs_[e].size());
      blobs_[e].push_back(*largest);
    }
  }
  build_observation(assignment, false, out);
  update_tracks(assignment, true);
  return out.stereo_count > 0;
}

bool MarkerTracker::build_observation(const Assignment& a, bool check_geometry,
                                      StereoObservation& out) {
  out.markers = {};
  out.stereo_count = 0;
  truncated_now_ = {};
  out.candidates_left = blobs_[kLeft].size();
  out.candidates_right = blobs_[kRight].size();
  pair_left_.clear();
  pair_right_.clear();
  std::array<int, kMarkerCount> slot{-1, -1, -1};
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    StereoMarkerObservation& o = out.markers[m];
    for (int eye = 0; eye < 2; ++eye) {
      const auto e = static_cast<std::size_t>(eye);
      const int idx = eye == kLeft ? a.left[m] : a.right[m];
      if (idx < 0) continue;
      const MarkerBlob& blob = blobs_[e][static_cast<std::size_t>(idx)];
      const Track& t = tracks_[e][m];
      const double gate = std::max(config_.gate_px, config_.window_sigma_scale * t.sigma_px);
      const double innovation = eye == kLeft ? a.innovation_left[m] : a.innovation_right[m];
      MarkerObservation& mo = eye == kLeft ? o.left : o.right;
      mo.found = true;
      mo.p_px = blob.centroid_px;
      mo.area_px = blob.area_px;
      mo.length_px = blob.length_px;
      mo.axis = blob.axis;
      mo.confidence =
          std::min(1.0, blob.greenness / kConfidentGreenness) * gaussian_score(innovation, gate);
    }
    if (o.left.found && o.right.found &&
        pair_is_whole(m, blobs_[kLeft][static_cast<std::size_t>(a.left[m])],
                      blobs_[kRight][static_cast<std::size_t>(a.right[m])], o)) {
      slot[m] = static_cast<int>(pair_left_.size());
      pair_left_.push_back(o.left.p_px);
      pair_right_.push_back(o.right.p_px);
    }
  }
  rig_.undistort(Eye::kLeft, pair_left_, undistorted_[kLeft]);
  rig_.undistort(Eye::kRight, pair_right_, undistorted_[kRight]);
  triangulator_.triangulate_undistorted(undistorted_[kLeft], undistorted_[kRight], pair_points_);

  std::array<bool, kMarkerCount> ok{};
  std::array<Vector3, kMarkerCount> p_E;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    if (slot[m] < 0) continue;
    const auto s = static_cast<std::size_t>(slot[m]);
    const double epi =
        triangulator_.epipolar_distance_px(undistorted_[kLeft][s], undistorted_[kRight][s]);
    out.markers[m].epipolar_error_px = epi;
    ok[m] = epi <= config_.epipolar_tolerance_px && triangulator_.passes_geometry(pair_points_[s]);
    p_E[m] = pair_points_[s].p_E;
  }
  std::array<double, kMarkerCount> worst_distance_error{};
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    for (std::size_t j = i + 1; j < kMarkerCount; ++j) {
      if (!ok[i] || !ok[j]) continue;
      const double err = std::abs((p_E[i] - p_E[j]).norm() - model_distance(i, j));
      if (check_geometry && err > config_.distance_tolerance_m) return false;
      worst_distance_error[i] = std::max(worst_distance_error[i], err);
      worst_distance_error[j] = std::max(worst_distance_error[j], err);
    }
  }
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    StereoMarkerObservation& o = out.markers[m];
    if (!ok[m]) continue;
    o.stereo = true;
    o.confidence = std::min(o.left.confidence, o.right.confidence) *
                   gaussian_score(o.epipolar_error_px, config_.epipolar_tolerance_px) *
                   gaussian_score(worst_distance_error[m], config_.distance_tolerance_m);
    ++out.stereo_count;
    memory_[m].valid = true;
    memory_[m].p_E = p_E[m];
    memory_[m].stamp = stamp_;
  }
  if (out.stereo_count == kMarkerCount) {
    have_triple_ = true;
    last_triple_E_ = p_E;
  }
  return true;
}

bool MarkerTracker::pair_is_whole(std::size_t m, const MarkerBlob& left, const MarkerBlob& right,
                                  StereoMarkerObservation& o) {
  const double longer = std::max(left.length_px, right.length_px);
  const double shorter = std::min(left.length_px, right.length_px);
  if (!(longer > 0.0) || shorter >= config_.truncation_length_ratio * longer) return true;
  // Shorter than in the other eye *and* than this eye saw the band lately: a band pointing
  // nearly at the camera is legitimately foreshortened more in one eye, but not suddenly.
  const bool left_short = left.length_px < right.length_px;
  const double remembered = tracks_[left_short ? kLeft : kRight][m].whole_length_px;
  if (remembered > 0.0 && shorter >= config_.truncation_length_ratio * remembered) return true;
  if (remembered <= 0.0) return true;
  (left_short ? o.left : o.right).truncated = true;
  truncated_now_[left_short ? kLeft : kRight][m] = true;
  return false;
}

void MarkerTracker::update_tracks(const Assignment& a, bool reinitialise) {
  for (int eye = 0; eye < 2; ++eye) {
    const auto e = static_cast<std::size_t>(eye);
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      Track& t = tracks_[e][m];
      const int idx = eye == kLeft ? a.left[m] : a.right[m];
      if (idx < 0) {
        if (!t.initialised) continue;
        // Kalman predict() already moved the state forward; the track coasts on it.
        if (++t.missed > config_.max_coast_frames) t.alive = false;
        continue;
      }
      const MarkerBlob& blob = blobs_[e][static_cast<std::size_t>(idx)];
      const double gate = std::max(config_.gate_px, config_.window_sigma_scale * t.sigma_px);
      const bool continues =
          t.alive && (!reinitialise || cv::norm(blob.centroid_px - t.predicted) <= gate);
      if (continues) {
        measurement_.at<double>(0) = blob.centroid_px.x;
        measurement_.at<double>(1) = blob.centroid_px.y;
        t.kf.correct(measurement_);
      } else {
        init_track(t, blob);
      }
      t.age_frames = continues ? t.age_frames + 1 : 0;
      t.initialised = true;
      t.alive = true;
      t.missed = 0;
      t.half_extent_px = 0.5 * std::max(blob.bbox.width, blob.bbox.height);
      // The band's whole length in this eye: rises at once, follows foreshortening down over a
      // few frames, and is not updated by a partly hidden band.
      if (!continues) {
        t.whole_length_px = blob.length_px;
      } else if (!truncated_now_[e][m]) {
        t.whole_length_px = blob.length_px > t.whole_length_px
                                ? blob.length_px
                                : 0.8 * t.whole_length_px + 0.2 * blob.length_px;
      }
    }
  }
}

std::size_t MarkerTracker::search_whole_images(const cv::Mat& left, const cv::Mat& right,
                                               Assignment& best) {
  for (int eye = 0; eye < 2; ++eye) {
    const auto e = static_cast<std::size_t>(eye);
    detector_.detect(eye == kLeft ? left : right, blobs_[e]);
    px_[e].clear();
    for (const MarkerBlob& b : blobs_[e]) px_[e].push_back(b.centroid_px);
    rig_.undistort(kEyes[e], px_[e], undistorted_[e]);
  }
  pairs_.clear();
  for (std::size_t i = 0; i < blobs_[kLeft].size(); ++i) {
    for (std::size_t j = 0; j < blobs_[kRight].size(); ++j) {
      const double epi =
          triangulator_.epipolar_distance_px(undistorted_[kLeft][i], undistorted_[kRight][j]);
      if (epi <= config_.epipolar_tolerance_px) {
        pairs_.push_back({static_cast<int>(i), static_cast<int>(j), epi, Vector3::Zero()});
      }
    }
  }
  std::sort(pairs_.begin(), pairs_.end(), [](const PairCandidate& a, const PairCandidate& b) {
    return a.epipolar_px < b.epipolar_px;
  });
  if (pairs_.size() > kMaxPairCandidates) pairs_.resize(kMaxPairCandidates);
  pair_left_.clear();
  pair_right_.clear();
  for (const PairCandidate& p : pairs_) {
    pair_left_.push_back(undistorted_[kLeft][static_cast<std::size_t>(p.left)]);
    pair_right_.push_back(undistorted_[kRight][static_cast<std::size_t>(p.right)]);
  }
  triangulator_.triangulate_undistorted(pair_left_, pair_right_, pair_points_);
  std::size_t kept = 0;
  for (std::size_t i = 0; i < pairs_.size(); ++i) {
    if (!triangulator_.passes_geometry(pair_points_[i])) continue;
    pairs_[i].p_E = pair_points_[i].p_E;
    pairs_[kept++] = pairs_[i];
  }
  pairs_.resize(kept);

  // Identity by geometry: the triple whose three distances match the model's best.
  const double tol = config_.distance_tolerance_m;
  best = Assignment{};
  double best_cost = std::numeric_limits<double>::infinity();
  const std::size_t n = pairs_.size();
  for (std::size_t a = 0; a < n; ++a) {
    for (std::size_t b = a + 1; b < n; ++b) {
      if (pairs_[a].left == pairs_[b].left || pairs_[a].right == pairs_[b].right) continue;
      const double d_ab = (pairs_[a].p_E - pairs_[b].p_E).norm();
      for (std::size_t c = b + 1; c < n; ++c) {
        if (pairs_[c].left == pairs_[a].left || pairs_[c].left == pairs_[b].left ||
            pairs_[c].right == pairs_[a].right || pairs_[c].right == pairs_[b].right) {
          continue;
        }
        const double d_ac = (pairs_[a].p_E - pairs_[c].p_E).norm();
        const double d_bc = (pairs_[b].p_E - pairs_[c].p_E).norm();
        for (const auto& perm : kPermutations) {  // perm[k] = identity of pair a, b, c
          const double e1 = d_ab - model_distance(perm[0], perm[1]);
          const double e2 = d_ac - model_distance(perm[0], perm[2]);
          const double e3 = d_bc - model_distance(perm[1], perm[2]);
          if (std::abs(e1) > tol || std::abs(e2) > tol || std::abs(e3) > tol) continue;
          const double cost = e1 * e1 + e2 * e2 + e3 * e3;
          if (cost >= best_cost) continue;
          best_cost = cost;
          best = Assignment{};
          const std::array<std::size_t, 3> chosen = {a, b, c};
          for (std::size_t k = 0; k < 3; ++k) {
            best.left[perm[k]] = pairs_[chosen[k]].left;
            best.right[perm[k]] = pairs_[chosen[k]].right;
          }
        }
      }
    }
  }

  if (!std::isfinite(best_cost)) {
    // Two markers: their distance names the pair (tip–middle, middle–tail or tip–tail); which is
    // which comes only from continuity with the last 3D positions, so without a recent memory
    // the frame yields no identities rather than a guess.
    auto memory_cost = [&](std::size_t id, const Vector3& p, bool& usable) {
      const IdentityMemory& mem = memory_[id];
      const bool recent = mem.valid && stamp_ >= mem.stamp &&
                          to_seconds(stamp_ - mem.stamp) <= config_.identity_memory_s;
      if (!recent) return 0.0;
      const double d = (p - mem.p_E).norm();
      if (d > config_.identity_memory_gate_m) {
        usable = false;
        return 0.0;
      }
      const double s = d / config_.identity_memory_gate_m;
      return s * s;
    };
    for (std::size_t a = 0; a < n; ++a) {
      for (std::size_t b = a + 1; b < n; ++b) {
        if (pairs_[a].left == pairs_[b].left || pairs_[a].right == pairs_[b].right) continue;
        const double d = (pairs_[a].p_E - pairs_[b].p_E).norm();
        for (std::size_t u = 0; u < kMarkerCount; ++u) {
          for (std::size_t v = 0; v < kMarkerCount; ++v) {
            if (u == v) continue;
            const double e = d - model_distance(u, v);
            if (std::abs(e) > tol) continue;
            const bool has_memory = [&] {
              for (std::size_t id : {u, v}) {
                const IdentityMemory& mem = memory_[id];
                if (mem.valid && stamp_ >= mem.stamp &&
                    to_seconds(stamp_ - mem.stamp) <= config_.identity_memory_s) {
                  return true;
                }
              }
              return false;
            }();
            if (!has_memory) continue;
            bool usable = true;
            const double cost = (e / tol) * (e / tol) + memory_cost(u, pairs_[a].p_E, usable) +
                                memory_cost(v, pairs_[b].p_E, usable);
            if (!usable || cost >= best_cost) continue;
            best_cost = cost;
            best = Assignment{};
            best.left[u] = pairs_[a].left;
            best.right[u] = pairs_[a].right;
            best.left[v] = pairs_[b].left;
            best.right[v] = pairs_[b].right;
          }
        }
      }
    }
  }
  if (!std::isfinite(best_cost)) {
    // One marker: named only by a recent memory that it is clearly closest to (within half the
    // memory gate, and nearer by half the smallest marker spacing than to any other recent
    // memory), so that a lone visible band keeps its name while the instrument hides the other
    // two, but a stray green blob is never named.
    double min_spacing = std::numeric_limits<double>::infinity();
    for (std::size_t u = 0; u < kMarkerCount; ++u) {
      for (std::size_t v = u + 1; v < kMarkerCount; ++v) {
        min_spacing = std::min(min_spacing, model_distance(u, v));
      }
    }
    double best_d = std::numeric_limits<double>::infinity();
    for (const PairCandidate& p : pairs_) {
      std::array<double, kMarkerCount> d{};
      d.fill(std::numeric_limits<double>::infinity());
      for (std::size_t u = 0; u < kMarkerCount; ++u) {
        const IdentityMemory& mem = memory_[u];
        if (mem.valid && stamp_ >= mem.stamp &&
            to_seconds(stamp_ - mem.stamp) <= config_.identity_memory_s) {
          d[u] = (p.p_E - mem.p_E).norm();
        }
      }
      const auto nearest =
          static_cast<std::size_t>(std::min_element(d.begin(), d.end()) - d.begin());
      double second = std::numeric_limits<double>::infinity();
      for (std::size_t u = 0; u < kMarkerCount; ++u) {
        if (u != nearest) second = std::min(second, d[u]);
      }
      if (d[nearest] > 0.5 * config_.identity_memory_gate_m ||
          second < d[nearest] + 0.5 * min_spacing || d[nearest] >= best_d) {
        continue;
      }
      best_d = d[nearest];
      best = Assignment{};
      best.left[nearest] = p.left;
      best.right[nearest] = p.right;
    }
  }
  std::size_t named = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    named += best.left[m] >= 0 && best.right[m] >= 0 ? 1 : 0;
  }
  return named;
}

}  // namespace needlepick
