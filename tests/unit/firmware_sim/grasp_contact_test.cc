// The contact model of the jaws on the round wire: closure with friction (the wedge law),
// seating about the assistant's compliant grasp, and the fingers pushing the needle during the
// approach.
#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "firmware_sim/world/grasp_model.h"
#include "firmware_sim/world/scene_config.h"
#include "scene_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_world;
using testing::kDeg;
using testing::square_grasp_X_TN;

namespace {

// An anchor at the point `lever_T` away from the wire point at arc length s, for the needle at
// X_TN: the spring's stiff direction is along the lever, its soft ones across it. It pivots
// easily (a tenth of the shipped rotational stiffness), so the wire point is about ten times
// stiffer along the lever than across it.
NeedleAnchor anchor_at(const Needle& needle, const Pose& X_TN, double s, const Vector3& lever_T) {
  NeedleAnchor a;
  a.rotational_stiffness_nm_per_rad = 0.003;
  a.p_N = X_TN.inverse() * (X_TN * needle.point(s) + lever_T);
  return a;
}

// The shipped assistant's grasp (arc fraction 0.25) on the default needle.
NeedleAnchor assistant_anchor(const Needle& needle) {
  return needle_anchor(AssistantGrasperConfig{}, needle);
}

}  // namespace

TEST_CASE("A wire square in the closing plane seats where it is",
          "[firmware_sim][grasp][contact]") {
  const Needle needle;
  const JawConfig jaw;
  const double depth = GENERATE(0.002, 0.005, 0.008);
  const double s0 = GENERATE(0.4, 0.62, 0.8) * needle.arc_length();
  const Pose X_TN = square_grasp_X_TN(needle, s0, depth);
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, assistant_anchor(needle));
  REQUIRE(r.grasped);
  CHECK(r.X_TN_seated.isApprox(X_TN, 1e-12));
  CHECK(r.seat_displacement_m < 1e-12);
  CHECK(r.seat_rotation_rad < 1e-9);
  CHECK(r.arc_length_m == Approx(s0).margin(1e-9));
  CHECK(r.p_T_grasp.isApprox(Vector3(0.0, 0.0, -depth), 1e-9));
  CHECK_FALSE(r.squeezed_out);
  CHECK(r.anchor_force_n < 1e-9);
  // The fingers stop on the wire: at least the wire's own angle asin(r / rho) at the hinge.
  CHECK(r.clamped_jaw_angle_rad >=
        2.0 * std::asin(needle.wire_radius() / (jaw.length_m - depth)) - 1e-12);
}

TEST_CASE("Near the hinge the wedge squeezes the wire out to where tan(half-angle) = mu",
          "[firmware_sim][grasp][contact][property]") {
  const Needle needle;
  JawConfig jaw;
  jaw.friction_coefficient = GENERATE(0.15, 0.225, 0.3);
  const double mu = jaw.friction_coefficient;
  const double rho_trap = needle.wire_radius() * std::sqrt(1.0 + mu * mu) / mu;
  const double s0 = 0.6 * needle.arc_length();
  // On the bisector, 0.6 mm from the hinge: the faces meet the wire at a half-angle whose
  // tangent exceeds mu, so it slides out to rho_trap along the closing plane.
  const Pose X_TN = square_grasp_X_TN(needle, s0, jaw.length_m - 0.0006);
  // Free needle: the seat is a pure translation along the closing plane.
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, 0.9);
  REQUIRE(r.grasped);
  CHECK(r.p_T_grasp.z() + jaw.length_m == Approx(rho_trap).margin(1e-9));
  CHECK(r.seat_displacement_m == Approx(rho_trap - 0.0006).margin(1e-9));
  // Held by the assistant the seat also turns the needle a little; the gripped point is the
  // same to within the arc's bow.
  const GraspReport held = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, assistant_anchor(needle));
  REQUIRE(held.grasped);
  CHECK(held.p_T_grasp.z() + jaw.length_m == Approx(rho_trap).margin(2e-5));
}

