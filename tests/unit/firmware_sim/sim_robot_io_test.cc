#include "firmware_sim/backend/sim_robot_io.h"

#include <atomic>
#include <catch2/catch.hpp>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <memory>
#include <new>
#include <numbers>

#include "core/config.h"
#include "robot_io/robot_io_factory.h"
#include "support/allocation_counter.h"
#include "support/shipped_config.h"

using namespace needlepick;
using sim_arm::ArmPhase;
using sim_arm::JudgeEventKind;

using needlepick::testing::allocation_count;

namespace {

constexpr Duration kMs = std::chrono::milliseconds(1);

std::unique_ptr<sim_backend::SimRobotIo> make_io(std::uint64_t seed = 1) {
  SimRobotIoConfig cfg;
  cfg.seed = seed;  // config_file empty: the shipped config/firmware_sim.json
  auto io = sim_backend::make_sim_robot_io(cfg, shipped_config_dir());
  REQUIRE(io->configure());
  REQUIRE(io->activate());
  return io;
}

/// A 1 kHz controller cycle on a simulated clock: read, then `command`, then write.
struct Loop {
  sim_backend::SimRobotIo& io;
  Timestamp now{0};

  template <typename Command>
  void cycle(Command command) {
    now += kMs;
    REQUIRE(io.read(now));
    command();
    REQUIRE(io.write(now).is_ok());
  }
  void run(double seconds) {
    const int cycles = static_cast<int>(std::lround(seconds * 1e3));
    for (int i = 0; i < cycles; ++i) cycle([] {});
  }
  template <typename Predicate>
  bool run_until(Predicate done, double timeout_s) {
    const int cycles = static_cast<int>(std::lround(timeout_s * 1e3));
    for (int i = 0; i < cycles && !done(io.state()); ++i) cycle([] {});
    return done(io.state());
  }
};

void enable_and_home(Loop& loop) {
  REQUIRE(loop.io.state_command(StateCommand::kEnable));
  REQUIRE(loop.run_until(
      [](const RobotState& s) { return s.operating_state.state == OperatingState::kEnabled; },
      1.0));
  REQUIRE(loop.io.state_command(StateCommand::kHome));
  REQUIRE(loop.run_until(
      [](const RobotState& s) { return s.operating_state.is_homed && !s.operating_state.is_busy; },
      5.0));
}

JointPositions smooth_goal(const JointPositions& home, double t) {
  constexpr std::array<double, kPsmJointCount> kAmplitude{0.3, 0.2, 0.03, 0.5, 0.4, 0.4};
  constexpr std::array<double, kPsmJointCount> kFrequency_hz{0.2, 0.25, 0.2, 0.3, 0.3, 0.35};
  JointPositions q = home;
  for (int i = 0; i < kPsmJointCount; ++i) {
    const auto u = static_cast<std::size_t>(i);
    q[i] += kAmplitude[u] * (1.0 - std::cos(2.0 * std::numbers::pi * kFrequency_hz[u] * t));
  }
  return q;
}

}  // namespace

TEST_CASE("The sim backend's lifecycle and staleness", "[robot_io][sim]") {
  SimRobotIoConfig cfg;
  auto io = sim_backend::make_sim_robot_io(cfg, shipped_config_dir());
  CHECK(io->backend() == "sim");
  CHECK(io->state().stale);
  CHECK(io->read(Timestamp{0}).code() == StatusCode::kUnavailable);
  CHECK(io->write(Timestamp{0}).code() == StatusCode::kUnavailable);
  CHECK(io->activate().code() == StatusCode::kUnavailable);  // not configured
  REQUIRE(io->configure());
  CHECK(io->read(Timestamp{0}).code() == StatusCode::kUnavailable);  // not active
  REQUIRE(io->activate());
  CHECK(io->configure().code() == StatusCode::kInvalidArgument);  // active

  const Timestamp t0 = std::chrono::seconds(1000);  // a clock that started long ago
  REQUIRE(io->read(t0));
  CHECK_FALSE(io->state().stale);
  CHECK(io->state().seq == 1);
  CHECK(io->state().last_update == t0);
  CHECK(io->state().measured_js.valid);
  CHECK(io->state().measured_cp.valid);
  CHECK(io->state().jaw_measured_js.valid);
  CHECK(io->state().operating_state.state == OperatingState::kDisabled);
  REQUIRE(io->read(t0 + kMs));
  CHECK(io->state().seq == 2);
  CHECK(io->state().measured_js.stamp > t0);
  CHECK(io->state().measured_js.stamp <= t0 + kMs);
  // The arm's clock began at the first read: it did not simulate (or watchdog) 1000 s of past.
  CHECK(io->arm().tick_count() == 1);

  REQUIRE(io->deactivate());
  CHECK(io->state().stale);
  CHECK(io->read(t0 + 2 * kMs).code() == StatusCode::kUnavailable);
  const RobotIoCounters c = io->counters();
  CHECK(c.stale_transitions == 2);
  CHECK(c.reads == 5);
  CHECK(c.messages_received == 2);
  REQUIRE(io->activate());
  REQUIRE(io->read(t0 + 3 * kMs));
  CHECK_FALSE(io->state().stale);
}

