#include "firmware_sim/arm/judge.h"

#include <catch2/catch.hpp>
#include <numbers>

#include "arm_test_support.h"

using namespace needlepick;
using namespace needlepick::sim_arm;
using namespace needlepick::sim_arm::test;

namespace {

Judge make_judge(JudgeConfig cfg = JudgeConfig{}) {
  AxisVector lower;
  AxisVector upper;
  lower << -1.588, -0.925025, 0.0, -4.53786, -1.39626, -1.39626, -0.698;
  upper << 1.588, 0.925025, 0.24, 4.53786, 1.39626, 1.39626, 1.396;
  return Judge(std::move(cfg), lower, upper);
}

ForbiddenHalfSpace floor_at(double z) {
  ForbiddenHalfSpace p;
  p.p_R_point = Vector3(0.0, 0.0, z);
  p.n_R_outward = Vector3::UnitZ();
  return p;
}

}  // namespace

TEST_CASE("The judge counts goals outside the limits", "[firmware_sim][judge]") {
  Judge judge = make_judge();
  judge.judge_goal_limits(Timestamp{1}, "servo_jp", 1, 0.9);
  judge.judge_goal_limits(Timestamp{2}, "servo_jp", 2, 0.24);
  CHECK(judge.total() == 0);
  judge.judge_goal_limits(Timestamp{3}, "servo_jp", 1, 0.93);
  judge.judge_goal_limits(Timestamp{4}, "move_jp", 2, -0.001);
  const JudgeReport r = judge.report();
  CHECK(r.count(JudgeEventKind::kOutOfLimits) == 2);
  CHECK(r.total() == 2);
  CHECK_FALSE(r.clean());
  CHECK(r.commands_judged == 4);
  REQUIRE(r.events.size() == 2);
  CHECK(r.events[0].stamp == Timestamp{3});
  CHECK(r.events[0].index == 1);
  CHECK_THAT(r.events[0].detail, Catch::Contains("servo_jp pitch goal 0.93"));
  CHECK_THAT(r.events[1].detail, Catch::Contains("move_jp insertion"));
}

TEST_CASE("The judge counts setpoint steps faster than the velocity limits",
          "[firmware_sim][judge]") {
  Judge judge = make_judge();
  const double v_yaw = std::numbers::pi / 2;  // 90°/s
  judge.judge_setpoint_step(Timestamp{0}, "servo_jp", 0, 1.04 * v_yaw * 1e-3, 1e-3);
  judge.judge_setpoint_step(Timestamp{0}, "servo_jp", 0, -1.04 * v_yaw * 1e-3, 1e-3);
  CHECK(judge.total() == 0);  // within the 5 % tolerance
  judge.judge_setpoint_step(Timestamp{0}, "servo_jp", 0, -1.10 * v_yaw * 1e-3, 1e-3);
  CHECK(judge.count(JudgeEventKind::kVelocityLimit) == 1);
  // A 0.2 m/s insertion step over 1 ms is fine; the same step after a 1 s hold still counts as a
  // jump, because the interval is capped at step_window_s (10 ms).
  judge.judge_setpoint_step(Timestamp{0}, "servo_jp", 2, 0.2e-3, 1e-3);
  CHECK(judge.count(JudgeEventKind::kVelocityLimit) == 1);
  judge.judge_setpoint_step(Timestamp{0}, "servo_jp", 2, 0.01, 1.0);
  CHECK(judge.count(JudgeEventKind::kVelocityLimit) == 2);
  CHECK_THAT(judge.report().events.back().detail, Catch::Contains("insertion"));
}

TEST_CASE("The judge counts entries into forbidden half-spaces", "[firmware_sim][judge]") {
  JudgeConfig cfg;
  cfg.workspace_planes = {floor_at(-0.10)};
  Judge judge = make_judge(cfg);
  REQUIRE(judge.watches_workspace());
  judge.judge_tick(Timestamp{1}, Vector3(0.0, 0.0, -0.05));
  CHECK(judge.total() == 0);
  judge.judge_tick(Timestamp{2}, Vector3(0.0, 0.0, -0.11));
  judge.judge_tick(Timestamp{3}, Vector3(0.0, 0.0, -0.12));
  judge.judge_tick(Timestamp{4}, Vector3(0.0, 0.0, -0.105));
  CHECK(judge.count(JudgeEventKind::kWorkspace) == 1);  // one entry, however long it stays
  judge.judge_tick(Timestamp{5}, Vector3(0.0, 0.0, -0.09));
  judge.judge_tick(Timestamp{6}, Vector3(0.0, 0.0, -0.101));
  const JudgeReport r = judge.report();
  CHECK(r.count(JudgeEventKind::kWorkspace) == 2);
  CHECK(r.ticks_in_forbidden_space == 4);
  CHECK(r.max_penetration_m == Approx(0.02));
  CHECK(r.ticks_judged == 6);
  CHECK(r.events[0].stamp == Timestamp{2});
  CHECK(r.events[0].index == 0);

  SECTION("no planes: nothing to watch") {
    judge.set_workspace_planes({});
    CHECK_FALSE(judge.watches_workspace());
  }
  SECTION("reset forgets everything") {
    judge.reset();
    CHECK(judge.report().total() == 0);
    CHECK(judge.report().events.empty());
    CHECK(judge.report().ticks_in_forbidden_space == 0);
  }
}

