#include "firmware_sim/arm/psm_arm.h"

#include <atomic>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <new>
#include <numbers>

#include "arm_test_support.h"

#include "support/allocation_counter.h"

using namespace needlepick;
using namespace needlepick::sim_arm;
using namespace needlepick::sim_arm::test;

using needlepick::testing::allocation_count;

namespace {

void enable_and_home(SimulatedPsm& arm) {
  REQUIRE(arm.state_command(StateCommand::kEnable));
  run(arm, 0.5);
  REQUIRE(arm.phase() == ArmPhase::kEnabled);
  REQUIRE(arm.state_command(StateCommand::kHome));
  run_until(
      arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5.0);
  REQUIRE(arm.is_homed());
  REQUIRE(arm.phase() == ArmPhase::kEnabled);
}

/// A position goal on one axis (the jaw goes through jaw/servo_jp).
Status servo_axis(SimulatedPsm& arm, int axis, double goal) {
  if (axis == kJawAxis) return arm.jaw_servo_jp(goal);
  JointPositions q = arm.setpoint_js().position;
  q[axis] = goal;
  return arm.servo_jp(q);
}

// The smooth standard trajectory: every axis q_i(t) = home_i + A_i·(1 − cos 2π f_i t), which
// starts at rest and stays within the limits.
constexpr std::array<double, kArmAxisCount> kAmplitude{0.3, 0.2, 0.03, 0.5, 0.4, 0.4, 0.3};
constexpr std::array<double, kArmAxisCount> kFrequency_hz{0.2, 0.25, 0.2, 0.3, 0.3, 0.35, 0.25};

AxisVector smooth_goal(const AxisVector& home, double t) {
  AxisVector q = home;
  for (int i = 0; i < kArmAxisCount; ++i) {
    const auto u = static_cast<std::size_t>(i);
    q[i] += kAmplitude[u] * (1.0 - std::cos(2.0 * std::numbers::pi * kFrequency_hz[u] * t));
  }
  return q;
}

void servo_all(SimulatedPsm& arm, const AxisVector& goal) {
  REQUIRE(arm.servo_jp(joints_of(goal)));
  REQUIRE(arm.jaw_servo_jp(goal[kJawAxis]));
}

}  // namespace

TEST_CASE("PID step responses settle without overshoot and with a small steady-state error",
          "[firmware_sim][arm][pid]") {
  const int axis = GENERATE(range(0, kArmAxisCount));
  const double step = axis == kInsertionJoint ? 0.01 : 0.2;
  INFO("axis " << kAxisNames[static_cast<std::size_t>(axis)]);
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  run(arm, 0.3);
  const AxisVector start = measured_axes(arm);
  const double goal = setpoint_axes(arm)[axis] + step;
  REQUIRE(servo_axis(arm, axis, goal));

  double overshoot = 0.0;
  double settled_at_s = -1.0;
  double sum_error = 0.0;
  int tail_samples = 0;
  double max_cross_talk = 0.0;
  for (int ms = 1; ms <= 1500; ++ms) {
    run(arm, 0.001);
    const AxisVector m = measured_axes(arm);
    const double error = m[axis] - goal;
    overshoot = std::max(overshoot, error);  // step is positive: overshoot is error > 0
    const bool within = std::abs(error) < 0.02 * step;
    if (within && settled_at_s < 0.0) settled_at_s = ms * 1e-3;
    if (!within && error < 0.0) settled_at_s = -1.0;  // left the band again from below
    if (ms > 1300) {
      sum_error += error;
      ++tail_samples;
    }
    for (int j = 0; j < kArmAxisCount; ++j) {
      if (j != axis) max_cross_talk = std::max(max_cross_talk, std::abs(m[j] - start[j]));
    }
  }
  const AxisConfig& a = shipped().arm.axes[static_cast<std::size_t>(axis)];
  const double steady_error = std::abs(sum_error / tail_samples);
  // Coulomb friction leaves at most f_c/Kp; quantisation and noise add a little.
  const double steady_bound =
      a.coulomb_friction / a.p_gain + a.encoder_resolution + 3.0 * a.position_noise;
  INFO("overshoot " << overshoot << ", settled at " << settled_at_s << " s, steady error "
                    << steady_error << " (bound " << steady_bound << ")");
  CHECK(overshoot < 0.03 * step);
  CHECK(settled_at_s > 0.0);
  CHECK(settled_at_s < 0.4);
  CHECK(steady_error < steady_bound);
  CHECK(max_cross_talk < 10.0 * a.encoder_resolution + 1e-4);
  CHECK(arm.phase() == ArmPhase::kEnabled);
}

