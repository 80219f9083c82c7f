#include "bench/tracking_score.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>

#include "core/statistics.h"

namespace needlepick::bench {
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

FrameTruth frame_truth(const sim_world::RenderTruth& truth) {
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

void RecoveryCounter::add(std::int64_t frame, bool hidden, bool correct) {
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
nlohmann::json RecoveryCounter::report() const {
  const std::size_t unfinished = not_recovered_ + (pending_from_ >= 0 ? 1 : 0);
  const auto within_2 = static_cast<std::size_t>(
      std::count_if(frames_.begin(), frames_.end(), [](double f) { return f <= 2.0; }));
  nlohmann::json j = summary(frames_, 1.0);
  j["events"] = frames_.size() + unfinished;
  j["not_recovered"] = unfinished;
  j["within_2_frames"] = within_2;
  return j;
}

void MethodScore::add(const FrameTruth& truth, const NeedleModel& model, const Markers3d& markers,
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

double MethodScore::pairs_per_s() const {
  double total = 0.0;
  for (double w : work_s_) total += w;
  return total > 0.0 ? static_cast<double>(frames_) / total : 0.0;
}

nlohmann::json MethodScore::report() const {
  const nlohmann::json errors = summary(errors_m_, 1e3);
  const nlohmann::json needle_position = summary(needle_position_m_, 1e3);
  const nlohmann::json needle_normal = summary(needle_normal_rad_, 180.0 / std::numbers::pi);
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
  return {{"pairs_per_s", pairs_per_s()},
          {"detected_fraction", fraction(detected_, frames_)},
          {"correct_fraction", fraction(correct_, frames_)},
          {"detected_fraction_unoccluded", fraction(detected_unoccluded_, unoccluded_frames_)},
          {"marker_error_mm", errors},
          {"wrong_marker_detections", wrong_},
          {"needle_position_error_mm", needle_position},
          {"needle_normal_error_deg", needle_normal},
          {"needle_normal_error_deg_three_markers",
           summary(needle_normal_tracked_rad_, 180.0 / std::numbers::pi)},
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

}  // namespace needlepick::bench