TEST_CASE("Enable, home and servo through the sim backend", "[robot_io][sim]") {
  auto io = make_io();
  Loop loop{*io};
  loop.run(0.01);

  SECTION("motion before homing is refused and latches nothing") {
    const JointPositions q = io->state().measured_js.position;
    CHECK(io->servo_jp(q).code() == StatusCode::kFault);
    CHECK(io->move_jp(q).code() == StatusCode::kFault);
    CHECK(io->jaw_servo_jp(0.1).code() == StatusCode::kFault);
    CHECK(io->hold().code() == StatusCode::kFault);
    CHECK(io->write(loop.now));
    CHECK(io->counters().commands_sent == 0);
  }

  SECTION("state commands are latched and delivered by write") {
    REQUIRE(io->state_command(StateCommand::kEnable));
    REQUIRE(io->read(loop.now));
    CHECK(io->state().operating_state.state == OperatingState::kDisabled);
    CHECK_FALSE(io->state().operating_state.is_busy);
    loop.cycle([] {});
    // This cycle's read came before its write delivered the enable.
    CHECK(io->state().operating_state.state == OperatingState::kDisabled);
    CHECK(io->state().operating_state.sub_state == "DISABLED");
    loop.run(0.001);
    CHECK(io->state().operating_state.sub_state == "POWERING");
    CHECK(io->state().operating_state.is_busy);
    enable_and_home(loop);
    CHECK(io->state().operating_state.state == OperatingState::kEnabled);
    CHECK(io->state().measured_js.position[kInsertionJoint] == Approx(0.05).margin(2e-4));

    // State as dVRK publishes it: measured_cp is nominal FK of measured_js.
    const PsmModel& model = io->arm().model();
    CHECK(io->state().measured_cp.X_RK.isApprox(model.forward(io->state().measured_js.position),
                                                1e-15));
    CHECK(io->state().setpoint_cp.X_RK.isApprox(model.forward(io->state().setpoint_js.position),
                                                1e-15));
    CHECK(io->state().measured_cp.stamp == io->state().measured_js.stamp);

    SECTION("a smooth servo trajectory is tracked") {
      // The trajectory sweeps ±0.6 rad of yaw: in the shipped scene it would take the tool tip
      // through a workspace wall, which is not what this test is about.
      io->arm().judge().set_workspace_planes({});
      const JointPositions home = io->state().setpoint_js.position;
      Vector6 max_error = Vector6::Zero();
      double t = 0.0;
      for (int ms = 0; ms < 3000; ++ms) {
        loop.cycle([&] {
          max_error = max_error.cwiseMax(
              (io->state().measured_js.position.vector() - smooth_goal(home, t).vector())
                  .cwiseAbs());
          t += 1e-3;
          REQUIRE(io->servo_jp(smooth_goal(home, t)));
          REQUIRE(io->jaw_servo_jp(0.2 * std::sin(t)));
        });
      }
      INFO("max error " << max_error.transpose());
      CHECK(max_error[kInsertionJoint] < 5e-4);
      CHECK(max_error.head<2>().maxCoeff() < 5e-3);
      CHECK(max_error.tail<3>().maxCoeff() < 5e-3);
      CHECK(std::abs(io->state().jaw_measured_js.position_rad - 0.2 * std::sin(t)) < 5e-3);
      CHECK(io->judge().total() == 0);
      CHECK(io->state().operating_state.state == OperatingState::kEnabled);
    }

    SECTION("move_jp runs busy to its goal; hold stops it") {
      const JointPositions goal{0.3, 0.2, 0.1, 0.0, 0.0, 0.0};
      REQUIRE(io->move_jp(goal));
      loop.run(0.002);
      CHECK(io->state().operating_state.is_busy);
      SECTION("to the goal") {
        REQUIRE(
            loop.run_until([](const RobotState& s) { return !s.operating_state.is_busy; }, 5.0));
        loop.run(0.3);
        CHECK((io->state().measured_js.position.vector() - goal.vector()).norm() < 1e-3);
      }
      SECTION("hold") {
        loop.run(0.2);
        REQUIRE(io->hold());
        loop.run(0.002);
        CHECK_FALSE(io->state().operating_state.is_busy);
        const double yaw = io->state().setpoint_js.position[0];
        loop.run(0.3);
        CHECK(io->state().setpoint_js.position[0] == yaw);
        CHECK(yaw > 0.0);
        CHECK(yaw < 0.3);
      }
    }

    SECTION("the last motion command before a write wins") {
      const JointPositions q = io->state().setpoint_js.position;
      JointPositions far = q;
      far[0] += 0.2;
      REQUIRE(io->move_jp(far));
      REQUIRE(io->servo_jp(q));
      loop.run(0.005);
      CHECK_FALSE(io->state().operating_state.is_busy);
      CHECK(io->state().setpoint_js.position == q);
    }
  }
}

