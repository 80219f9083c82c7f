#include "control/tool_correction.h"

namespace needlepick::control {

ToolCorrection::ToolCorrection(const PsmModel& model, const ToolLoopConfig& config,
                               const Pose& X_RE)
    : model_(model), config_(config), X_ER_(X_RE.inverse()), X_RE_(X_RE) {}

Vector3 ToolCorrection::tool_band_Rk(const JointPositions& q) const {
  const Pose X_RkT = model_.forward_tool_tip(q);
  const Vector3 p_Rk_hinge = X_RkT * Vector3(0.0, 0.0, -config_.jaw_length_m);
  const Vector3 p_Rk_wrist = model_.frames(q)[4].translation();
  return 0.5 * (p_Rk_wrist + p_Rk_hinge);
}

Vector3 ToolCorrection::predicted_tool_band_E(const JointPositions& q) const {
  return X_ER_ * (tool_band_Rk(q) + delta_R());
}

bool ToolCorrection::update(Timestamp now, const ToolMarkerObservation* tool,
                            const PerceptionOutput* perception,
                            const JointPositions& q_at_capture) {
  if (!config_.enabled) return false;
  if (valid_ && to_seconds(now - stamp_) > config_.max_age_s) valid_ = false;
  if (tool == nullptr || !tool->found || !tool->p_E.allFinite()) return false;
  if (perception == nullptr ||
      to_seconds(now - perception->capture_stamp) > config_.max_frame_age_s) {
    return false;
  }
  const Vector3 measured_R = (X_RE_ * tool->p_E) - tool_band_Rk(q_at_capture);
  if (!measured_R.allFinite() || measured_R.norm() > config_.max_correction_m) return false;
  if (!valid_) {
    delta_R_ = measured_R;
  } else {
    delta_R_ += config_.filter_gain * (measured_R - delta_R_);
  }
  valid_ = true;
  stamp_ = now;
  ++observations_;
  return true;
}

}  // namespace needlepick::control