TEST_CASE("A wire near the tip with a wide opening is squeezed out",
          "[firmware_sim][grasp][contact]") {
  const Needle needle;
  const JawConfig jaw;
  const double s0 = 0.6 * needle.arc_length();
  // 0.4 mm behind the tip (rho = 9.6 mm), 3 mm off the closing plane; the assistant holds the
  // needle 10 mm further along y_T, so the spring resists the push across the plane (stiff along
  // the lever) and barely along the fingers.
  Pose X_TN = square_grasp_X_TN(needle, s0, 0.0004);
  X_TN.pretranslate(Vector3(0.0, 0.003, 0.0));
  const NeedleAnchor anchor = anchor_at(needle, X_TN, s0, Vector3(0.0, 0.010, 0.0));

  SECTION("open 0.9 rad: the finger meets it at tan(0.3) > mu and slides it off its end") {
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, anchor);
    CAPTURE(r.p_T_grasp.transpose(), r.seat_displacement_m, r.anchor_force_n,
            r.clamped_jaw_angle_rad);
    CHECK_FALSE(r.grasped);
    CHECK(r.squeezed_out);
    CHECK(r.miss_distance_m == 0.0);
  }
  SECTION("the ideal capture holds it") {
    JawConfig ideal = jaw;
    ideal.contact_model = false;
    CHECK(evaluate_jaw_closure(needle, ideal, X_TN, 0.9, anchor).grasped);
  }
  SECTION("1.2 mm off with a 0.3 rad opening: the finger meets it below atan(mu), it sticks") {
    Pose X_TN_near = square_grasp_X_TN(needle, s0, 0.001);
    X_TN_near.pretranslate(Vector3(0.0, 0.0012, 0.0));
    const NeedleAnchor a = anchor_at(needle, X_TN_near, s0, Vector3(0.0, 0.010, 0.0));
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN_near, 0.3, a);
    REQUIRE(r.grasped);
    CHECK(std::abs(r.p_T_grasp.y()) < 1e-6);
    // Carried about the hinge: seated at its hinge distance.
    CHECK(r.p_T_grasp.z() + jaw.length_m == Approx(std::hypot(0.009, 0.0012)).margin(2e-5));
  }
  SECTION("the same offset nearer the hinge slides towards the tip but stays between the fingers") {
    Pose X_TN_mid = square_grasp_X_TN(needle, s0, 0.006);
    X_TN_mid.pretranslate(Vector3(0.0, 0.0015, 0.0));
    const NeedleAnchor a = anchor_at(needle, X_TN_mid, s0, Vector3(0.0, 0.010, 0.0));
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN_mid, 0.9, a);
    CAPTURE(r.p_T_grasp.transpose(), r.seat_displacement_m, r.anchor_force_n,
            r.clamped_jaw_angle_rad);
    REQUIRE(r.grasped);
    CHECK(r.p_T_grasp.z() > -0.006 + 0.0005);  // slid more than 0.5 mm outwards
    CHECK(std::abs(r.p_T_grasp.y()) < 1e-6);
  }
}

TEST_CASE("Without friction every wire is squeezed out",
          "[firmware_sim][grasp][contact][property]") {
  const Needle needle;
  JawConfig jaw;
  jaw.friction_coefficient = 1e-4;
  JawConfig ideal = jaw;
  ideal.contact_model = false;
  std::mt19937_64 rng(GENERATE(range(1, 41)));
  Pose X_TN = testing::random_pose(rng, 0.012);
  X_TN.translation().z() -= 0.005;
  const bool captured = evaluate_jaw_closure(needle, ideal, X_TN, 0.9).grasped;
  for (const std::optional<NeedleAnchor>& anchor :
       {std::optional<NeedleAnchor>{}, std::optional<NeedleAnchor>{assistant_anchor(needle)}}) {
    const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, anchor);
    CAPTURE(r.p_T_grasp.transpose(), r.seat_displacement_m, r.anchor_force_n,
            r.clamped_jaw_angle_rad);
    CHECK_FALSE(r.grasped);
    // Whatever was between the fingers left past their ends (one pushed outside their faces
    // is a plain miss).
    if (r.squeezed_out) CHECK(captured);
  }
  // A wire right at the hinge, square on the bisector, goes the same way.
  const GraspReport hinge = evaluate_jaw_closure(
      needle, jaw, square_grasp_X_TN(needle, 0.013, jaw.length_m - 0.0004), 0.9);
  CHECK(hinge.squeezed_out);
}