TEST_CASE("The servo loop tracks a smooth 1 kHz trajectory within a millimetre and a few mrad",
          "[firmware_sim][arm][pid]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  const AxisVector home = setpoint_axes(arm);
  AxisVector max_error = AxisVector::Zero();
  const Timestamp t0 = arm.now();
  for (int ms = 0; ms < 4000; ++ms) {
    const double t = ms * 1e-3;
    arm.step_to(t0 + ms * kMs);
    // measured at t against the trajectory at t: includes the 1 ms the command takes to arrive.
    max_error = max_error.cwiseMax((measured_axes(arm) - smooth_goal(home, t)).cwiseAbs());
    servo_all(arm, smooth_goal(home, t));
  }
  INFO("max tracking error per axis: " << max_error.transpose());
  for (int i = 0; i < kArmAxisCount; ++i) {
    CHECK(max_error[i] < (i == kInsertionJoint ? 5e-4 : 5e-3));
  }
  CHECK(arm.phase() == ArmPhase::kEnabled);
  CHECK(arm.judge().total() == 0);
  CHECK(arm.limit_warning_count() == 0);
}

TEST_CASE("TrapezoidalMove is time-optimal and synchronised", "[firmware_sim][arm][move]") {
  AxisVector v_max = AxisVector::Constant(1.0);
  AxisVector a_max = AxisVector::Constant(2.0);
  AxisVector start = AxisVector::Zero();
  SECTION("triangular profile: 2·sqrt(d/a)") {
    AxisVector goal = AxisVector::Zero();
    goal[0] = 0.25;  // v²/a = 0.5 > d: cruise speed never reached
    const TrapezoidalMove m(start, goal, v_max, a_max, kAllAxesMask, Timestamp{0});
    CHECK(m.duration_s() == Approx(2.0 * std::sqrt(0.25 / 2.0)));
  }
  SECTION("trapezoidal profile: d/v + v/a") {
    AxisVector goal = AxisVector::Zero();
    goal[0] = -3.0;
    const TrapezoidalMove m(start, goal, v_max, a_max, kAllAxesMask, Timestamp{0});
    CHECK(m.duration_s() == Approx(3.0 / 1.0 + 1.0 / 2.0));
    AxisVector p = AxisVector::Zero();
    AxisVector v = AxisVector::Zero();
    m.sample(from_seconds(1.75), p, v);
    CHECK(p[0] == Approx(-1.5));
    CHECK(v[0] == Approx(-1.0));
  }
  SECTION("the slowest axis sets the pace; the others arrive together") {
    AxisVector goal = AxisVector::Zero();
    goal[0] = 3.0;
    goal[1] = 1.0;
    const TrapezoidalMove m(start, goal, v_max, a_max, kAllAxesMask, Timestamp{0});
    CHECK(m.duration_s() == Approx(3.5));
    AxisVector p = AxisVector::Zero();
    AxisVector v = AxisVector::Zero();
    m.sample(from_seconds(1.0), p, v);
    CHECK(p[1] == Approx(p[0] / 3.0));
    CHECK(!m.finished(from_seconds(3.4)));
    CHECK(m.finished(from_seconds(3.5)));
  }
  SECTION("masked axes are left alone") {
    AxisVector goal = AxisVector::Constant(1.0);
    const TrapezoidalMove m(start, goal, v_max, a_max, 0b1u, Timestamp{0});
    AxisVector p = AxisVector::Constant(7.0);
    AxisVector v = AxisVector::Constant(7.0);
    m.sample(from_seconds(0.5), p, v);
    CHECK(p[1] == 7.0);
    CHECK(v[6] == 7.0);
  }
}

