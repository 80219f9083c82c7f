#include "control/grasp_verifier.h"

namespace needlepick::control {

std::string_view grasp_verdict_name(GraspVerdict verdict) {
  switch (verdict) {
    case GraspVerdict::kWaiting:
      return "waiting";
    case GraspVerdict::kLifted:
      return "lifted";
    case GraspVerdict::kNotLifted:
      return "not_lifted";
    case GraspVerdict::kNoView:
      return "no_view";
  }
  return "unknown";
}

GraspVerifier::GraspVerifier(const NeedleModel& needle, const Pose& X_RE, const Vector3& up_R,
                             double lift_m, double needle_max_age_s)
    : needle_(needle),
      X_RE_(X_RE),
      up_R_(up_R),
      lift_m_(lift_m),
      needle_max_age_s_(needle_max_age_s) {}

void GraspVerifier::arm(const PerceptionOutput* perception, const Pose& X_RN_plan) {
  X_RN_plan_ = X_RN_plan;
  marker_seen_at_grasp_ = {};
  if (perception == nullptr) return;
  for (std::size_t i = 0; i < kMarkerCount; ++i) {
    const Marker3d& m = perception->markers_E[i];
    marker_seen_at_grasp_[i] = m.valid;
    p_R_markers_at_grasp_[i] = X_RE_ * m.p_E;
  }
}

GraspVerdict GraspVerifier::check(Timestamp now, const PerceptionOutput* perception,
                                  Timestamp lifted_at) const {
  bool decided = false;
  bool lifted = false;
  bool contradicted = false;
  if (perception != nullptr && to_seconds(now - perception->capture_stamp) <= needle_max_age_s_ &&
      perception->capture_stamp >= lifted_at) {
    for (std::size_t i = 0; i < kMarkerCount; ++i) {
      const Marker3d& m = perception->markers_E[i];
      if (!m.valid) continue;
      const Vector3 p_R_before =
          marker_seen_at_grasp_[i]
              ? p_R_markers_at_grasp_[i]
              : Vector3(X_RN_plan_ * needle_.marker_N(static_cast<MarkerId>(i)));
      const Vector3 d_R = X_RE_ * m.p_E - p_R_before;
      const double rise_m = d_R.dot(up_R_);
      const double sideways_m = (d_R - rise_m * up_R_).norm();
      decided = true;
      if (sideways_m > kSidewaysMax_m) {
        contradicted = true;
      } else if (rise_m >= kRiseFraction * lift_m_ &&
                 rise_m <= (2.0 - kRiseFraction) * lift_m_ + kSidewaysMax_m) {
        lifted = true;
      }
    }
    if (contradicted) lifted = false;
  }
  if (!decided && to_seconds(now - lifted_at) < kNoViewTimeout_s) return GraspVerdict::kWaiting;
  if (lifted || lift_m_ == 0.0) return GraspVerdict::kLifted;
  return decided ? GraspVerdict::kNotLifted : GraspVerdict::kNoView;
}

}  // namespace needlepick::control
