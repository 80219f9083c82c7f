#include "firmware_sim/world/grasp_outcome.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace needlepick::sim_world {

std::string_view grasp_outcome_slug(GraspOutcome outcome) {
  switch (outcome) {
    case GraspOutcome::kSutureReady:
      return "suture_ready";
    case GraspOutcome::kGrasped:
      return "grasped";
    case GraspOutcome::kMissedNear:
      return "missed_near";
    case GraspOutcome::kMissedFar:
      return "missed_far";
  }
  return "missed_far";
}

void validate(const OutcomeThresholds& t) {
  if (!(t.suture_ready_arc_m > 0.0) || !(t.suture_ready_plane_rad > 0.0) ||
      !(t.missed_near_m > 0.0)) {
    throw std::invalid_argument("grasp outcome thresholds must be > 0");
  }
}

PlannedGrasp PlannedGrasp::from_poses(double arc_length_m, const Pose& X_WT_planned,
                                      const Pose& X_WN) {
  PlannedGrasp plan;
  plan.arc_length_m = arc_length_m;
  plan.n_T_needle = (X_WT_planned.inverse() * X_WN).linear().col(2);
  return plan;
}

GraspAssessment assess_grasp(const GraspReport& report, const PlannedGrasp& plan,
                             const OutcomeThresholds& thresholds) {
  GraspAssessment a;
  if (!report.grasped) {
    a.miss_distance_m = report.miss_distance_m;
    a.outcome = report.miss_distance_m < thresholds.missed_near_m ? GraspOutcome::kMissedNear
                                                                  : GraspOutcome::kMissedFar;
    return a;
  }
  a.grasped = true;
  a.arc_error_m = report.arc_length_m - plan.arc_length_m;
  const double cosine = report.n_T_needle.normalized().dot(plan.n_T_needle.normalized());
  a.plane_error_rad = std::acos(std::clamp(cosine, -1.0, 1.0));
  a.suture_ready = std::abs(a.arc_error_m) <= thresholds.suture_ready_arc_m &&
                   a.plane_error_rad <= thresholds.suture_ready_plane_rad;
  a.outcome = a.suture_ready ? GraspOutcome::kSutureReady : GraspOutcome::kGrasped;
  return a;
}

}  // namespace needlepick::sim_world