TEST_CASE("move_jp obeys the dVRK velocity and acceleration limits and reaches the goal",
          "[firmware_sim][arm][move]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  const JointPositions goal{0.5, -0.3, 0.15, 1.0, 0.5, -0.5};
  REQUIRE(arm.move_jp(goal));
  CHECK(arm.is_busy());
  CHECK(arm.operating_state().is_busy);

  Vector6 v_max;
  Vector6 a_max;
  for (int i = 0; i < kPsmJointCount; ++i) {
    v_max[i] = shipped().arm.axes[static_cast<std::size_t>(i)].move_velocity_limit;
    a_max[i] = shipped().arm.axes[static_cast<std::size_t>(i)].move_acceleration_limit;
  }
  // dVRK: 90°/s and 90°/s² on yaw/pitch, 0.2 m/s and m/s² on insertion, 1080°/s, 720°/s².
  CHECK(v_max[0] == Approx(std::numbers::pi / 2));
  CHECK(a_max[2] == Approx(0.2));
  CHECK(a_max[4] == Approx(4.0 * std::numbers::pi));

  // Sampled at every PID tick: the setpoint changes only there, so coarser sampling would
  // alias one- and two-tick differences into a false acceleration.
  Vector6 previous_v = arm.setpoint_js().velocity.vector();
  Timestamp previous_tick = arm.last_tick_time();
  Vector6 peak_v = Vector6::Zero();
  Vector6 peak_a = Vector6::Zero();
  const Timestamp move_start = arm.now();
  for (int k = 0; k < 10000 && arm.is_busy(); ++k) {
    arm.step_to(arm.last_tick_time() + from_seconds(arm.tick_period_s()) + Duration{1});
    arm.keep_alive();
    REQUIRE(arm.last_tick_time() > previous_tick);
    const double dt = to_seconds(arm.last_tick_time() - previous_tick);
    const Vector6 v = arm.setpoint_js().velocity.vector();
    peak_v = peak_v.cwiseMax(v.cwiseAbs());
    peak_a = peak_a.cwiseMax(((v - previous_v) / dt).cwiseAbs());
    previous_v = v;
    previous_tick = arm.last_tick_time();
  }
  const double busy_for_s = to_seconds(arm.last_tick_time() - move_start);
  INFO("peak v " << peak_v.transpose() << "; peak a " << peak_a.transpose());
  for (int i = 0; i < kPsmJointCount; ++i) {
    CHECK(peak_v[i] <= v_max[i] * (1.0 + 1e-9));
    CHECK(peak_a[i] <= a_max[i] * (1.0 + 1e-6));
  }
  // Insertion 0.1 m at 0.2 m/s, 0.2 m/s² is the slowest axis: a triangle of 2·sqrt(0.1/0.2) s.
  CHECK(busy_for_s == Approx(2.0 * std::sqrt(0.1 / 0.2)).margin(2e-3));
  CHECK(peak_a[kInsertionJoint] == Approx(0.2).epsilon(1e-3));
  CHECK(peak_v[kInsertionJoint] == Approx(std::sqrt(0.1 * 0.2)).epsilon(2e-3));
  CHECK_FALSE(arm.is_busy());
  run(arm, 0.5);
  const Vector6 error = arm.measured_js().position.vector() - goal.vector();
  INFO("final error " << error.transpose());
  CHECK(error.head<2>().cwiseAbs().maxCoeff() < 1e-3);
  CHECK(std::abs(error[kInsertionJoint]) < 1e-4);
  CHECK(error.tail<3>().cwiseAbs().maxCoeff() < 2e-3);
  CHECK(arm.setpoint_js().position == goal);
  CHECK(arm.judge().total() == 0);
}