TEST_CASE("The seated needle never intersects a finger and lies in the closing plane",
          "[firmware_sim][grasp][contact][property]") {
  const Needle needle;
  const JawConfig jaw;
  const NeedleAnchor anchor = assistant_anchor(needle);
  std::mt19937_64 rng(GENERATE(range(1, 201)));
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  // Near-planned grasps: square crossings perturbed by up to 2 mm and 25 deg.
  const double s0 = (0.5 + 0.3 * u(rng)) * needle.arc_length();
  Pose X_TN = square_grasp_X_TN(needle, s0, 0.005 + 0.004 * u(rng), 0.4 * u(rng));
  X_TN.prerotate(
      Eigen::AngleAxisd(0.44 * std::abs(u(rng)), Vector3(u(rng), u(rng), u(rng)).normalized()));
  X_TN.pretranslate(0.002 * Vector3(u(rng), u(rng), u(rng)));
  const double opening = 0.3 + 0.6 * std::abs(u(rng));
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, opening, anchor);
  if (r.grasped) {
    CAPTURE(r.p_T_grasp.transpose(), r.seat_displacement_m, r.clamped_jaw_angle_rad, opening,
            r.held_length_m);
    CHECK(finger_penetration(needle, jaw, r.clamped_jaw_angle_rad, r.X_TN_seated) < 1e-9);
    CHECK(r.clamped_jaw_angle_rad <= opening + 1e-12);
    // The held wire is in the closing plane (up to the bow of the arc across the jaw width).
    CHECK(std::abs(r.p_T_grasp.y()) < needle.wire_radius());
    CHECK(std::abs(r.p_T_grasp.x()) <= 0.5 * jaw.width_m + 1e-12);
    CHECK(r.p_T_grasp.z() <= 1e-12);
    CHECK(r.p_T_grasp.z() >= -jaw.length_m - 1e-12);
    CHECK((r.X_TN_seated * needle.point(r.arc_length_m) - r.p_T_grasp).norm() < 1e-12);
    CHECK(r.miss_distance_m == 0.0);
  } else {
    CHECK(r.X_TN_seated.isApprox(X_TN, 1e-15));
  }
}

TEST_CASE("Seating turns the needle about the assistant's grasp point",
          "[firmware_sim][grasp][contact][property]") {
  const Needle needle;
  const JawConfig jaw;
  NeedleAnchor anchor = assistant_anchor(needle);
  anchor.translational_stiffness_n_per_m = 1e8;  // a grasp point that (nearly) cannot move
  anchor.slip_force_n = 1e9;
  const double turn = GENERATE(4.0, 8.0, 12.0) * kDeg;
  const double s0 = 0.62 * needle.arc_length();
  // The needle plane tilted 30 deg about the wire (so the lever to the grasp point leaves the
  // plane z_T = const and rotations alone can seat it), the wire turned out of the closing plane
  // about z_T and 0.8 mm off it.
  Pose X_TN = square_grasp_X_TN(needle, s0, 0.004, 30.0 * kDeg);
  X_TN.prerotate(Eigen::AngleAxisd(turn, Vector3::UnitZ()));
  X_TN.pretranslate(Vector3(0.0, 0.0008, 0.0));
  const GraspReport r = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, anchor);
  CAPTURE(r.squeezed_out, r.beyond_compliance, turn);
  REQUIRE(r.grasped);
  const Vector3 p_anchor_before = X_TN * anchor.p_N;
  const Vector3 p_anchor_after = r.X_TN_seated * anchor.p_N;
  CHECK((p_anchor_after - p_anchor_before).norm() < 1e-6);
  CHECK(r.seat_displacement_m > 0.0008);
  CHECK(r.seat_rotation_rad > 0.02);
  // Every needle point moved as a rotation about the grasp point: distances to it are kept.
  for (const double f : {0.0, 0.5, 1.0}) {
    const Vector3 q = needle.point(f * needle.arc_length());
    CHECK((r.X_TN_seated * q - p_anchor_after).norm() ==
          Approx((X_TN * q - p_anchor_before).norm()).margin(1e-6));
  }
  CHECK(std::abs(r.p_T_grasp.y()) < needle.wire_radius());
  CHECK(r.anchor_pivoted == (r.anchor_torque_nm > anchor.slip_torque_nm));
}

