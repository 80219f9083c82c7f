// Judging a grasp against its plan, for the evaluation (the paper's categories):
// suture-ready (held where and how it was planned), grasped (held, but not as planned),
// missed near (< 4 mm) or missed far.
#pragma once

#include <string_view>

#include "core/frames.h"
#include "firmware_sim/world/grasp_model.h"

namespace needlepick::sim_world {

enum class GraspOutcome { kSutureReady, kGrasped, kMissedNear, kMissedFar };

/// "suture_ready", "grasped", "missed_near", "missed_far" (the evaluation report's keys).
std::string_view grasp_outcome_slug(GraspOutcome outcome);

struct OutcomeThresholds {
  /// Suture-ready needs the grasp point within this arc length of the planned one.
  /// Unit: m. Default 0.002.
  double suture_ready_arc_m = 0.002;
  /// ... and the needle-plane normal (in the jaw frame) within this angle of the planned one.
  /// Unit: rad. Default 15 deg.
  double suture_ready_plane_rad = 0.2617993877991494;
  /// A miss whose jaw-to-wire gap is below this is "missed near". Unit: m. Default 0.004.
  double missed_near_m = 0.004;
};

/// Throws std::invalid_argument for non-positive thresholds.
void validate(const OutcomeThresholds& thresholds);

/// What the grasp planner intended.
struct PlannedGrasp {
  /// Planned grasp point, arc length from the needle tip. Unit: m.
  double arc_length_m = 0.0;
  /// Planned needle-plane normal z_N in the jaw frame T (unit vector). The plane is oriented:
  /// a needle flipped over (normal reversed) is held the wrong way round for suturing.
  Vector3 n_T_needle = Vector3::UnitZ();

  /// From a planned jaw pose and the needle pose it was planned for (any common frame).
  static PlannedGrasp from_poses(double arc_length_m, const Pose& X_WT_planned, const Pose& X_WN);
};

struct GraspAssessment {
  GraspOutcome outcome = GraspOutcome::kMissedFar;
  /// Held at all (suture-ready grasps count as grasped).
  bool grasped = false;
  bool suture_ready = false;
  /// Grasp point minus planned point, along the arc; 0 for a miss. Unit: m.
  double arc_error_m = 0.0;
  /// Angle between the actual and planned needle-plane normals in T; 0 for a miss. Unit: rad.
  double plane_error_rad = 0.0;
  /// Gap between jaws and wire (0 when grasped). Unit: m.
  double miss_distance_m = 0.0;
};

GraspAssessment assess_grasp(const GraspReport& report, const PlannedGrasp& plan,
                             const OutcomeThresholds& thresholds = {});

}  // namespace needlepick::sim_world
