// Scoring of one tracking method against the renderer's ground truth, frame by frame: which
// markers were found and how far from the truth, whether the needle pose implies all three
// markers correctly ("fully tracked"), how many frames a marker takes to be found again after
// it reappears, and the per-frame work time. Part of the tracking benchmark (tracking_bench.h);
// the thresholds are docs/tracking.md's.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

#include "core/frames.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "vision/needle_estimator.h"
#include "vision/needle_model.h"
#include "vision/triangulator.h"

namespace needlepick::bench {

// Ground-truth thresholds of the evaluation. A marker counts as hidden when less than half of
// its band is visible in either eye: then no method can be expected to find its centroid, and
// any "detection" is either a guess or the occluder. A found marker is "correct" within 2 mm,
// well beyond every method's noise at 80 mm but below the 9.1 mm spacing of the markers, so a
// tracker stuck on the instrument or on a neighbouring band is never counted as recovered.
inline constexpr double kHiddenBelowVisibility = 0.5;
inline constexpr double kPartlyHiddenBelowVisibility = 0.95;
inline constexpr double kCorrectWithin_m = 0.002;

/// {"count","mean","median","p95","p99","max"} of `v` times `scale` (null when empty: nlohmann
/// writes NaN as null, which says "no data" rather than inventing a number).
nlohmann::json summary(const std::vector<double>& v, double scale);

/// n / of; NaN when `of` is 0.
double fraction(std::size_t n, std::size_t of);

/// Ground truth of one frame, as the scoring needs it.
struct FrameTruth {
  std::int64_t index = 0;
  std::array<Vector3, kMarkerCount> p_E_markers{};
  Pose X_EN = Pose::Identity();
  std::array<bool, kMarkerCount> hidden{};
  std::array<bool, kMarkerCount> partly_hidden{};
  bool any_hidden = false;
};

/// The truth of a rendered frame: a marker is hidden when less than kHiddenBelowVisibility of
/// its band is visible in either eye (or the needle is not in the scene), partly hidden below
/// kPartlyHiddenBelowVisibility.
FrameTruth frame_truth(const sim_world::RenderTruth& truth);

/// Frames from a reappearance to the first correct detection; reappearances that end hidden
/// again, or with the sequence, before any correct detection count as not recovered.
class RecoveryCounter {
 public:
  /// One frame: whether the tracked thing is hidden in it and whether it was found correctly.
  void add(std::int64_t frame, bool hidden, bool correct);
  /// summary() of the recovery frames plus "events", "not_recovered" and "within_2_frames".
  nlohmann::json report() const;

 private:
  bool was_hidden_ = false;
  std::int64_t pending_from_ = -1;
  std::size_t not_recovered_ = 0;
  std::vector<double> frames_;
};

/// Everything the benchmark reports about one method, accumulated frame by frame.
class MethodScore {
 public:
  /// Scores one frame. `model`: gives the markers' positions implied by a needle pose ("fully
  /// tracked" frames); `work_s`: the method's own work on the frame. Unit: s.
  void add(const FrameTruth& truth, const NeedleModel& model, const Markers3d& markers,
           const NeedleEstimate& needle, double work_s);

  /// Frames scored per second of work (0 before any work).
  double pairs_per_s() const;

  /// The method's object of the report (the fields docs/tracking.md describes).
  nlohmann::json report() const;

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

}  // namespace needlepick::bench