TEST_CASE("Seating beyond the assistant's grasp slip force is a miss",
          "[firmware_sim][grasp][contact]") {
  const Needle needle;
  const JawConfig jaw;
  NeedleAnchor anchor = assistant_anchor(needle);
  anchor.rotational_stiffness_nm_per_rad = 1e3;  // only translation can seat it
  const double s0 = 0.62 * needle.arc_length();
  Pose X_TN = square_grasp_X_TN(needle, s0, 0.004);
  X_TN.pretranslate(Vector3(0.0, 0.0015, 0.0));
  anchor.slip_force_n = 1e3;
  const GraspReport held = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, anchor);
  REQUIRE(held.grasped);
  REQUIRE(held.anchor_force_n > 0.1);
  anchor.slip_force_n = 0.5 * held.anchor_force_n;
  const GraspReport slipped = evaluate_jaw_closure(needle, jaw, X_TN, 0.9, anchor);
  CHECK_FALSE(slipped.grasped);
  CHECK(slipped.beyond_compliance);
  CHECK(assess_grasp(slipped, PlannedGrasp{}).outcome == GraspOutcome::kMissedNear);
}

TEST_CASE("A finger sweeping into the wire pushes the needle and reports a collision",
          "[firmware_sim][grasp][contact]") {
  const Needle needle;
  const JawConfig jaw;
  GraspModel model(needle, jaw);
  const double s0 = 0.62 * needle.arc_length();
  // Rest pose: the wire square 5 mm from the hinge, 4 mm off the closing plane, outside the
  // upper finger (open 0.9 rad: its face is 2.4 mm off there, its back 1.5 mm further).
  Pose X_TN_rest = square_grasp_X_TN(needle, s0, 0.005);
  X_TN_rest.pretranslate(Vector3(0.0, 0.0050, 0.0));
  const Pose X_WN = Pose::Identity();
  const NeedleAnchor anchor = needle_anchor(AssistantGrasperConfig{}, needle);
  model.set_anchor(anchor);
  Timestamp t{0};
  int pushed_ticks = 0;
  // The open jaws move along +y_T, 20 um per tick, 3 mm in all: the finger's back meets the wire.
  for (int k = 0; k <= 150; ++k) {
    Pose X_WT = X_WN * X_TN_rest.inverse();
    X_WT.translate(Vector3(0.0, 2e-5 * k, 0.0));
    t += std::chrono::milliseconds(1);
    CHECK_FALSE(model.update(t, X_WT, 0.9, X_WN));
    const Pose X_TN_now = X_WT.inverse() * model.X_WN();
    CHECK(finger_penetration(needle, jaw, 0.9, X_TN_now) < 1e-8);
    if (!model.X_WN().isApprox(X_WN, 1e-12)) ++pushed_ticks;
  }
  CHECK(pushed_ticks > 0);
  CHECK(model.push_ticks() == pushed_ticks);
  CHECK(model.collisions() == 1);  // one episode beyond the compliance
  // The jaws withdraw: the spring returns the needle to the assistant's pose.
  Pose X_WT_away = X_WN * X_TN_rest.inverse();
  X_WT_away.translate(Vector3(0.0, -0.005, 0.0));
  CHECK_FALSE(model.update(t + std::chrono::milliseconds(1), X_WT_away, 0.9, X_WN));
  CHECK(model.X_WN().isApprox(X_WN, 1e-12));
  // The next closure reports the approach's pushes and collisions.
  const auto closure = model.update(t + std::chrono::milliseconds(2), X_WT_away, 0.0, X_WN);
  REQUIRE(closure);
  CHECK(closure->report.approach_collisions == 1);
  CHECK(closure->report.approach_push_ticks == pushed_ticks);

  SECTION("the ideal model lets the finger pass through") {
    JawConfig ideal = jaw;
    ideal.contact_model = false;
    GraspModel passive(needle, ideal);
    passive.set_anchor(anchor);
    Pose X_WT = X_WN * X_TN_rest.inverse();
    X_WT.translate(Vector3(0.0, 0.0015, 0.0));
    CHECK_FALSE(passive.update(Timestamp{1}, X_WT, 0.9, X_WN));
    CHECK(passive.X_WN().isApprox(X_WN, 1e-12));
    CHECK(passive.push_ticks() == 0);
  }
}