TEST_CASE("Goals outside the joint limits are clamped with a warning",
          "[firmware_sim][arm][limits]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  REQUIRE(arm.move_jp(JointPositions{0.0, 0.9, 0.05, 0.0, 0.0, 0.0}));
  run_until(
      arm, [](const SimulatedPsm& a) { return !a.is_busy(); }, 5.0);
  CHECK(arm.limit_warning_count() == 0);

  SECTION("servo_jp") {
    REQUIRE(arm.servo_jp(JointPositions{0.0, 0.95, 0.05, 0.0, 0.0, 0.0}));
    CHECK(arm.setpoint_js().position[1] == 0.925025);
    CHECK(arm.limit_warning_count() == 1);
    CHECK_THAT(arm.last_warning(), Catch::Contains("servo_jp") && Catch::Contains("pitch"));
    CHECK(arm.judge().count(JudgeEventKind::kOutOfLimits) == 1);
  }
  SECTION("move_jp") {
    REQUIRE(arm.move_jp(JointPositions{0.0, 0.9, 0.3, 0.0, 0.0, 0.0}));
    CHECK(arm.limit_warning_count() == 1);
    CHECK_THAT(arm.last_warning(), Catch::Contains("insertion"));
    run_until(
        arm, [](const SimulatedPsm& a) { return !a.is_busy(); }, 5.0);
    CHECK(arm.setpoint_js().position[kInsertionJoint] == 0.24);
  }
  SECTION("jaw") {
    REQUIRE(arm.jaw_servo_jp(-0.4));  // approach first: one 0.7 rad step would trip the fault
    run(arm, 0.3);
    REQUIRE(arm.jaw_servo_jp(-0.75));
    CHECK(arm.jaw_setpoint_js().position_rad == -0.698);
    CHECK(arm.limit_warning_count() == 1);
    CHECK_THAT(arm.last_warning(), Catch::Contains("jaw"));
  }
  run(arm, 0.5);
  CHECK(arm.phase() == ArmPhase::kEnabled);
}

TEST_CASE("A tracking-error fault turns the PID off and names the joint",
          "[firmware_sim][arm][fault]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  SECTION("a jammed joint") {
    arm.set_axis_blocked(0, true);
    REQUIRE(arm.move_jp(JointPositions{1.0, 0.0, 0.05, 0.0, 0.0, 0.0}));
    const double t = run_until(
        arm, [](const SimulatedPsm& a) { return a.phase() == ArmPhase::kFault; }, 3.0);
    // The move needs sqrt(0.5·2/(π/2)) ≈ 0.8 s to get 0.5 rad ahead of the jammed joint.
    CHECK(t == Approx(std::sqrt(2.0 * 0.5 / (std::numbers::pi / 2))).margin(0.01));
    CHECK_THAT(arm.fault_reason(), Catch::StartsWith("tracking error on yaw"));
    CHECK(arm.judge().count(JudgeEventKind::kTrackingFault) == 1);
    CHECK(arm.judge().report().events.back().index == 0);
  }
  SECTION("a jump in servo_jp") {
    JointPositions q = arm.setpoint_js().position;
    q[kInsertionJoint] += 0.08;
    REQUIRE(arm.servo_jp(q));
    run(arm, 0.002);
    CHECK(arm.phase() == ArmPhase::kFault);
    CHECK_THAT(arm.fault_reason(), Catch::StartsWith("tracking error on insertion"));
    CHECK(arm.judge().count(JudgeEventKind::kVelocityLimit) == 1);
    CHECK(arm.judge().count(JudgeEventKind::kTrackingFault) == 1);
  }
  CHECK(arm.operating_state().state == OperatingState::kFault);
  CHECK(arm.operating_state().sub_state == arm.fault_reason());
  CHECK_FALSE(arm.is_homed());
  run(arm, 0.1);
  CHECK(arm.measured_js().effort.vector().isZero());
  CHECK(arm.phase() == ArmPhase::kFault);  // no automatic recovery
  CHECK(arm.servo_jp(arm.measured_js().position).code() == StatusCode::kFault);

  arm.set_axis_blocked(0, false);
  REQUIRE(arm.state_command(StateCommand::kEnable));
  CHECK(arm.phase() == ArmPhase::kPowering);
  run(arm, 0.5);
  CHECK(arm.phase() == ArmPhase::kEnabled);
  CHECK_FALSE(arm.is_homed());
  CHECK(arm.fault_reason().empty());
}

