// Grasp verification after the lift: the needle must have risen with the jaws. Any marker seen
// after the lift is compared with where it was at the closure (or, if it was hidden then, where
// the plan's needle pose put it): risen by about the lift, straight up. A needle the assistant
// moved meanwhile goes elsewhere and must not pass for a lifted one; and jaws that may hold the
// needle are never opened without a view that shows they do not. True coordinates in R.
#pragma once

#include <array>
#include <string_view>

#include "core/frames.h"
#include "core/time.h"
#include "vision/needle_model.h"
#include "vision/perception.h"

namespace needlepick::control {

enum class GraspVerdict {
  kWaiting,    // no view of the needle since the lift yet
  kLifted,     // it rose with the jaws (or there is no lift to check)
  kNotLifted,  // seen, and not risen with the jaws
  kNoView,     // no view for kNoViewTimeout_s: undecidable
};
std::string_view grasp_verdict_name(GraspVerdict verdict);

/// Decides from the markers seen after the lift whether the jaws hold the needle.
class GraspVerifier {
 public:
  /// A lifted needle rose by at least this fraction of the lift (and at most 2 − it).
  static constexpr double kRiseFraction = 0.5;
  /// ... and moved sideways by less than this (it rises straight up with the jaws). Unit: m.
  static constexpr double kSidewaysMax_m = 0.003;
  /// Without any view of the needle after the lift, wait this long for one (an occlusion of up
  /// to a second, then re-acquisition) before giving up. Unit: s.
  static constexpr double kNoViewTimeout_s = 2.5;

  /// `X_RE`: the left camera in R; `up_R`: the workspace's up in R; `lift_m`: how far the jaws
  /// rise; `needle_max_age_s`: the oldest frame that counts. Keeps a reference to `needle`.
  GraspVerifier(const NeedleModel& needle, const Pose& X_RE, const Vector3& up_R, double lift_m,
                double needle_max_age_s);

  /// At the closure: the markers seen then (`perception` may be nullptr) and the needle pose the
  /// grasp was planned for, the fallback for a marker hidden at the closure.
  void arm(const PerceptionOutput* perception, const Pose& X_RN_plan);

  /// After the lift, which ended at `lifted_at`: the verdict at `now` from `perception` (only a
  /// current frame captured since `lifted_at` counts).
  GraspVerdict check(Timestamp now, const PerceptionOutput* perception, Timestamp lifted_at) const;

 private:
  const NeedleModel& needle_;
  Pose X_RE_;
  Vector3 up_R_;
  double lift_m_;
  double needle_max_age_s_;
  Pose X_RN_plan_ = Pose::Identity();
  std::array<Vector3, kMarkerCount> p_R_markers_at_grasp_{};
  std::array<bool, kMarkerCount> marker_seen_at_grasp_{};
};

}  // namespace needlepick::control