TEST_CASE("A small push stays within the compliance: no collision",
          "[firmware_sim][grasp][contact]") {
  const Needle needle;
  const JawConfig jaw;
  GraspModel model(needle, jaw);
  model.set_anchor(needle_anchor(AssistantGrasperConfig{}, needle));
  const double s0 = 0.62 * needle.arc_length();
  Pose X_TN_rest = square_grasp_X_TN(needle, s0, 0.005);
  X_TN_rest.pretranslate(Vector3(0.0, 0.0050, 0.0));
  const Pose X_WN = Pose::Identity();
  // Finger back at 5 * tan(0.45) + 1.5 / cos(0.45) mm = 4.08 mm from the plane; the wire's
  // surface at 4.65 mm: moving 0.6 mm pushes it by about 30 um.
  Pose X_WT = X_WN * X_TN_rest.inverse();
  X_WT.translate(Vector3(0.0, 0.0006, 0.0));
  CHECK_FALSE(model.update(Timestamp{1}, X_WT, 0.9, X_WN));
  CHECK(model.push_ticks() == 1);
  CHECK(model.collisions() == 0);
  CHECK(finger_penetration(needle, jaw, 0.9, X_WT.inverse() * model.X_WN()) < 1e-8);
}

TEST_CASE("Invalid contact parameters are rejected, naming the field",
          "[firmware_sim][grasp][contact]") {
  JawConfig jaw;
  jaw.friction_coefficient = -0.1;
  CHECK_THROWS_WITH(validate(jaw), Catch::Contains("friction_coefficient"));
  jaw = {};
  jaw.finger_thickness_m = 0.0;
  CHECK_THROWS_WITH(validate(jaw), Catch::Contains("finger_thickness_m"));
  NeedleAnchor a;
  a.translational_stiffness_n_per_m = 0.0;
  CHECK_THROWS_WITH(validate(a), Catch::Contains("translational_stiffness_n_per_m"));
  a = {};
  a.rotational_stiffness_nm_per_rad = std::nan("");
  CHECK_THROWS_WITH(validate(a), Catch::Contains("rotational_stiffness_nm_per_rad"));
  a = {};
  a.slip_torque_nm = -1.0;
  CHECK_THROWS_WITH(validate(a), Catch::Contains("slip_torque_nm"));
  SceneConfig scene;
  scene.grasper.grip_force_n = 0.0;
  CHECK_THROWS_WITH(validate(scene), Catch::Contains("grip_force_n"));
  scene = {};
  scene.grasper.rotational_stiffness_nm_per_rad = -1.0;
  CHECK_THROWS_WITH(validate(scene), Catch::Contains("rotational_stiffness_nm_per_rad"));
}

TEST_CASE("make_ideal switches the scene to the ideal capture", "[firmware_sim][grasp][contact]") {
  const SceneConfig shipped;
  CHECK(shipped.instrument.jaw.contact_model);
  const SceneConfig ideal = make_ideal(shipped);
  CHECK_FALSE(ideal.instrument.jaw.contact_model);
  CHECK(ideal.instrument.jaw.friction_coefficient == shipped.instrument.jaw.friction_coefficient);
}
