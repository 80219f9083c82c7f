#include "firmware_sim/arm/cable_error_model.h"

#include <catch2/catch.hpp>
#include <cmath>
#include <random>

#include "arm_test_support.h"
#include "firmware_sim/arm/psm_arm.h"

using namespace needlepick;
using namespace needlepick::sim_arm;
using namespace needlepick::sim_arm::test;

namespace {

void power_and_home(SimulatedPsm& arm) {
  REQUIRE(arm.state_command(StateCommand::kEnable));
  run(arm, 0.5);
  REQUIRE(arm.state_command(StateCommand::kHome));
  run_until(
      arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5.0);
  REQUIRE(arm.is_homed());
}

void move_and_settle(SimulatedPsm& arm, const JointPositions& goal) {
  REQUIRE(arm.move_jp(goal));
  run_until(
      arm, [](const SimulatedPsm& a) { return !a.is_busy(); }, 10.0);
  run(arm, 0.3);
  REQUIRE(arm.phase() == ArmPhase::kEnabled);
}

/// Only the backlash on: the other models off.
ArmConfig backlash_only() {
  ArmConfig cfg = shipped().arm;
  make_ideal(cfg);
  cfg.error.backlash.enabled = true;
  return cfg;
}

const JointPositions kPose{0.2, -0.1, 0.15, 0.3, 0.2, -0.1};

}  // namespace

TEST_CASE("The play operator's loop width is its configured width",
          "[firmware_sim][arm][cable_error][property]") {
  const double width = GENERATE(0.0, 1e-4, 7.5e-3, 0.0175, 0.1);
  const std::uint64_t seed = GENERATE(1u, 2u, 3u);
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> centre(-1.0, 1.0);
  std::uniform_real_distribution<double> excursion(width, width + 0.5);
  PlayOperator play(width);
  CHECK(play.width() == Approx(width));
  for (int k = 0; k < 20; ++k) {
    const double x = centre(rng);
    // Approach x from below (after going well below it) and from above.
    play.update(x - excursion(rng));
    const double from_below = play.update(x);
    play.update(x + excursion(rng));
    const double from_above = play.update(x);
    CHECK(from_above - from_below == Approx(width).margin(1e-12));
    // The output never strays more than half the width from the input.
    CHECK(std::abs(from_above - x) <= 0.5 * width + 1e-12);
    CHECK(std::abs(from_below - x) <= 0.5 * width + 1e-12);
  }
}

TEST_CASE("The play operator is rate independent and holds inside the slack",
          "[firmware_sim][arm][cable_error]") {
  PlayOperator coarse(0.01);
  PlayOperator fine(0.01);
  coarse.reset(0.0);
  fine.reset(0.0);
  coarse.update(0.3);
  for (int k = 1; k <= 300; ++k) fine.update(0.001 * k);
  CHECK(coarse.output() == Approx(fine.output()).margin(1e-12));
  CHECK(coarse.output() == Approx(0.295));
  // Reversing by less than the width leaves the output where it was.
  CHECK(coarse.update(0.291) == Approx(0.295));
  CHECK(coarse.update(0.280) == Approx(0.285));
}