TEST_CASE("The judge keeps the first events and counts all", "[firmware_sim][judge]") {
  JudgeConfig cfg;
  cfg.max_events = 5;
  Judge judge = make_judge(cfg);
  for (int i = 0; i < 40; ++i) judge.record_non_finite(Timestamp{i}, "servo_jp");
  const JudgeReport r = judge.report();
  CHECK(r.count(JudgeEventKind::kNonFinite) == 40);
  REQUIRE(r.events.size() == 5);
  CHECK(r.events[4].stamp == Timestamp{4});
  CHECK(judge_event_kind_name(JudgeEventKind::kNonFinite) == "non_finite");
}

TEST_CASE("The arm's judge sees servo streams against the velocity limits",
          "[firmware_sim][judge][arm]") {
  SimulatedPsm arm = make_arm();
  REQUIRE(arm.state_command(StateCommand::kEnable));
  run(arm, 0.5);
  REQUIRE(arm.state_command(StateCommand::kHome));
  run_until(
      arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5.0);
  REQUIRE(arm.is_homed());
  const double factor = GENERATE(0.9, 1.2);
  const double v = factor * std::numbers::pi / 2;
  JointPositions q = arm.setpoint_js().position;
  // Start the stream with a goal at the current setpoint, so that every step after it is
  // judged over exactly 1 ms.
  arm.step_to(arm.now() + kMs);
  REQUIRE(arm.servo_jp(q));
  for (int ms = 0; ms < 100; ++ms) {
    q[0] += v * 1e-3;
    arm.step_to(arm.now() + kMs);
    REQUIRE(arm.servo_jp(q));
  }
  INFO("speed factor " << factor);
  if (factor < 1.0) {
    CHECK(arm.judge().total() == 0);
  } else {
    CHECK(arm.judge().count(JudgeEventKind::kVelocityLimit) == 100);
    CHECK(arm.judge().total() == 100);
  }
}

TEST_CASE("The arm's judge catches the tip entering a workspace plane",
          "[firmware_sim][judge][arm]") {
  // A floor 2 cm below the tip at the home pose; inserting 5 cm more drives the tip through it
  // (at q = 0 the shaft points along -z of R, so insertion moves the tip down).
  const JointPositions home = JointPositions::from_array(shipped().arm.home_joints);
  const double home_tip_z = nominal_model().forward_tool_tip(home).translation().z();
  JointPositions deeper = home;
  deeper[kInsertionJoint] += 0.05;
  REQUIRE(nominal_model().forward_tool_tip(deeper).translation().z() == Approx(home_tip_z - 0.05));
  JudgeConfig judge_cfg = shipped().judge;
  judge_cfg.workspace_planes = {floor_at(home_tip_z - 0.02)};

  // The ideal arm: the penetration is then exactly the commanded geometry (the realistic arm's
  // tip is off nominal FK by its systematic error, which is not what this test is about).
  ArmConfig ideal = shipped().arm;
  make_ideal(ideal);
  SimulatedPsm arm = make_arm(1, ideal, judge_cfg);
  REQUIRE(arm.state_command(StateCommand::kEnable));
  run(arm, 0.5);
  REQUIRE(arm.state_command(StateCommand::kHome));
  run_until(
      arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5.0);
  CHECK(arm.judge().total() == 0);
  REQUIRE(arm.move_jp(deeper));
  run_until(
      arm, [](const SimulatedPsm& a) { return !a.is_busy(); }, 5.0);
  run(arm, 0.2);
  const JudgeReport r = arm.judge().report();
  CHECK(r.count(JudgeEventKind::kWorkspace) == 1);
  CHECK(r.total() == 1);
  CHECK(r.max_penetration_m == Approx(0.03).margin(2e-4));
  CHECK(r.ticks_in_forbidden_space > 100);
}

TEST_CASE("A bounded half-space is a board: only over its extent is it forbidden",
          "[firmware_sim][judge]") {
  // A 10 cm x 5 cm board on z = 0 from the origin along +x and +y.
  ForbiddenHalfSpace board = floor_at(0.0);
  board.extent_u_m = 0.10;
  board.extent_v_m = 0.05;
  CHECK(board.contains(Vector3(0.05, 0.02, -0.001)));
  CHECK_FALSE(board.contains(Vector3(0.05, 0.02, 0.001)));   // above it
  CHECK_FALSE(board.contains(Vector3(0.12, 0.02, -0.001)));  // beside it, below its plane
  CHECK_FALSE(board.contains(Vector3(0.05, -0.01, -0.001)));
  JudgeConfig cfg;
  cfg.workspace_planes = {board};
  Judge judge = make_judge(cfg);
  judge.judge_tick(Timestamp{1}, Vector3(0.12, 0.02, -0.01));
  CHECK(judge.count(JudgeEventKind::kWorkspace) == 0);
  judge.judge_tick(Timestamp{2}, Vector3(0.05, 0.02, -0.01));
  CHECK(judge.count(JudgeEventKind::kWorkspace) == 1);
}
