#include "vision/marker_tracker.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace needlepick {
namespace {

/// Greenness at which a blob counts as fully confident. Typical marker bands score 0.2–0.5.
constexpr double kConfidentGreenness = 0.25;

double gaussian_score(double x, double scale) { return std::exp(-0.5 * (x / scale) * (x / scale)); }

std::array<int, kMarkerCount>& chosen_in(MarkerAssignment& a, std::size_t eye) {
  return eye == kLeftEye ? a.left : a.right;
}
std::array<double, kMarkerCount>& innovation_in(MarkerAssignment& a, std::size_t eye) {
  return eye == kLeftEye ? a.innovation_left : a.innovation_right;
}

}  // namespace

MarkerTracker::MarkerTracker(const StereoRig& rig, const NeedleModel& model,
                             const Triangulator& triangulator,
                             const MarkerDetectorConfig& detector_config,
                             const MarkerTrackerConfig& config)
    : config_(config),
      detector_(detector_config),
      matcher_(rig, triangulator, config),
      identifier_(model, config),
      reacquisition_(rig, triangulator, config.reacquire_half_px) {
  validate(config);
  manual_ = config.initialisation == "manual";
  for (auto& eye_tracks : tracks_) {
    for (MarkerTrack& t : eye_tracks) t = MarkerTrack(config);
  }
}

void MarkerTracker::reset() {
  for (auto& eye_tracks : tracks_) {
    for (MarkerTrack& t : eye_tracks) t.reset();
  }
  identifier_.reset();
  frames_with_lost_ = 0;
  unpaired_frames_ = {};
  have_stamp_ = false;
  rois_pending_ = false;
}

void MarkerTracker::initialise_from_rois(const std::array<cv::Rect, kMarkerCount>& left_rois,
                                         const std::array<cv::Rect, kMarkerCount>& right_rois) {
  reset();
  rois_[kLeftEye] = left_rois;
  rois_[kRightEye] = right_rois;
  rois_pending_ = true;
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
  for (auto& eye_tracks : tracks_) {
    for (MarkerTrack& t : eye_tracks) t.predict(dt);
  }
  if (rois_pending_) {
    rois_pending_ = false;
    roi_search(left, right, out);
    out.search = SearchMode::kRois;
  } else if (manual_) {
    out.search = step_manual(left, right, out);
  } else {
    out.search = step_automatic(left, right, out);
  }
  out.mode = tracker_mode(out.search);
  if (out.search != SearchMode::kNone) drop_inconsistent_tracks(out);
}

SearchMode MarkerTracker::step_manual(const cv::Mat& left, const cv::Mat& right,
                                      StereoObservation& out) {
  bool any = false;
  bool all_alive = true;
  for (const auto& eye_tracks : tracks_) {
    for (const MarkerTrack& t : eye_tracks) {
      any = any || t.initialised();
      all_alive = all_alive && t.alive();
    }
  }
  if (!any) return SearchMode::kNone;
  track_in_windows(left, right, true, out);
  return all_alive ? SearchMode::kPredictedWindows : SearchMode::kGrownWindows;
}

SearchMode MarkerTracker::step_automatic(const cv::Mat& left, const cv::Mat& right,
                                         StereoObservation& out) {
  bool all_alive = true;
  bool any_stereo_alive = false;
  bool any_alive = false;
  std::size_t stereo_alive = 0;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const bool l = tracks_[kLeftEye][m].alive(), r = tracks_[kRightEye][m].alive();
    all_alive = all_alive && l && r;
    any_stereo_alive = any_stereo_alive || (l && r);
    any_alive = any_alive || l || r;
    stereo_alive += l && r ? 1 : 0;
  }
  frames_with_lost_ = all_alive ? 0 : frames_with_lost_ + 1;
  const bool periodic_full =
      !all_alive && frames_with_lost_ % config_.full_search_every_frames == 0;
  const bool windowed =
      all_alive || (any_stereo_alive && reacquisition_.plan(tracks_, identifier_.has_triple(),
                                                            identifier_.triple_E(), left.size()));
  // The periodic whole-image search (in case the rigid prediction of a lost marker is off)
  // replaces the windowed tracking only when it identifies more markers than are tracked:
  // a whole-image search cannot name a lone marker, the windows can.
  WholeSearch whole;
  bool use_whole = !windowed;
  if (windowed && periodic_full) use_whole = search_whole_images(left, right, whole) > stereo_alive;
  if (!use_whole) {
    whole.current = false;  // the windows overwrite blobs_
    if (track_in_windows(left, right, false, out)) return SearchMode::kPredictedWindows;
  }
  // Every marker hidden in at least one eye (the instrument between the eyes' lines of sight),
  // some still seen by one eye: the whole images name nothing, but those tracks keep their
  // identities and give the needle estimator their rays. Only for as long as identities are
  // remembered (a one-eye track has nothing to check it against). Whole images are searched
  // every such frame, so a stereo pair the search can name (three markers, or one near where it
  // was last triangulated) takes over at once.
  if (any_alive && identifier_.has_triple() && identifier_.any_recent(stamp_)) {
    const std::size_t named = whole.current ? whole.named : search_whole_images(left, right, whole);
    if (named == 0) {
      whole.current = false;
      if (track_in_windows(left, right, false, out, true)) return SearchMode::kOneEyeWindows;
    }
  }
  if (!whole.current) search_whole_images(left, right, whole);
  build_observation(whole.assignment, false, out);
  update_tracks(whole.assignment, true);
  return SearchMode::kWholeImages;
}