TEST_CASE("The 30 ms watchdog faults the arm only when the PC goes silent",
          "[firmware_sim][arm][watchdog]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  SECTION("messages every millisecond") {
    run(arm, 2.0);
    CHECK(arm.phase() == ArmPhase::kEnabled);
  }
  SECTION("messages every 25 ms") {
    for (int i = 0; i < 40; ++i) {
      arm.step_to(arm.now() + 25 * kMs);
      arm.keep_alive();
    }
    CHECK(arm.phase() == ArmPhase::kEnabled);
  }
  SECTION("silence") {
    const Timestamp last = arm.now();
    arm.step_to(last + 29 * kMs);
    CHECK(arm.phase() == ArmPhase::kEnabled);
    arm.step_to(last + 31 * kMs);
    CHECK(arm.phase() == ArmPhase::kFault);
    CHECK(arm.fault_reason() == "watchdog");
    CHECK(arm.operating_state().sub_state == "watchdog");
    CHECK(arm.judge().count(JudgeEventKind::kWatchdogFault) == 1);
    CHECK_FALSE(arm.is_homed());
  }
  SECTION("silence while powering") {
    REQUIRE(arm.state_command(StateCommand::kDisable));
    REQUIRE(arm.state_command(StateCommand::kEnable));
    arm.step_to(arm.now() + 40 * kMs);
    CHECK(arm.phase() == ArmPhase::kFault);
  }
  SECTION("no watchdog while disabled") {
    REQUIRE(arm.state_command(StateCommand::kDisable));
    arm.step_to(arm.now() + std::chrono::seconds(2));
    CHECK(arm.phase() == ArmPhase::kDisabled);
  }
}