TEST_CASE("Non-finite commands are refused by the sim backend and judged", "[robot_io][sim]") {
  auto io = make_io();
  Loop loop{*io};
  REQUIRE(io->state_command(StateCommand::kEnable));
  loop.run(0.01);
  enable_and_home(loop);
  const JointPositions before = io->state().setpoint_js.position;
  JointPositions bad = before;
  bad[1] = std::numeric_limits<double>::quiet_NaN();
  CHECK(io->servo_jp(bad).code() == StatusCode::kInvalidArgument);
  bad[1] = std::numeric_limits<double>::infinity();
  CHECK(io->move_jp(bad).code() == StatusCode::kInvalidArgument);
  CHECK(io->jaw_servo_jp(std::numeric_limits<double>::quiet_NaN()).code() ==
        StatusCode::kInvalidArgument);
  loop.run(0.01);
  CHECK(io->state().setpoint_js.position == before);
  CHECK(io->judge().count(JudgeEventKind::kNonFinite) == 3);
  CHECK(io->counters().messages_rejected == 3);
  CHECK(io->state().operating_state.state == OperatingState::kEnabled);
}

TEST_CASE("The sim backend's watchdog: writes keep the arm alive, silence faults it",
          "[robot_io][sim][watchdog]") {
  auto io = make_io();
  Loop loop{*io};
  REQUIRE(io->state_command(StateCommand::kEnable));
  loop.run(0.01);
  enable_and_home(loop);

  SECTION("a 1 kHz loop that keeps writing") {
    loop.run(2.0);
    CHECK(io->state().operating_state.state == OperatingState::kEnabled);
  }
  SECTION("reads only, no writes, for 40 ms") {
    for (int ms = 0; ms < 40; ++ms) {
      loop.now += kMs;
      REQUIRE(io->read(loop.now));
    }
    CHECK(io->state().operating_state.state == OperatingState::kFault);
    CHECK(io->state().operating_state.sub_state == "watchdog");
    CHECK_FALSE(io->state().operating_state.is_homed);
    CHECK_FALSE(io->state().stale);  // the link is fine; the arm is in FAULT
    CHECK(io->judge().count(JudgeEventKind::kWatchdogFault) == 1);
    CHECK(io->servo_jp(io->state().measured_js.position).code() == StatusCode::kFault);
    // A new enable leaves FAULT.
    REQUIRE(io->state_command(StateCommand::kEnable));
    REQUIRE(loop.run_until(
        [](const RobotState& s) { return s.operating_state.state == OperatingState::kEnabled; },
        1.0));
  }
  SECTION("a write every 20 ms is enough; a gap of 35 ms is not") {
    for (int i = 0; i < 10; ++i) {
      loop.now += 20 * kMs;
      REQUIRE(io->read(loop.now));
      REQUIRE(io->write(loop.now));
    }
    CHECK(io->state().operating_state.state == OperatingState::kEnabled);
    loop.now += 35 * kMs;
    REQUIRE(io->read(loop.now));
    CHECK(io->state().operating_state.state == OperatingState::kFault);
  }
}

TEST_CASE("The sim backend is deterministic from its seed", "[robot_io][sim][seed]") {
  const auto trace = [](std::uint64_t seed) {
    auto io = make_io(seed);
    Loop loop{*io};
    REQUIRE(io->state_command(StateCommand::kEnable));
    loop.run(0.01);
    enable_and_home(loop);
    const JointPositions home = io->state().setpoint_js.position;
    std::vector<JointPositions> out;
    double t = 0.0;
    for (int ms = 0; ms < 300; ++ms) {
      loop.cycle([&] {
        t += 1e-3;
        REQUIRE(io->servo_jp(smooth_goal(home, t)));
      });
      out.push_back(io->state().measured_js.position);
    }
    return out;
  };
  CHECK(trace(42) == trace(42));
  CHECK(trace(42) != trace(43));
}