TEST_CASE("Cable stretch is proportional to the PID effort and sags with gravity",
          "[firmware_sim][arm][cable_error]") {
  ArmErrorConfig cfg;
  cfg.cable_stretch.gravity_load = {0.0, 0.0, 0.0};
  const CableErrorModel model(cfg);
  const PsmModel& psm = nominal_model();
  AxisVector effort = AxisVector::Zero();
  effort[0] = 0.2;
  effort[1] = -0.1;
  effort[2] = 3.0;
  const Vector3 s1 = model.stretch(kPose, effort, psm);
  const Vector3 s2 = model.stretch(kPose, 2.0 * effort, psm);
  for (int i = 0; i < 3; ++i) {
    INFO("joint " << i);
    CHECK(s1[i] == Approx(-cfg.cable_stretch.compliance[static_cast<std::size_t>(i)] * effort[i]));
    CHECK(s2[i] == Approx(2.0 * s1[i]));
  }

  SECTION("gravity: the link moves the wrist down, by at most compliance x load") {
    ArmErrorConfig g;
    const CableErrorModel gravity(g);
    const Vector3 s = gravity.stretch(kPose, AxisVector::Zero(), psm);
    const Jacobian J = psm.jacobian_geometric(kPose);
    const Vector3 down(0.0, 0.0, -1.0);
    for (int i = 0; i < 3; ++i) {
      INFO("joint " << i);
      const auto u = static_cast<std::size_t>(i);
      const Vector3 v = J.block<3, 1>(0, i);
      // The sag moves the wrist along gravity, never against it.
      CHECK(s[i] * v.dot(down) >= 0.0);
      CHECK(std::abs(s[i]) <= g.cable_stretch.compliance[u] * g.cable_stretch.gravity_load[u]);
    }
    CHECK(std::abs(s[2]) > 0.0);
  }
  SECTION("off: no stretch") {
    ArmErrorConfig off;
    off.cable_stretch.enabled = false;
    CHECK(CableErrorModel(off).stretch(kPose, effort, psm).isZero());
  }
}

TEST_CASE("The arm's systematic error comes from its arm seed, not the trial seed",
          "[firmware_sim][arm][cable_error]") {
  ArmConfig cfg = shipped().arm;
  REQUIRE(cfg.error.joint_offsets.enabled);
  const auto settled_true_tip = [&](const ArmConfig& arm_cfg, std::uint64_t trial_seed) {
    SimulatedPsm arm = make_arm(trial_seed, arm_cfg);
    power_and_home(arm);
    move_and_settle(arm, kPose);
    // A Vector3 copy: translation() of the temporary pose would dangle.
    return std::pair{Vector3(arm.true_tool_tip().translation()), arm.joint_offsets()};
  };
  const auto [tip_a, offsets_a] = settled_true_tip(cfg, 11);
  const auto [tip_b, offsets_b] = settled_true_tip(cfg, 12);
  // Same arm, different trials: the same offsets, and the same true tip up to the trials'
  // encoder noise and friction-limited settling (micrometres, against millimetres of error).
  CHECK(offsets_a == offsets_b);
  CHECK((tip_a - tip_b).norm() < 5e-5);

  ArmConfig other = cfg;
  other.error.arm_seed = cfg.error.arm_seed + 1;
  const auto [tip_c, offsets_c] = settled_true_tip(other, 11);
  CHECK(offsets_c != offsets_a);
  CHECK((tip_c - tip_a).norm() > 1e-4);
}

TEST_CASE("The realistic arm's tip is millimetres from nominal FK, the ideal arm's is not",
          "[firmware_sim][arm][cable_error]") {
  const auto tip_error_m = [](const ArmConfig& cfg, std::uint64_t arm_seed) {
    ArmConfig c = cfg;
    c.error.arm_seed = static_cast<int>(arm_seed);
    SimulatedPsm arm = make_arm(3, c);
    power_and_home(arm);
    move_and_settle(arm, kPose);
    CHECK(arm.true_tool_tip().isApprox(nominal_model().forward_tool_tip(arm.true_joints())));
    return (arm.true_tool_tip().translation() - arm.measured_cp().translation() -
            (arm.true_tool_tip().translation() - arm.true_measured_cp().translation()))
        .norm();
  };
  SECTION("ideal") {
    ArmConfig ideal = shipped().arm;
    make_ideal(ideal);
    CHECK(tip_error_m(ideal, 1) < 2e-5);
    SimulatedPsm arm = make_arm(3, ideal);
    CHECK(arm.joint_offsets().isZero());
    CHECK(arm.insertion_scale_error() == 0.0);
  }
  SECTION("realistic, over arm seeds") {
    double sum_sq = 0.0;
    const int seeds = 8;
    for (int s = 1; s <= seeds; ++s) {
      const double e = tip_error_m(shipped().arm, static_cast<std::uint64_t>(s));
      sum_sq += e * e;
    }
    const double rms = std::sqrt(sum_sq / seeds);
    INFO("RMS true-vs-nominal frame K error " << rms * 1e3 << " mm");
    CHECK(rms > 3e-4);
    CHECK(rms < 1e-2);
  }
}