TEST_CASE("The power and homing state machine", "[firmware_sim][arm][state]") {
  SimulatedPsm arm = make_arm();
  CHECK(arm.phase() == ArmPhase::kDisabled);
  CHECK(arm.operating_state().state == OperatingState::kDisabled);
  CHECK_FALSE(arm.operating_state().is_homed);
  CHECK_FALSE(arm.operating_state().is_busy);
  const JointPositions q0 = arm.measured_js().position;

  SECTION("disabled refuses motion and homing") {
    CHECK(arm.servo_jp(q0).code() == StatusCode::kFault);
    CHECK(arm.move_jp(q0).code() == StatusCode::kFault);
    CHECK(arm.jaw_servo_jp(0.1).code() == StatusCode::kFault);
    CHECK(arm.hold().code() == StatusCode::kFault);
    CHECK(arm.state_command(StateCommand::kHome).code() == StatusCode::kFault);
    CHECK(arm.state_command(StateCommand::kPause).code() == StatusCode::kFault);
    CHECK(arm.state_command(StateCommand::kResume).code() == StatusCode::kFault);
    CHECK(arm.phase() == ArmPhase::kDisabled);
  }

  SECTION("enable, power up, home, pause, resume, unhome, disable") {
    const std::uint64_t v0 = arm.operating_state_version();
    REQUIRE(arm.state_command(StateCommand::kEnable));
    CHECK(arm.phase() == ArmPhase::kPowering);
    CHECK(arm.operating_state().state == OperatingState::kDisabled);
    CHECK(arm.operating_state().sub_state == "POWERING");
    CHECK(arm.operating_state().is_busy);
    CHECK(arm.operating_state_version() > v0);
    run(arm, 0.39);
    CHECK(arm.phase() == ArmPhase::kPowering);
    run(arm, 0.02);
    CHECK(arm.phase() == ArmPhase::kEnabled);
    CHECK(arm.operating_state().state == OperatingState::kEnabled);
    CHECK_FALSE(arm.operating_state().is_busy);
    CHECK_FALSE(arm.is_homed());
    CHECK(arm.servo_jp(q0).code() == StatusCode::kFault);  // not homed
    CHECK(arm.state_command(StateCommand::kEnable));       // no-op when enabled
    CHECK(arm.phase() == ArmPhase::kEnabled);

    REQUIRE(arm.state_command(StateCommand::kHome));
    CHECK(arm.phase() == ArmPhase::kHoming);
    CHECK(arm.operating_state().state == OperatingState::kEnabled);
    CHECK(arm.operating_state().sub_state == "HOMING");
    CHECK(arm.operating_state().is_busy);
    const double homing_s = run_until(
        arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5);
    // Insertion 0 → 0.05 m at 0.2 m/s² is the only motion: 2·sqrt(0.05/0.2) = 1 s.
    CHECK(homing_s == Approx(1.0).margin(2e-3));
    CHECK(arm.phase() == ArmPhase::kEnabled);
    CHECK(arm.operating_state().is_homed);
    CHECK_FALSE(arm.operating_state().is_busy);
    run(arm, 0.3);
    CHECK(arm.measured_js().position[kInsertionJoint] == Approx(0.05).margin(1e-4));

    REQUIRE(arm.state_command(StateCommand::kPause));
    CHECK(arm.operating_state().state == OperatingState::kPaused);
    CHECK(arm.servo_jp(arm.measured_js().position).code() == StatusCode::kFault);
    CHECK(arm.hold());
    run(arm, 0.2);
    CHECK(arm.phase() == ArmPhase::kPaused);
    REQUIRE(arm.state_command(StateCommand::kResume));
    CHECK(arm.phase() == ArmPhase::kEnabled);
    CHECK(arm.is_homed());
    CHECK(arm.servo_jp(arm.setpoint_js().position));

    REQUIRE(arm.state_command(StateCommand::kUnhome));
    CHECK_FALSE(arm.is_homed());
    CHECK(arm.phase() == ArmPhase::kEnabled);
    REQUIRE(arm.state_command(StateCommand::kDisable));
    CHECK(arm.phase() == ArmPhase::kDisabled);
    CHECK(arm.operating_state().state == OperatingState::kDisabled);
  }

  SECTION("home during POWERING homes once the power is up") {
    REQUIRE(arm.state_command(StateCommand::kEnable));
    REQUIRE(arm.state_command(StateCommand::kHome));
    run(arm, 0.5);
    CHECK(arm.phase() == ArmPhase::kHoming);
    run_until(
        arm, [](const SimulatedPsm& a) { return a.is_homed(); }, 5);
    CHECK(arm.is_homed());
  }

  SECTION("pause, hold or disable during HOMING stop it unhomed") {
    REQUIRE(arm.state_command(StateCommand::kEnable));
    run(arm, 0.5);
    REQUIRE(arm.state_command(StateCommand::kHome));
    run(arm, 0.3);
    SECTION("pause") {
      REQUIRE(arm.state_command(StateCommand::kPause));
      CHECK(arm.phase() == ArmPhase::kPaused);
      REQUIRE(arm.state_command(StateCommand::kResume));
      CHECK(arm.phase() == ArmPhase::kEnabled);
    }
    SECTION("hold") {
      REQUIRE(arm.hold());
      CHECK(arm.phase() == ArmPhase::kEnabled);
    }
    SECTION("disable") {
      REQUIRE(arm.state_command(StateCommand::kDisable));
      CHECK(arm.phase() == ArmPhase::kDisabled);
    }
    const double where = arm.setpoint_js().position[kInsertionJoint];
    CHECK_FALSE(arm.is_homed());
    CHECK_FALSE(arm.operating_state().is_busy);
    run(arm, 1.0);
    CHECK_FALSE(arm.is_homed());
    CHECK(arm.setpoint_js().position[kInsertionJoint] == where);  // the homing move stopped
  }

  SECTION("FAULT from power loss; disable or enable leave it") {
    REQUIRE(arm.state_command(StateCommand::kEnable));
    run(arm, 0.5);
    arm.inject_power_loss();
    CHECK(arm.phase() == ArmPhase::kFault);
    CHECK(arm.operating_state().state == OperatingState::kFault);
    CHECK(arm.fault_reason() == "power loss");
    CHECK(arm.state_command(StateCommand::kHome).code() == StatusCode::kFault);
    CHECK(arm.state_command(StateCommand::kResume).code() == StatusCode::kFault);
    CHECK(arm.phase() == ArmPhase::kFault);
    CHECK(arm.judge().total() == 0);  // not the controller's doing
    SECTION("disable") {
      REQUIRE(arm.state_command(StateCommand::kDisable));
      CHECK(arm.phase() == ArmPhase::kDisabled);
      CHECK(arm.operating_state().sub_state == "DISABLED");
    }
    SECTION("enable") {
      REQUIRE(arm.state_command(StateCommand::kEnable));
      CHECK(arm.phase() == ArmPhase::kPowering);
      run(arm, 0.5);
      CHECK(arm.phase() == ArmPhase::kEnabled);
    }
  }
}