TEST_CASE("A bad firmware_sim file fails sim_backend::make_sim_robot_io naming the file and field",
          "[robot_io][sim][config]") {
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "needlepick_sim_test";
  std::filesystem::create_directories(dir);
  const std::filesystem::path file = dir / "firmware_sim.json";
  {
    std::ofstream out(file);
    out << R"({"$schema": "schemas/firmware_sim.schema.json", "version": 1,
               "arm": {"home_joints": [0, 0, 0.5, 0, 0, 0]}})";
  }
  SimRobotIoConfig cfg;
  cfg.config_file = file;
  try {
    sim_backend::make_sim_robot_io(cfg, shipped_config_dir());
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.file() == file.string());
    CHECK(e.field() == "/arm/home_joints/2");
  }
  {
    std::ofstream out(file);
    out << R"({"$schema": "schemas/firmware_sim.schema.json", "version": 1,
               "judge": {"max_event": 3}})";
  }
  try {
    sim_backend::make_sim_robot_io(cfg, shipped_config_dir());
    FAIL("no error");
  } catch (const ConfigError& e) {
    CHECK(e.field() == "/judge/max_event");
  }
  std::filesystem::remove_all(dir);
}

TEST_CASE("The steady-state read/servo/write cycle makes no heap allocation",
          "[robot_io][sim][alloc]") {
  auto io = make_io();
  Loop loop{*io};
  REQUIRE(io->state_command(StateCommand::kEnable));
  loop.run(0.01);
  enable_and_home(loop);
  const JointPositions home = io->state().setpoint_js.position;
  double t = 0.0;
  Timestamp now = loop.now;
  bool all_ok = true;
  const auto cycle = [&] {
    now += kMs;
    t += 1e-3;
    all_ok = io->read(now).is_ok() && all_ok;
    all_ok = io->servo_jp(smooth_goal(home, t)).is_ok() && all_ok;
    all_ok = io->jaw_servo_jp(0.1 * std::sin(t)).is_ok() && all_ok;
    all_ok = io->write(now).is_ok() && all_ok;
  };
  for (int i = 0; i < 100; ++i) cycle();
  // The counter itself works: a heap allocation shows up.
  const std::size_t probe = allocation_count();
  auto boxed = std::make_unique<double>(1.0);
  REQUIRE(allocation_count() == probe + 1);
  const std::size_t before = allocation_count();
  for (int i = 0; i < 1000; ++i) cycle();
  CHECK(allocation_count() - before == 0);
  CHECK(all_ok);
  CHECK(*boxed == 1.0);
}

TEST_CASE("The sim backend's judge watches the scene's workspace boards", "[robot_io][sim]") {
  auto io = make_io();
  REQUIRE(io->judge().watches_workspace());
  Loop loop{*io};
  loop.run(0.01);
  enable_and_home(loop);
  // Straight down from the RCM to the end of the insertion stroke: through the floor board.
  JointPositions deep = io->state().setpoint_js.position;
  deep[kInsertionJoint] = 0.24;
  REQUIRE(io->move_jp(deep));
  loop.run(2.0);
  const Vector3 p_R_tip = io->arm().true_tool_tip().translation();
  bool below_a_board = false;
  for (const auto& h : io->judge().config().workspace_planes) below_a_board |= h.contains(p_R_tip);
  REQUIRE(below_a_board);  // the default scene puts the floor within the insertion stroke
  CHECK(io->judge().count(sim_arm::JudgeEventKind::kWorkspace) >= 1);
}

TEST_CASE("make_robot_io builds the sim backend once the simulation registered it",
          "[robot_io][sim]") {
  RobotIoConfig cfg;
  cfg.backend = "ros2";
  try {
    (void)make_robot_io(cfg, shipped_config_dir());
    FAIL("an unknown backend was built");
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    CHECK(what.find("/robot_io/backend") != std::string::npos);
    CHECK(what.find("'ros2'") != std::string::npos);
    CHECK(what.find("dvrk") != std::string::npos);
  }
  sim_backend::register_sim_robot_io();
  sim_backend::register_sim_robot_io();  // a second registration changes nothing
  const std::vector<std::string> backends = robot_io_backends();
  CHECK(backends == std::vector<std::string>{"dvrk", "sim"});
  cfg.backend = "sim";
  cfg.sim.seed = 5;
  const std::unique_ptr<RobotIo> io = make_robot_io(cfg, shipped_config_dir());
  REQUIRE(io != nullptr);
  CHECK(io->backend() == "sim");
  CHECK(dynamic_cast<sim_backend::SimRobotIo*>(io.get()) != nullptr);
  CHECK(io->configure());
}