TEST_CASE("Backlash in the arm: the same goal from opposite sides differs by the play",
          "[firmware_sim][arm][cable_error]") {
  const ArmConfig cfg = backlash_only();
  SimulatedPsm arm = make_arm(5, cfg);
  power_and_home(arm);
  JointPositions below = kPose;
  JointPositions above = kPose;
  const Vector6 step{0.05, 0.05, 0.01, 0.2, 0.2, 0.2};
  for (int i = 0; i < kPsmJointCount; ++i) {
    below[i] -= step[i];
    above[i] += step[i];
  }
  move_and_settle(arm, below);
  move_and_settle(arm, kPose);
  const Vector6 from_below = arm.true_joints().vector() - arm.measured_js().position.vector();
  move_and_settle(arm, above);
  move_and_settle(arm, kPose);
  const Vector6 from_above = arm.true_joints().vector() - arm.measured_js().position.vector();
  for (int i = 0; i < kPsmJointCount; ++i) {
    INFO("joint " << kAxisNames[static_cast<std::size_t>(i)]);
    const double width = cfg.error.backlash.width[static_cast<std::size_t>(i)];
    // The motor's small overshoot at the end of each approach (ζ just below 1, then Coulomb
    // friction) takes up a little of the slack, so the loop in the arm is at most the play and
    // nearly all of it.
    const double loop = from_above[i] - from_below[i];
    CHECK(loop <= width + (i == 2 ? 1e-5 : 1e-4));
    CHECK(loop >= 0.85 * width);
  }
}

TEST_CASE("Jaw coupling shifts the wrist in proportion to the jaw",
          "[firmware_sim][arm][cable_error]") {
  ArmConfig cfg = shipped().arm;
  make_ideal(cfg);
  cfg.error.jaw_coupling.enabled = true;
  SimulatedPsm arm = make_arm(7, cfg);
  const CableErrorModel& m = arm.error_model();
  REQUIRE(m.wrist_pitch_per_jaw() != 0.0);
  power_and_home(arm);
  move_and_settle(arm, kPose);
  const double jaw_a = arm.true_jaw_rad();
  const Vector6 a = arm.true_joints().vector();
  // In two steps: one 0.8 rad step would exceed the jaw's 0.6 rad tracking tolerance.
  REQUIRE(arm.jaw_servo_jp(0.4));
  run(arm, 0.3);
  REQUIRE(arm.jaw_servo_jp(0.8));
  run(arm, 0.5);
  REQUIRE(arm.phase() == ArmPhase::kEnabled);
  const double jaw_b = arm.true_jaw_rad();
  REQUIRE(jaw_b - jaw_a > 0.5);
  const Vector6 b = arm.true_joints().vector();
  CHECK(b[4] - a[4] == Approx(m.wrist_pitch_per_jaw() * (jaw_b - jaw_a)).margin(1e-4));
  CHECK(b[5] - a[5] == Approx(m.wrist_yaw_per_jaw() * (jaw_b - jaw_a)).margin(1e-4));
}

TEST_CASE("scale_arm_error keeps the arm and scales its error",
          "[firmware_sim][arm][cable_error]") {
  ArmErrorConfig base;
  ArmErrorConfig tripled = base;
  scale_arm_error(tripled, 3.0);
  const CableErrorModel a(base);
  const CableErrorModel b(tripled);
  CHECK(b.joint_offsets().isApprox(3.0 * a.joint_offsets()));
  CHECK(b.insertion_scale_error() == Approx(3.0 * a.insertion_scale_error()));
  CHECK(b.wrist_yaw_per_jaw() == Approx(3.0 * a.wrist_yaw_per_jaw()));
  CHECK(b.play(0).width() == Approx(3.0 * a.play(0).width()));
}