void MarkerTracker::drop_inconsistent_tracks(const StereoObservation& out) {
  // A marker tracked in both eyes whose pair keeps failing the epipolar and geometry checks is
  // following two different things (after a camera outage during which the needle moved, each
  // eye's window can lock onto another band): neither track counts as alive any more, so the
  // marker is re-acquired (and, if every marker goes, the images searched whole) instead of
  // staying unpaired for ever.
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    MarkerTrack& l = tracks_[kLeftEye][m];
    MarkerTrack& r = tracks_[kRightEye][m];
    // A band partly hidden in one eye is not paired on purpose; both eyes still see it.
    const bool truncated = out.markers[m].left.truncated || out.markers[m].right.truncated;
    if (!(l.alive() && r.alive()) || out.markers[m].stereo || truncated) {
      unpaired_frames_[m] = 0;
      continue;
    }
    if (++unpaired_frames_[m] > config_.max_coast_frames) {
      l.lose();
      r.lose();
      unpaired_frames_[m] = 0;
    }
  }
}

void MarkerTracker::associate_in_windows(std::size_t eye, std::array<int, kMarkerCount>& chosen,
                                         std::array<double, kMarkerCount>& innovation,
                                         std::size_t skip) const {
  struct Option {
    double distance;
    std::size_t marker;
    int blob;
    bool reacquiring;
  };
  std::array<Option, kMarkerCount * 16> options{};
  std::size_t n_options = 0;
  const std::vector<MarkerBlob>& blobs = blobs_[eye];
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const MarkerTrack& t = tracks_[eye][m];
    chosen[m] = -1;
    innovation[m] = 0.0;
    if (m == skip) continue;
    const bool reacquiring = !manual_ && !t.alive() && reacquisition_.active(eye, m);
    if (!t.initialised() || (!manual_ && !t.alive() && !reacquiring)) continue;
    const double gate = (manual_ && !t.alive()) ? config_.max_window_half_px
                        : reacquiring           ? reacquisition_.half_px() * std::sqrt(2.0)
                                                : t.gate_px();
    const cv::Point2d centre = reacquiring ? reacquisition_.centre_px(eye, m) : t.predicted_px();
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

void MarkerTracker::detect_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                                      MarkerAssignment& assignment) {
  for (std::size_t e = 0; e < 2; ++e) {
    windows_.clear();
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      const MarkerTrack& t = tracks_[e][m];
      const bool search = t.initialised() && (manual || t.alive());
      windows_.push_back(search   ? t.window(manual && !t.alive())
                         : manual ? cv::Rect()
                                  : reacquisition_.window(e, m));
    }
    detector_.detect_in_windows(e == kLeftEye ? left : right, windows_, blobs_[e]);
    associate_in_windows(e, chosen_in(assignment, e), innovation_in(assignment, e));
  }
}

bool MarkerTracker::track_in_windows(const cv::Mat& left, const cv::Mat& right, bool manual,
                                     StereoObservation& out, bool one_eye_only) {
  // Without a stereo marker there is no rigid prediction: only live tracks are followed.
  if (one_eye_only) reacquisition_.clear();
  MarkerAssignment assignment;
  detect_in_windows(left, right, manual, assignment);
  bool consistent =
      build_observation(assignment, true, out) || drop_least_expected(assignment, out);
  if (!manual && !one_eye_only && consistent && out.stereo_count == 0) {
    consistent = retry_without_youngest(assignment, out);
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
    update_tracks(MarkerAssignment{}, false);
    return true;
  }
  update_tracks(assignment, false);
  return true;
}

