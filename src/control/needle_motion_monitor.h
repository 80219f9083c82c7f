// Moved-needle detection between a grasp plan and the closure: an assistant may move the needle
// while the tool is on its way, and closing where it was is a certain miss.
//
// A displacement counts only when it persists over consecutive frames. While the tool is still
// far (on its way to the pre-grasp) the estimated needle is compared with the plan's. Nearer (at
// the pre-grasp and on the final approach) the jaws partly cover the bands and shift their
// centroids, which must not read as motion; there, at least two triangulated markers must have
// moved by several band lengths. All positions are true coordinates in R (from the camera).
#pragma once

#include <array>

#include "control/task_config.h"
#include "core/frames.h"
#include "core/time.h"
#include "vision/needle_model.h"
#include "vision/perception.h"

namespace needlepick::control {

/// Compares each new needle estimate with the one a grasp was planned for.
class NeedleMotionMonitor {
 public:
  /// Consecutive frames that must show the needle away from where the grasp was planned.
  static constexpr int kMovedFrames = 3;
  /// Near the needle a marker counts as moved when its triangulated centre is this far from
  /// where it was at the plan: a jaw covering part of a 2 mm band shifts its centroid by at most
  /// half the band, a needle moved by the assistant by centimetres. Unit: m.
  static constexpr double kMovedNearTool_m = 0.004;
  /// ... and at least this many markers must have moved (a rigid motion moves all of them, a
  /// partial occlusion one).
  static constexpr int kMovedMarkersNearTool = 2;
  /// A tool within this distance of the middle marker may be covering part of the bands. Unit: m.
  static constexpr double kToolNear_m = 0.015;

  /// `X_RE`: the left camera in R. Keeps a reference to `needle`; uses `replan_motion_m`.
  NeedleMotionMonitor(const NeedleModel& needle, const StationarityConfig& config,
                      const Pose& X_RE);

  /// At the plan: the estimate it was made from and its middle marker (R).
  void arm(const PerceptionOutput& perception, const Vector3& p_R_mid_at_plan);

  /// One step with a fresh needle estimate: whether the needle has been away from the plan's for
  /// kMovedFrames frames. `tool_en_route`: the tool is on its way to the pre-grasp;
  /// `p_R_tip`: the corrected tool tip. The same frame again repeats the last answer.
  bool moved(const PerceptionOutput& perception, bool tool_en_route, const Vector3& p_R_tip);

  /// The needle's middle marker when the grasp was planned (R).
  const Vector3& p_R_mid_at_plan() const { return p_R_mid_at_plan_; }

 private:
  const NeedleModel& needle_;
  double replan_motion_m_;
  Pose X_RE_;
  Vector3 p_R_mid_at_plan_ = Vector3::Zero();
  std::array<Vector3, kMarkerCount> p_R_markers_at_plan_{};
  std::array<bool, kMarkerCount> marker_seen_at_plan_{};
  int moved_frames_ = 0;
  Timestamp checked_stamp_{-1};
};

}  // namespace needlepick::control