TEST_CASE("Non-finite commands are refused, change nothing and are counted",
          "[firmware_sim][arm][nan]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  const JointState before = arm.setpoint_js();
  const double jaw_before = arm.jaw_setpoint_js().position_rad;
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  JointPositions bad = before.position;
  bad[3] = nan;
  CHECK(arm.servo_jp(bad).code() == StatusCode::kInvalidArgument);
  bad[3] = -inf;
  CHECK(arm.move_jp(bad).code() == StatusCode::kInvalidArgument);
  CHECK(arm.jaw_servo_jp(nan).code() == StatusCode::kInvalidArgument);
  CHECK(arm.setpoint_js().position == before.position);
  CHECK(arm.jaw_setpoint_js().position_rad == jaw_before);
  CHECK_FALSE(arm.is_busy());
  CHECK(arm.judge().count(JudgeEventKind::kNonFinite) == 3);
  CHECK(arm.limit_warning_count() == 0);
  run(arm, 0.1);
  CHECK(arm.phase() == ArmPhase::kEnabled);
  CHECK(arm.measured_js().position.all_finite());
}

TEST_CASE("The same seed gives the same measured_js sequence", "[firmware_sim][arm][seed]") {
  const auto record = [](std::uint64_t seed) {
    SimulatedPsm arm = make_arm(seed);
    enable_and_home(arm);
    const AxisVector home = setpoint_axes(arm);
    std::vector<Vector6> trace;
    for (int ms = 0; ms < 500; ++ms) {
      run(arm, 0.001);
      servo_all(arm, smooth_goal(home, ms * 1e-3));
      trace.push_back(arm.measured_js().position.vector());
    }
    return trace;
  };
  const std::vector<Vector6> a = record(7);
  const std::vector<Vector6> b = record(7);
  const std::vector<Vector6> c = record(8);
  REQUIRE(a.size() == b.size());
  bool identical = true;
  bool differs = false;
  for (std::size_t i = 0; i < a.size(); ++i) {
    identical = identical && a[i] == b[i];
    differs = differs || a[i] != c[i];
  }
  CHECK(identical);
  CHECK(differs);
}

TEST_CASE("measured_cp is nominal FK of measured_js", "[firmware_sim][arm]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  CHECK(arm.measured_cp().isApprox(nominal_model().forward(arm.measured_js().position), 1e-15));
  CHECK(arm.setpoint_cp().isApprox(nominal_model().forward(arm.setpoint_js().position), 1e-15));
  CHECK(arm.measured_js().stamp == arm.last_tick_time());
  CHECK(arm.measured_js().valid);
}

TEST_CASE("The steady-state servo loop makes no heap allocation", "[firmware_sim][arm][alloc]") {
  SimulatedPsm arm = make_arm();
  enable_and_home(arm);
  const AxisVector home = setpoint_axes(arm);
  const Timestamp t0 = arm.now();
  double checksum = 0.0;
  for (int ms = 0; ms < 100; ++ms) {  // warm-up
    arm.step_to(t0 + ms * kMs);
    servo_all(arm, smooth_goal(home, ms * 1e-3));
  }
  // The counter itself works: a heap allocation shows up.
  const std::size_t probe = allocation_count();
  auto boxed = std::make_unique<double>(1.0);
  REQUIRE(allocation_count() == probe + 1);
  checksum += *boxed;

  REQUIRE(arm.config().error.backlash.enabled);
  REQUIRE(arm.config().error.cable_stretch.enabled);
  const std::size_t before = allocation_count();
  for (int ms = 100; ms < 1100; ++ms) {
    arm.step_to(t0 + ms * kMs);
    const AxisVector goal = smooth_goal(home, ms * 1e-3);
    const Status s = arm.servo_jp(joints_of(goal));
    const Status j = arm.jaw_servo_jp(goal[kJawAxis]);
    // The ground truth too: the shipped arm's error model (play operators, stretch through the
    // Jacobian) runs in every tick and every true_* query.
    checksum += arm.measured_js().position[0] + arm.measured_cp().translation().x() +
                arm.true_tool_tip().translation().x() + (s && j ? 0.0 : 1.0);
  }
  const std::size_t allocations = allocation_count() - before;
  CHECK(allocations == 0);
  CHECK(std::isfinite(checksum));
}