bool MarkerTracker::drop_least_expected(MarkerAssignment& assignment, StereoObservation& out) {
  // A pair that contradicts the model's distances is usually one marker gone wrong (a band
  // partly hidden, or a window that caught the instrument's reflection): the markers that agree
  // with their predictions are kept, dropping the least expected one at a time.
  for (std::size_t drops = 0; drops + 1 < kMarkerCount; ++drops) {
    double worst = -1.0;
    std::size_t worst_m = kMarkerCount;
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      if (assignment.left[m] < 0 && assignment.right[m] < 0) continue;
      double surprise = 0.0;
      for (std::size_t e = 0; e < 2; ++e) {
        const MarkerTrack& t = tracks_[e][m];
        // A marker being re-acquired is the least trusted: its prediction is the rigid guess.
        surprise =
            std::max(surprise, t.alive() ? innovation_in(assignment, e)[m] / t.gate_px() : 1e3);
      }
      // ... and so is a band of unequal length in the two eyes (partly hidden in one).
      if (assignment.left[m] >= 0 && assignment.right[m] >= 0) {
        const double l = blobs_[kLeftEye][static_cast<std::size_t>(assignment.left[m])].length_px;
        const double r = blobs_[kRightEye][static_cast<std::size_t>(assignment.right[m])].length_px;
        surprise += 10.0 * std::abs(l - r) / std::max({l, r, 1e-9});
      }
      if (surprise > worst) {
        worst = surprise;
        worst_m = m;
      }
    }
    if (worst_m == kMarkerCount) return false;
    assignment.left[worst_m] = -1;
    assignment.right[worst_m] = -1;
    if (build_observation(assignment, true, out)) return true;
  }
  return false;
}

bool MarkerTracker::retry_without_youngest(MarkerAssignment& assignment, StereoObservation& out) {
  // Nothing paired, one marker seen by the left eye only and another by the right eye only:
  // the younger of the two one-eye tracks has usually taken the blob the other marker's second
  // eye should have (a hidden marker re-acquired on its visible neighbour). Without it, that
  // eye is associated again.
  std::array<bool, 2> one_eye_somewhere{};
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const bool l = assignment.left[m] >= 0, r = assignment.right[m] >= 0;
    if (l != r) one_eye_somewhere[l ? kLeftEye : kRightEye] = true;
  }
  if (!one_eye_somewhere[kLeftEye] || !one_eye_somewhere[kRightEye]) return true;
  std::size_t young_eye = 0;
  std::size_t young_m = kMarkerCount;
  int youngest = std::numeric_limits<int>::max();
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    const bool l = assignment.left[m] >= 0, r = assignment.right[m] >= 0;
    if (l == r) continue;
    const std::size_t e = l ? kLeftEye : kRightEye;
    const int age = tracks_[e][m].age_frames();
    if (age < youngest) {
      youngest = age;
      young_eye = e;
      young_m = m;
    }
  }
  MarkerAssignment retry = assignment;
  associate_in_windows(young_eye, chosen_in(retry, young_eye), innovation_in(retry, young_eye),
                       young_m);
  StereoObservation again;
  if (build_observation(retry, true, again) && again.stereo_count > 0) {
    assignment = retry;
    out = again;
    return true;
  }
  return build_observation(assignment, true, out);
}

void MarkerTracker::roi_search(const cv::Mat& left, const cv::Mat& right, StereoObservation& out) {
  MarkerAssignment assignment;
  std::vector<MarkerBlob> found;
  for (std::size_t e = 0; e < 2; ++e) {
    blobs_[e].clear();
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      detector_.detect_in_windows(e == kLeftEye ? left : right, {rois_[e][m]}, found);
      if (found.empty()) continue;
      const auto largest = std::max_element(
          found.begin(), found.end(),
          [](const MarkerBlob& a, const MarkerBlob& b) { return a.area_px < b.area_px; });
      chosen_in(assignment, e)[m] = static_cast<int>(blobs_[e].size());
      blobs_[e].push_back(*largest);
    }
  }
  build_observation(assignment, false, out);
  update_tracks(assignment, true);
}

