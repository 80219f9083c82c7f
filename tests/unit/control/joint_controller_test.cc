// The 1 kHz joint stage on its own: what it commands (and refuses to command) for each robot
// state and target, against a recording RobotIo.
#include <catch2/catch.hpp>
#include <cmath>
#include <limits>

#include "control/joint_controller.h"
#include "control_test_support.h"

namespace needlepick::control {
namespace {

using testing::psm_model;
using testing::ready_state;
using testing::RecordingRobotIo;

constexpr Duration kTick = std::chrono::milliseconds(1);

const JointPositions kStart{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};

JointTarget target_at(const JointPositions& q, Timestamp stamp, Timestamp reach_by,
                      std::uint64_t seq = 1, double jaw_rad = 0.0) {
  JointTarget t;
  t.q = q;
  t.jaw_rad = jaw_rad;
  t.stamp = stamp;
  t.reach_by = reach_by;
  t.seq = seq;
  return t;
}

/// Steps the stage every millisecond from `from` for `ticks` ticks, the robot at `state`. With
/// `refresh`, the task sends that target again every tick (new stamp, same sequence number), as
/// its thread does while a motion runs; otherwise the target ages.
JointControlTick run_ticks(JointController& stage, RecordingRobotIo& io, RobotState state,
                           Timestamp from, int ticks, const JointTarget* refresh = nullptr) {
  JointControlTick last;
  for (int k = 0; k < ticks; ++k) {
    const Timestamp now = from + k * kTick;
    if (refresh != nullptr) {
      JointTarget again = *refresh;
      again.stamp = now;
      stage.set_target(again);
    }
    state.last_update = now;
    last = stage.step(now, state, io);
  }
  return last;
}

}  // namespace

TEST_CASE("joint stage: a robot that is not ready gets no command", "[joint_stage]") {
  const Timestamp now = from_seconds(1.0);
  JointController stage(psm_model(), JointControlConfig{});
  stage.set_target(target_at(kStart, now, now + from_seconds(0.1)));
  RecordingRobotIo io;

  SECTION("stale state") {
    RobotState s = ready_state(kStart, now);
    s.stale = true;
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
  }
  SECTION("not enabled") {
    RobotState s = ready_state(kStart, now);
    s.operating_state.state = OperatingState::kDisabled;
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
  }
  SECTION("not homed") {
    RobotState s = ready_state(kStart, now);
    s.operating_state.is_homed = false;
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
  }
  SECTION("the link reports a problem") {
    RobotState s = ready_state(kStart, now);
    s.link_problem = "desynchronised";
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
  }
  SECTION("measured joints never received or not finite") {
    RobotState s = ready_state(kStart, now);
    s.measured_js.valid = false;
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
    s = ready_state(kStart, now);
    s.measured_js.position[2] = std::numeric_limits<double>::quiet_NaN();
    CHECK(stage.step(now, s, io).mode == JointControlMode::kIdle);
  }
  CHECK(io.servo.empty());
  CHECK(io.jaw.empty());
  CHECK_FALSE(stage.has_setpoint());
}

TEST_CASE("joint stage: holds at the arm's setpoint without a usable target", "[joint_stage]") {
  const Timestamp now = from_seconds(2.0);
  JointControlConfig config;
  JointController stage(psm_model(), config);
  RecordingRobotIo io;
  RobotState s = ready_state(kStart, now);
  // The arm's own setpoint differs slightly from the measured joints: the stage starts there.
  s.setpoint_js.position[0] = 0.01;

  SECTION("no target") {
    const JointControlTick tick = stage.step(now, s, io);
    CHECK(tick.mode == JointControlMode::kHolding);
    CHECK(tick.reason == "no_target");
    CHECK(tick.setpoint == s.setpoint_js.position);
  }
  SECTION("a target older than target_max_age_s") {
    stage.set_target(target_at(JointPositions{0.2, 0.0, 0.1, 0.0, 0.0, 0.0},
                               now - from_seconds(config.target_max_age_s + 0.01), now));
    const JointControlTick tick = stage.step(now, s, io);
    CHECK(tick.reason == "stale_target");
    CHECK(tick.setpoint == s.setpoint_js.position);
    CHECK(stage.stats().stale_targets == 1);
  }
  SECTION("a target stamped in the future beyond the age bound") {
    stage.set_target(target_at(JointPositions{0.2, 0.0, 0.1, 0.0, 0.0, 0.0},
                               now + from_seconds(config.target_max_age_s + 0.01),
                               now + from_seconds(1.0)));
    CHECK(stage.step(now, s, io).reason == "stale_target");
  }
  SECTION("a non-finite target") {
    JointPositions q = kStart;
    q[4] = std::numeric_limits<double>::infinity();
    stage.set_target(target_at(q, now, now + from_seconds(0.1)));
    const JointControlTick tick = stage.step(now, s, io);
    CHECK(tick.reason == "non_finite_target");
    CHECK(stage.stats().rejected_targets == 1);
    stage.set_target(target_at(kStart, now, now + from_seconds(0.1), 2,
                               std::numeric_limits<double>::quiet_NaN()));
    CHECK(stage.step(now + kTick, s, io).reason == "non_finite_target");
  }
  SECTION("a cleared target") {
    stage.set_target(
        target_at(JointPositions{0.2, 0.0, 0.1, 0.0, 0.0, 0.0}, now, now + from_seconds(0.1)));
    stage.clear_target();
    CHECK(stage.step(now, s, io).reason == "no_target");
  }
  // Holding still writes (the stream feeds the arm's watchdog), and only finite joints.
  REQUIRE(io.servo.size() >= 1);
  for (const JointPositions& q : io.servo) CHECK(q.all_finite());
  CHECK(io.servo.back() == s.setpoint_js.position);
}

TEST_CASE("joint stage: interpolates to the target by its deadline within the velocity limits",
          "[joint_stage]") {
  const Timestamp now = from_seconds(4.0);
  JointControlConfig config;
  JointController stage(psm_model(), config);
  RecordingRobotIo io;
  const RobotState s = ready_state(kStart, now);
  const JointPositions goal{0.05, -0.04, 0.12, 0.3, -0.2, 0.1};
  const JointTarget target = target_at(goal, now, now + from_seconds(0.2), 1, 0.5);
  stage.set_target(target);

  // Halfway through, the setpoint is halfway (the interpolation is linear in time).
  JointControlTick tick = run_ticks(stage, io, s, now, 101, &target);
  CHECK(tick.mode == JointControlMode::kTracking);
  CHECK_FALSE(tick.rate_limited);
  for (int i = 0; i < kPsmJointCount; ++i) {
    CHECK(tick.setpoint[i] == Approx(kStart[i] + 0.5 * (goal[i] - kStart[i])).margin(1e-9));
  }
  // At the deadline and after it, the setpoint is the target.
  tick = run_ticks(stage, io, s, now + 101 * kTick, 150, &target);
  for (int i = 0; i < kPsmJointCount; ++i) CHECK(tick.setpoint[i] == Approx(goal[i]));
  CHECK(tick.jaw_setpoint_rad == Approx(0.5));

  // No step of any tick exceeded a joint's velocity limit.
  for (std::size_t k = 1; k < io.servo.size(); ++k) {
    for (int i = 0; i < kPsmJointCount; ++i) {
      const double step = std::abs(io.servo[k][i] - io.servo[k - 1][i]);
      CHECK(step <= config.max_velocity[static_cast<std::size_t>(i)] * 0.001 + 1e-12);
    }
  }
}

TEST_CASE("joint stage: a target too fast for the limits is clipped and reported",
          "[joint_stage]") {
  const Timestamp now = from_seconds(5.0);
  JointControlConfig config;
  JointController stage(psm_model(), config);
  RecordingRobotIo io;
  const RobotState s = ready_state(kStart, now);
  // 0.3 rad of yaw in 10 ms would be 30 rad/s.
  JointPositions goal = kStart;
  goal[0] = 0.3;
  stage.set_target(target_at(goal, now, now + from_seconds(0.01)));
  const JointControlTick tick = run_ticks(stage, io, s, now, 21);
  CHECK(tick.rate_limited);
  CHECK(stage.stats().rate_limited_ticks > 0);
  // 20 ticks of 1 ms at the velocity limit.
  CHECK(tick.setpoint[0] == Approx(config.max_velocity[0] * 0.020).margin(1e-9));
}

TEST_CASE("joint stage: a target that is not sent again goes stale and the stage stops there",
          "[joint_stage]") {
  const Timestamp now = from_seconds(5.5);
  JointControlConfig config;
  JointController stage(psm_model(), config);
  RecordingRobotIo io;
  const RobotState s = ready_state(kStart, now);
  JointPositions goal = kStart;
  goal[1] = 0.1;
  // Due in 1 s, but the task stops sending it: after target_max_age_s the stage holds.
  stage.set_target(target_at(goal, now, now + from_seconds(1.0)));
  const int age_ticks = static_cast<int>(config.target_max_age_s * 1000.0);
  run_ticks(stage, io, s, now, age_ticks + 1);
  const double reached = stage.setpoint()[1];
  CHECK(reached == Approx(0.1 * config.target_max_age_s).margin(1e-3));
  const JointControlTick tick = run_ticks(stage, io, s, now + (age_ticks + 1) * kTick, 100);
  CHECK(tick.mode == JointControlMode::kHolding);
  CHECK(tick.reason == "stale_target");
  CHECK(tick.setpoint[1] == reached);
}

TEST_CASE("joint stage: after the robot was not ready it restarts from the measured joints",
          "[joint_stage]") {
  const Timestamp now = from_seconds(8.0);
  JointController stage(psm_model(), JointControlConfig{});
  RecordingRobotIo io;
  JointPositions goal = kStart;
  goal[1] = 0.05;
  stage.set_target(target_at(goal, now, now + from_seconds(0.05)));
  run_ticks(stage, io, ready_state(kStart, now), now, 60);
  REQUIRE(stage.setpoint()[1] == Approx(0.05));

  RobotState off = ready_state(kStart, now);
  off.operating_state.state = OperatingState::kFault;
  CHECK(stage.step(now + from_seconds(0.1), off, io).mode == JointControlMode::kIdle);

  // The arm was moved while disabled; on re-enable, the old setpoint is never servoed to.
  const JointPositions moved{0.02, 0.01, 0.11, 0.0, 0.0, 0.0};
  stage.clear_target();
  const JointControlTick tick =
      stage.step(now + from_seconds(0.2), ready_state(moved, now + from_seconds(0.2)), io);
  CHECK(tick.mode == JointControlMode::kHolding);
  CHECK(tick.setpoint == moved);
}

TEST_CASE("joint stage: a setpoint_js never received is not servoed to, the measured joints are",
          "[joint_stage]") {
  JointController jc(psm_model(), JointControlConfig{});
  RecordingRobotIo io;
  const Timestamp t = from_seconds(1.0);
  RobotState s = ready_state(kStart, t);
  s.setpoint_js = JointState{};  // never received: zeros, not valid
  s.jaw_setpoint_js = JawState{};
  s.jaw_measured_js.position_rad = 0.4;
  const JointControlTick tick = jc.step(t, s, io);
  CHECK(tick.mode == JointControlMode::kHolding);
  REQUIRE(io.servo.size() == 1);
  CHECK(io.servo.back() == kStart);
  CHECK(tick.jaw_setpoint_rad == Approx(0.4));

  // An invalid measured_js or a link problem: nothing is commanded at all.
  JointController jc2(psm_model(), JointControlConfig{});
  RecordingRobotIo io2;
  s = ready_state(kStart, t);
  s.measured_js.valid = false;
  CHECK(jc2.step(t, s, io2).mode == JointControlMode::kIdle);
  s = ready_state(kStart, t);
  s.link_problem = "the arm streamer does not send setpoint_js";
  CHECK(jc2.step(t, s, io2).mode == JointControlMode::kIdle);
  CHECK(io2.servo.empty());
}

TEST_CASE("joint stage: idle when the robot is not ready, holds without a usable target",
          "[joint_stage]") {
  JointController jc(psm_model(), JointControlConfig{});
  RecordingRobotIo io;
  Timestamp t{0};
  RobotState s = ready_state(kStart, t);
  s.stale = true;
  CHECK(jc.step(t, s, io).mode == JointControlMode::kIdle);
  CHECK(io.servo.empty());
  s = ready_state(kStart, t);
  s.operating_state.state = OperatingState::kFault;
  CHECK(jc.step(t, s, io).mode == JointControlMode::kIdle);
  CHECK(io.servo.empty());

  s = ready_state(kStart, t);
  JointControlTick tick = jc.step(t, s, io);
  CHECK(tick.mode == JointControlMode::kHolding);
  CHECK(tick.reason == "no_target");
  REQUIRE(io.servo.size() == 1);
  CHECK(io.servo.back() == kStart);  // holding repeats the measured setpoint

  // NaN target: rejected, holds.
  JointTarget bad;
  bad.q = kStart;
  bad.q[1] = std::numeric_limits<double>::quiet_NaN();
  bad.stamp = t;
  bad.reach_by = t;
  bad.seq = 1;
  jc.set_target(bad);
  t += std::chrono::milliseconds(1);
  tick = jc.step(t, s, io);
  CHECK(tick.reason == "non_finite_target");
  CHECK(io.servo.back().all_finite());
  CHECK(io.servo.back() == kStart);

  // Stale target: holds.
  JointTarget old;
  old.q = JointPositions{0.1, 0.0, 0.12, 0.0, 0.0, 0.0};
  old.stamp = t - from_seconds(1.0);
  old.reach_by = old.stamp;
  old.seq = 2;
  jc.set_target(old);
  t += std::chrono::milliseconds(1);
  tick = jc.step(t, s, io);
  CHECK(tick.reason == "stale_target");
  CHECK(io.servo.back() == kStart);
}

TEST_CASE("joint stage: a servo command the backend refuses is reported and counted",
          "[joint_stage]") {
  JointController jc(psm_model(), JointControlConfig{});
  RecordingRobotIo io;
  const Timestamp t{0};
  const RobotState s = ready_state(kStart, t);
  JointControlTick tick = jc.step(t, s, io);
  CHECK(tick.command.is_ok());
  io.refuse_servo = true;
  tick = jc.step(t + std::chrono::milliseconds(1), s, io);
  CHECK_FALSE(tick.command.is_ok());
  CHECK_THAT(tick.command.message(), Catch::Contains("not enabled"));
  CHECK(jc.stats().command_errors == 1);
  CHECK(tick.mode == JointControlMode::kHolding);  // it keeps repeating its setpoint
}

TEST_CASE("joint stage: interpolates to a fresh target within the velocity limits",
          "[joint_stage]") {
  JointControlConfig c;
  JointController jc(psm_model(), c);
  RecordingRobotIo io;
  Timestamp t{0};
  const RobotState s = ready_state(kStart, t);
  jc.step(t, s, io);
  JointTarget target;
  target.q = JointPositions{0.3, -0.2, 0.15, 0.5, 0.2, -0.2};
  target.stamp = t;
  target.reach_by = t + from_seconds(0.04);
  target.seq = 1;
  jc.set_target(target);
  JointPositions previous = io.servo.back();
  bool limited = false;
  for (int k = 0; k < 1000; ++k) {
    t += std::chrono::milliseconds(1);
    target.stamp = t;  // the task keeps it fresh
    jc.set_target(target);
    const JointControlTick tick = jc.step(t, s, io);
    REQUIRE(tick.mode == JointControlMode::kTracking);
    limited = limited || tick.rate_limited;
    for (int i = 0; i < kPsmJointCount; ++i) {
      REQUIRE(std::abs(io.servo.back()[i] - previous[i]) <=
              c.max_velocity[static_cast<std::size_t>(i)] * 0.001 + 1e-12);
    }
    previous = io.servo.back();
  }
  CHECK(limited);  // 0.3 rad in 40 ms is faster than 1.5 rad/s
  CHECK((io.servo.back().vector() - target.q.vector()).norm() < 1e-9);
  // A target outside the joint limits is clamped, never passed on.
  JointTarget far = target;
  far.q[0] = 3.0;
  far.seq = 2;
  far.stamp = t;
  far.reach_by = t;
  jc.set_target(far);
  for (int k = 0; k < 3000; ++k) {
    t += std::chrono::milliseconds(1);
    far.stamp = t;
    jc.set_target(far);
    jc.step(t, s, io);
  }
  CHECK(psm_model().check_limits(io.servo.back()).is_ok());
  CHECK(jc.stats().limit_clamps > 0);
}

TEST_CASE("joint stage: the jaw goal is kept within the kinematics' jaw limits", "[joint_stage]") {
  PsmKinematicsConfig kinematics = psm_model().config();
  kinematics.jaw_lower_rad = -0.2;
  kinematics.jaw_upper_rad = 0.5;
  const PsmModel model(kinematics);
  JointController stage(model, JointControlConfig{});
  RecordingRobotIo io;
  const Timestamp t0 = from_seconds(1.0);
  const RobotState s = ready_state(kStart, t0);
  // 400 ms at the default 10 rad/s: far enough for either limit.
  const JointTarget open = target_at(kStart, t0, t0, 1, 1.2);
  CHECK(run_ticks(stage, io, s, t0, 400, &open).jaw_setpoint_rad == Approx(0.5));
  const Timestamp t1 = t0 + 400 * kTick;
  const JointTarget closed = target_at(kStart, t1, t1, 2, -0.6);
  CHECK(run_ticks(stage, io, s, t1, 400, &closed).jaw_setpoint_rad == Approx(-0.2));
  CHECK(io.jaw.back() == Approx(-0.2));
}

}  // namespace needlepick::control
