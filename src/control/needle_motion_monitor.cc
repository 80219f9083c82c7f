#include "control/needle_motion_monitor.h"

namespace needlepick::control {

NeedleMotionMonitor::NeedleMotionMonitor(const NeedleModel& needle,
                                         const StationarityConfig& config, const Pose& X_RE)
    : needle_(needle), replan_motion_m_(config.replan_motion_m), X_RE_(X_RE) {}

void NeedleMotionMonitor::arm(const PerceptionOutput& perception, const Vector3& p_R_mid_at_plan) {
  p_R_mid_at_plan_ = p_R_mid_at_plan;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const Marker3d& m = perception.markers_E[i];
    marker_seen_at_plan_[i] = m.valid && m.p_E.allFinite();
    p_R_markers_at_plan_[i] = X_RE_ * m.p_E;
  }
  moved_frames_ = 0;
}

bool NeedleMotionMonitor::moved(const PerceptionOutput& perception, bool tool_en_route,
                                const Vector3& p_R_tip) {
  if (perception.capture_stamp == checked_stamp_) return moved_frames_ >= kMovedFrames;
  checked_stamp_ = perception.capture_stamp;
  const Vector3 p_R_mid = X_RE_ * (perception.needle.X_EN * needle_.marker_N(MarkerId::kMiddle));
  const bool tool_far = tool_en_route && perception.needle.state == NeedleTrackState::kTracked &&
                        (p_R_tip - p_R_mid).norm() >= kToolNear_m;
  bool away = false;
  if (tool_far) {
    away = (p_R_mid - p_R_mid_at_plan_).norm() > replan_motion_m_;
  } else {
    int moved = 0;
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      const Marker3d& m = perception.markers_E[i];
      if (!m.valid || !marker_seen_at_plan_[i] || !m.p_E.allFinite()) continue;
      if ((X_RE_ * m.p_E - p_R_markers_at_plan_[i]).norm() > kMovedNearTool_m) ++moved;
    }
    away = moved >= kMovedMarkersNearTool;
  }
  moved_frames_ = away ? moved_frames_ + 1 : 0;
  return moved_frames_ >= kMovedFrames;
}

}  // namespace needlepick::control