void MarkerTracker::observe_in_eyes(std::size_t m, const MarkerAssignment& a,
                                    StereoMarkerObservation& o) const {
  for (std::size_t e = 0; e < 2; ++e) {
    const int idx = e == kLeftEye ? a.left[m] : a.right[m];
    if (idx < 0) continue;
    const MarkerBlob& blob = blobs_[e][static_cast<std::size_t>(idx)];
    const double innovation = e == kLeftEye ? a.innovation_left[m] : a.innovation_right[m];
    MarkerObservation& mo = e == kLeftEye ? o.left : o.right;
    mo.found = true;
    mo.p_px = blob.centroid_px;
    mo.area_px = blob.area_px;
    mo.length_px = blob.length_px;
    mo.axis = blob.axis;
    mo.confidence = std::min(1.0, blob.greenness / kConfidentGreenness) *
                    gaussian_score(innovation, tracks_[e][m].gate_px());
  }
}

bool MarkerTracker::build_observation(const MarkerAssignment& a, bool check_geometry,
                                      StereoObservation& out) {
  out.markers = {};
  out.stereo_count = 0;
  truncated_now_ = {};
  out.candidates_left = blobs_[kLeftEye].size();
  out.candidates_right = blobs_[kRightEye].size();
  pair_left_.clear();
  pair_right_.clear();
  std::array<int, kMarkerCount> slot{-1, -1, -1};
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    StereoMarkerObservation& o = out.markers[m];
    observe_in_eyes(m, a, o);
    if (o.left.found && o.right.found &&
        pair_is_whole(m, blobs_[kLeftEye][static_cast<std::size_t>(a.left[m])],
                      blobs_[kRightEye][static_cast<std::size_t>(a.right[m])], o)) {
      slot[m] = static_cast<int>(pair_left_.size());
      pair_left_.push_back(o.left.p_px);
      pair_right_.push_back(o.right.p_px);
    }
  }
  matcher_.triangulate(pair_left_, pair_right_, matched_);
  std::array<bool, kMarkerCount> ok{};
  std::array<Vector3, kMarkerCount> p_E;
  for (std::size_t m = 0; m < kMarkerCount; ++m) {
    if (slot[m] < 0) continue;
    const MatchedPair& pair = matched_[static_cast<std::size_t>(slot[m])];
    out.markers[m].epipolar_error_px = pair.epipolar_px;
    ok[m] = pair.ok;
    p_E[m] = pair.p_E;
  }
  std::array<double, kMarkerCount> worst_distance_error{};
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    for (std::size_t j = i + 1; j < kMarkerCount; ++j) {
      if (!ok[i] || !ok[j]) continue;
      const double err = std::abs((p_E[i] - p_E[j]).norm() - identifier_.model_distance_m(i, j));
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
    identifier_.remember(m, p_E[m], stamp_);
  }
  if (out.stereo_count == kMarkerCount) identifier_.remember_triple(p_E);
  return true;
}

bool MarkerTracker::pair_is_whole(std::size_t m, const MarkerBlob& left, const MarkerBlob& right,
                                  StereoMarkerObservation& o) {
  const std::optional<Eye> hidden = matcher_.partly_hidden_eye(
      left.length_px, right.length_px, tracks_[kLeftEye][m].whole_length_px(),
      tracks_[kRightEye][m].whole_length_px());
  if (!hidden) return true;
  const bool left_short = *hidden == Eye::kLeft;
  (left_short ? o.left : o.right).truncated = true;
  truncated_now_[left_short ? kLeftEye : kRightEye][m] = true;
  return false;
}

void MarkerTracker::update_tracks(const MarkerAssignment& a, bool reinitialise) {
  for (std::size_t e = 0; e < 2; ++e) {
    for (std::size_t m = 0; m < kMarkerCount; ++m) {
      MarkerTrack& t = tracks_[e][m];
      const int idx = e == kLeftEye ? a.left[m] : a.right[m];
      if (idx < 0) {
        t.miss();
        continue;
      }
      const MarkerBlob& blob = blobs_[e][static_cast<std::size_t>(idx)];
      t.update(blob, t.continued_by(blob, reinitialise), truncated_now_[e][m]);
    }
  }
}

std::size_t MarkerTracker::search_whole_images(const cv::Mat& left, const cv::Mat& right,
                                               WholeSearch& whole) {
  detector_.detect(left, blobs_[kLeftEye]);
  detector_.detect(right, blobs_[kRightEye]);
  matcher_.candidate_pairs(blobs_[kLeftEye], blobs_[kRightEye], pairs_);
  whole.assignment = identifier_.identify(pairs_, stamp_);
  whole.named = whole.assignment.paired_count();
  whole.current = true;
  return whole.named;
}

}  // namespace needlepick
