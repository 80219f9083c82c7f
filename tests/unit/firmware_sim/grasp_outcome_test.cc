#include "firmware_sim/world/grasp_outcome.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <numbers>
#include <random>

#include "scene_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using needlepick::sim_world::testing::kDeg;

namespace {

GraspReport held_at(double s, const Vector3& n_T) {
  GraspReport r;
  r.grasped = true;
  r.arc_length_m = s;
  r.n_T_needle = n_T.normalized();
  return r;
}

GraspReport missed_by(double gap) {
  GraspReport r;
  r.grasped = false;
  r.miss_distance_m = gap;
  return r;
}

Vector3 tilted(double angle_rad) {
  return Eigen::AngleAxisd(angle_rad, Vector3::UnitX()) * Vector3::UnitZ();
}

}  // namespace

TEST_CASE("Outcome categories on constructed reports", "[firmware_sim][outcome]") {
  const PlannedGrasp plan{0.0173, Vector3::UnitZ()};
  const OutcomeThresholds th;

  GraspAssessment a = assess_grasp(held_at(0.0173 + 0.0015, tilted(10 * kDeg)), plan, th);
  CHECK(a.outcome == GraspOutcome::kSutureReady);
  CHECK(a.grasped);
  CHECK(a.suture_ready);
  CHECK(a.arc_error_m == Approx(0.0015));
  CHECK(a.plane_error_rad == Approx(10 * kDeg));

  a = assess_grasp(held_at(0.0173 - 0.0025, Vector3::UnitZ()), plan, th);
  CHECK(a.outcome == GraspOutcome::kGrasped);
  CHECK(a.grasped);
  CHECK_FALSE(a.suture_ready);
  CHECK(a.arc_error_m == Approx(-0.0025));

  a = assess_grasp(held_at(0.0173, tilted(16 * kDeg)), plan, th);
  CHECK(a.outcome == GraspOutcome::kGrasped);
  CHECK(a.plane_error_rad == Approx(16 * kDeg));

  // Flipped over: the plane is the same but the needle is held the wrong way round.
  a = assess_grasp(held_at(0.0173, -Vector3::UnitZ()), plan, th);
  CHECK(a.outcome == GraspOutcome::kGrasped);
  CHECK(a.plane_error_rad == Approx(std::numbers::pi));

  a = assess_grasp(missed_by(0.0039), plan, th);
  CHECK(a.outcome == GraspOutcome::kMissedNear);
  CHECK_FALSE(a.grasped);
  CHECK(a.miss_distance_m == Approx(0.0039));
  CHECK(assess_grasp(missed_by(0.0041), plan, th).outcome == GraspOutcome::kMissedFar);

  // Thresholds are configurable.
  OutcomeThresholds strict;
  strict.suture_ready_arc_m = 0.001;
  strict.missed_near_m = 0.002;
  CHECK(assess_grasp(held_at(0.0173 + 0.0015, Vector3::UnitZ()), plan, strict).outcome ==
        GraspOutcome::kGrasped);
  CHECK(assess_grasp(missed_by(0.003), plan, strict).outcome == GraspOutcome::kMissedFar);

  CHECK(grasp_outcome_slug(GraspOutcome::kSutureReady) == "suture_ready");
  CHECK(grasp_outcome_slug(GraspOutcome::kGrasped) == "grasped");
  CHECK(grasp_outcome_slug(GraspOutcome::kMissedNear) == "missed_near");
  CHECK(grasp_outcome_slug(GraspOutcome::kMissedFar) == "missed_far");
}

TEST_CASE("Outcome of simulated closures against their plan", "[firmware_sim][outcome]") {
  const Needle needle;
  const JawConfig jaw;
  std::mt19937_64 rng(GENERATE(range(1, 6)));
  const Pose X_WN = testing::random_pose(rng, 0.05);
  const double s_plan = 2.0 / 3.0 * needle.arc_length();
  const Pose X_WT_plan = X_WN * testing::square_grasp_X_TN(needle, s_plan, 0.003).inverse();
  const PlannedGrasp plan = PlannedGrasp::from_poses(s_plan, X_WT_plan, X_WN);
  CHECK(plan.n_T_needle.isApprox(Vector3::UnitZ(), 1e-12));

  const auto closure_at = [&](const Pose& X_WT) {
    return evaluate_jaw_closure(needle, jaw, X_WT.inverse() * X_WN, 0.6);
  };

  SECTION("executed as planned") {
    const GraspAssessment a = assess_grasp(closure_at(X_WT_plan), plan);
    CHECK(a.outcome == GraspOutcome::kSutureReady);
    CHECK(a.arc_error_m == Approx(0.0).margin(1e-9));
    CHECK(a.plane_error_rad == Approx(0.0).margin(1e-9));
  }
  SECTION("1 mm along the wire and turned 10 deg: still suture-ready") {
    Pose X_WT = X_WT_plan;
    X_WT.translate(Vector3(0.001, 0.0, 0.0));  // along x_T, the wire direction
    X_WT.rotate(Eigen::AngleAxisd(10 * kDeg, Vector3::UnitX()));
    const GraspAssessment a = assess_grasp(closure_at(X_WT), plan);
    CHECK(a.outcome == GraspOutcome::kSutureReady);
    // The held stretch spans x in [-0.25, 2.25] mm of the planned jaw frame; its middle in arc
    // length is slightly beyond 1 mm because the arc bends away from x. Seating flattens the
    // wire there (its tangent, 0.12 rad off x_T in the tilted needle plane, is turned into the
    // closing plane), which moves the arc position by about 10 um and the plane by 0.15 deg.
    const double r = needle.radius();
    const double expected = 0.5 * r * (std::asin(0.00225 / r) + std::asin(-0.00025 / r));
    CHECK(a.arc_error_m == Approx(expected).margin(2e-5));
    CHECK(a.plane_error_rad == Approx(10 * kDeg).margin(0.5 * kDeg));
    JawConfig ideal = jaw;
    ideal.contact_model = false;
    const GraspAssessment b =
        assess_grasp(evaluate_jaw_closure(needle, ideal, X_WT.inverse() * X_WN, 0.6), plan);
    CHECK(b.arc_error_m == Approx(expected).margin(1e-8));
    CHECK(b.plane_error_rad == Approx(10 * kDeg).margin(1e-9));
  }
  SECTION("3 mm along the wire: grasped, not suture-ready") {
    Pose X_WT = X_WT_plan;
    X_WT.translate(Vector3(0.003, 0.0, 0.0));
    const GraspAssessment a = assess_grasp(closure_at(X_WT), plan);
    CHECK(a.outcome == GraspOutcome::kGrasped);
    CHECK(std::abs(a.arc_error_m) > 0.002);
  }
  SECTION("1 mm short along the jaw axis: missed near") {
    Pose X_WT = X_WT_plan;
    X_WT.translate(Vector3(0.0, 0.0, -(0.003 + 0.001 + needle.wire_radius())));
    const GraspAssessment a = assess_grasp(closure_at(X_WT), plan);
    CHECK(a.outcome == GraspOutcome::kMissedNear);
    CHECK(a.miss_distance_m == Approx(0.001).margin(1e-6));
  }
  SECTION("25 mm off: missed far") {
    Pose X_WT = X_WT_plan;
    X_WT.translate(Vector3(0.0, 0.0, -0.025));
    const GraspAssessment a = assess_grasp(closure_at(X_WT), plan);
    CHECK(a.outcome == GraspOutcome::kMissedFar);
    CHECK(a.miss_distance_m > 0.02);
  }
}
