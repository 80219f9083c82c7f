// The dvrk backend against an in-test fake sawSocketStreamer on 127.0.0.1. Time is injected:
// read(now)/write(now) get explicit timestamps, so staleness is tested without sleeping.
#include "robot_io/dvrk_robot_io.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <functional>
#include <string>

#include "udp_test_peer.h"

namespace needlepick {
namespace {

using namespace std::chrono_literals;
using crtk_json::StateKind;
using testing::UdpTestPeer;

constexpr Timestamp kT0 = 10s;

crtk_json::RobotItem measured_js(double stamp_s, double q0) {
  crtk_json::JointStateItem item;
  item.kind = StateKind::kMeasured;
  item.value.position = JointPositions{q0, -0.1, 0.08, 0.2, 0.3, -0.3};
  item.value.stamp = from_seconds(stamp_s);
  item.value.valid = true;
  return item;
}

crtk_json::RobotItem operating_state(OperatingState state, bool homed, double stamp_s) {
  crtk_json::OperatingStateItem item;
  item.value = OperatingStateReport{state, homed, false, ""};
  item.stamp = from_seconds(stamp_s);
  return item;
}

std::string encode(const crtk_json::RobotItem& item) {
  Result<std::string> d = crtk_json::encode_robot_item(item);
  REQUIRE(d.is_ok());
  return *d;
}

crtk_json::CommandItem decode(const std::optional<std::string>& datagram) {
  REQUIRE(datagram.has_value());
  Result<crtk_json::CommandItem> c = crtk_json::decode_command(*datagram);
  INFO(*datagram);
  REQUIRE(c.is_ok());
  return *c;
}

struct Fixture {
  UdpTestPeer robot;  // plays sawSocketStreamer
  DvrkRobotIo client;

  static DvrkRobotIoConfig config_for(std::uint16_t port) {
    DvrkRobotIoConfig cfg;
    cfg.host = "127.0.0.1";
    cfg.port = port;
    cfg.stale_after = 50ms;
    return cfg;
  }

  Fixture() : client(config_for(robot.port())) {}

  void start() {
    REQUIRE(client.configure().is_ok());
    REQUIRE(client.activate().is_ok());
    const std::optional<std::string> hello = robot.receive();
    REQUIRE(hello.has_value());
    CHECK(*hello == R"({"hold":""})");
    CHECK(robot.last_sender().port() == client.local_port());
  }

  void stream(const crtk_json::RobotItem& item) { robot.reply(encode(item)); }

  // Reads at `now` until the client has seen `count` datagrams in total (wall timeout 2 s).
  Status read_until_received(Timestamp now, std::uint64_t count) {
    Status last = client.read(now);
    const auto deadline = std::chrono::steady_clock::now() + 2s;
    while (client.counters().messages_received + client.protocol_counters().foreign < count &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(200us);
      last = client.read(now);
    }
    REQUIRE(client.counters().messages_received + client.protocol_counters().foreign >= count);
    return last;
  }

  // Enabled, homed and fresh at kT0.
  void start_enabled() {
    start();
    stream(operating_state(OperatingState::kEnabled, true, 1.0));
    stream(measured_js(1.0, 0.0));
    REQUIRE(read_until_received(kT0, 2).is_ok());
  }
};

}  // namespace

TEST_CASE("dvrk: registers on activate and applies streamed state", "[dvrk]") {
  Fixture f;
  CHECK(f.client.backend() == "dvrk");
  f.start();
  CHECK(f.client.state().stale);

  SECTION("before any state, read reports stale without counting a transition") {
    const Status s = f.client.read(kT0);
    CHECK(s.code() == StatusCode::kStale);
    CHECK(f.client.counters().stale_transitions == 0);
  }

  SECTION("every item kind lands in state()") {
    crtk_json::CartesianItem cp;
    cp.kind = StateKind::kSetpoint;
    cp.value.X_RK.translation() = Vector3(0.01, -0.02, -0.1);
    cp.value.stamp = 2s;
    cp.value.valid = true;
    crtk_json::JawItem jaw;
    jaw.value = JawState{0.4, 0.1, 0.01, 2s, true};
    crtk_json::JointStateItem setpoint;
    setpoint.kind = StateKind::kSetpoint;
    setpoint.value.position = JointPositions{0.5, 0.4, 0.1, 0, 0, 0};
    setpoint.value.stamp = 2s;
    setpoint.value.valid = true;

    f.stream(measured_js(2.0, 0.25));
    f.stream(setpoint);
    f.stream(cp);
    f.stream(jaw);
    f.stream(operating_state(OperatingState::kEnabled, true, 2.0));
    REQUIRE(f.read_until_received(kT0, 5).is_ok());

    const RobotState& s = f.client.state();
    CHECK_FALSE(s.stale);
    CHECK(s.last_update == kT0);
    CHECK(s.measured_js.position[0] == 0.25);
    CHECK(s.measured_js.stamp == 2s);
    CHECK(s.measured_js.valid);
    CHECK(s.setpoint_js.position == setpoint.value.position);
    CHECK(s.setpoint_cp.X_RK.translation() == cp.value.X_RK.translation());
    CHECK(s.jaw_measured_js.position_rad == 0.4);
    CHECK(s.operating_state.state == OperatingState::kEnabled);
    CHECK(s.operating_state.is_homed);
    CHECK(s.seq >= 1);
    CHECK(f.client.counters().messages_received == 5);
    CHECK(f.client.counters().messages_rejected == 0);
  }
}

TEST_CASE("dvrk: a silent robot goes stale after stale_after on the caller's clock", "[dvrk]") {
  Fixture f;
  f.start();
  f.stream(measured_js(1.0, 0.1));
  REQUIRE(f.read_until_received(kT0, 1).is_ok());
  CHECK_FALSE(f.client.state().stale);

  CHECK(f.client.read(kT0 + 40ms).is_ok());
  CHECK(f.client.read(kT0 + 50ms).is_ok());  // exactly the limit is still fresh
  const Status late = f.client.read(kT0 + 51ms);
  CHECK(late.code() == StatusCode::kStale);
  CHECK(f.client.state().stale);
  CHECK(f.client.counters().stale_transitions == 1);
  CHECK(f.client.read(kT0 + 200ms).code() == StatusCode::kStale);
  CHECK(f.client.counters().stale_transitions == 1);  // one transition, however long

  // The robot speaks again: fresh, and a second silence is a second transition.
  f.stream(measured_js(1.2, 0.1));
  CHECK(f.read_until_received(kT0 + 300ms, 2).is_ok());
  CHECK_FALSE(f.client.state().stale);
  CHECK(f.client.state().last_update == kT0 + 300ms);
  CHECK(f.client.read(kT0 + 351ms).code() == StatusCode::kStale);
  CHECK(f.client.counters().stale_transitions == 2);

  SECTION("a duplicate of old state does not refresh a stale robot") {
    f.stream(measured_js(1.2, 0.1));
    CHECK(f.read_until_received(kT0 + 360ms, 3).code() == StatusCode::kStale);
    CHECK(f.client.counters().duplicates == 1);
  }
}

TEST_CASE("dvrk: reordered and duplicated datagrams never move state backwards", "[dvrk]") {
  Fixture f;
  f.start();
  f.stream(measured_js(2.0, 0.2));
  f.stream(measured_js(1.5, 0.15));  // overtaken on the way
  f.stream(measured_js(2.0, 0.2));   // duplicated
  f.stream(operating_state(OperatingState::kEnabled, true, 2.0));
  f.stream(operating_state(OperatingState::kDisabled, false, 1.0));  // an older event, late
  REQUIRE(f.read_until_received(kT0, 5).is_ok());

  const RobotState& s = f.client.state();
  CHECK(s.measured_js.stamp == 2s);
  CHECK(s.measured_js.position[0] == 0.2);
  CHECK(s.operating_state.state == OperatingState::kEnabled);
  CHECK(f.client.counters().out_of_order == 2);
  CHECK(f.client.counters().duplicates == 1);
  CHECK(f.client.counters().messages_rejected == 0);

  SECTION("kinds are ordered independently") {
    crtk_json::JointStateItem setpoint;
    setpoint.kind = StateKind::kSetpoint;
    setpoint.value.stamp = 1s;  // older than measured_js, but the first setpoint_js
    setpoint.value.position[0] = 0.7;
    f.stream(setpoint);
    REQUIRE(f.read_until_received(kT0 + 1ms, 6).is_ok());
    CHECK(f.client.state().setpoint_js.position[0] == 0.7);
  }
  SECTION("an operating_state without timestamp is applied as it comes") {
    crtk_json::OperatingStateItem event;
    event.value.state = OperatingState::kFault;
    event.value.sub_state = "watchdog";
    f.stream(event);
    REQUIRE(f.read_until_received(kT0 + 1ms, 6).is_ok());
    CHECK(f.client.state().operating_state.state == OperatingState::kFault);
    CHECK(f.client.state().operating_state.sub_state == "watchdog");
  }
}

TEST_CASE("dvrk: robot timestamps may restart after a long silence", "[dvrk]") {
  Fixture f;
  f.start();
  f.stream(measured_js(500.0, 0.5));
  REQUIRE(f.read_until_received(kT0, 1).is_ok());

  // Within the silence window an older stamp is reordering, not a restart.
  f.stream(measured_js(1.0, 0.01));
  CHECK(f.read_until_received(kT0 + 500ms, 2).code() == StatusCode::kStale);
  CHECK(f.client.state().measured_js.position[0] == 0.5);

  // After kOrderingResetSilence the dVRK may have restarted with its clock at zero.
  f.stream(measured_js(2.0, 0.02));
  CHECK(f.read_until_received(kT0 + DvrkRobotIo::kOrderingResetSilence + 1ms, 3).is_ok());
  CHECK(f.client.state().measured_js.position[0] == 0.02);
  CHECK_FALSE(f.client.state().stale);
}

TEST_CASE("dvrk: malformed and foreign datagrams are rejected and change nothing", "[dvrk]") {
  Fixture f;
  f.start_enabled();
  const RobotState before = f.client.state();

  f.robot.reply("not json");
  f.robot.reply(R"({"measured_js":{"Position":[1,2,3],"Timestamp":5,"Valid":true}})");
  f.robot.reply(R"({"measured_js":{"Position":[1,1e999,1,1,1,1],"Timestamp":5,"Valid":true}})");
  f.robot.reply(std::string(2000, '['));
  f.robot.reply(R"({"measured_cp":{"Position":{"Rotation":[[2,0,0],[0,1,0],[0,0,1]],)"
                R"("Translation":[0,0,0]},"Timestamp":5,"Valid":true}})");
  std::string padded = encode(measured_js(5.0, 0.9));
  padded.insert(1, 1100, ' ');  // valid JSON, but too long for sawSocketStreamer
  f.robot.reply(padded);
  UdpTestPeer stranger;
  stranger.send_to(encode(measured_js(6.0, 0.9)), f.client.local_port());

  const Status s = f.read_until_received(kT0 + 10ms, 2 + 7);
  CHECK(s.is_ok());  // still fresh from the last good state
  CHECK(f.client.counters().messages_rejected == 7);
  CHECK(f.client.protocol_counters().foreign == 1);
  CHECK_FALSE(f.client.last_rejection().empty());
  const RobotState& after = f.client.state();
  CHECK(after.measured_js.position == before.measured_js.position);
  CHECK(after.measured_js.stamp == before.measured_js.stamp);
  CHECK(after.measured_cp.X_RK.matrix() == before.measured_cp.X_RK.matrix());
  CHECK(after.seq == before.seq);
}

TEST_CASE("dvrk: latched commands are sent well-formed by write", "[dvrk]") {
  Fixture f;
  f.start_enabled();
  const Timestamp now = kT0 + 1ms;
  REQUIRE(f.client.read(now).is_ok());

  SECTION("state commands keep their order, then motion, then jaw") {
    const JointPositions q{0.1, -0.2, 0.09, 0.3, -0.4, 0.5};
    REQUIRE(f.client.state_command(StateCommand::kEnable).is_ok());
    REQUIRE(f.client.state_command(StateCommand::kHome).is_ok());
    REQUIRE(f.client.move_jp(JointPositions{}).is_ok());
    REQUIRE(f.client.servo_jp(q).is_ok());  // replaces the unsent move_jp
    REQUIRE(f.client.jaw_servo_jp(0.35).is_ok());
    REQUIRE(f.client.write(now).is_ok());

    const auto c1 = decode(f.robot.receive());
    const auto c2 = decode(f.robot.receive());
    const auto c3 = decode(f.robot.receive());
    const auto c4 = decode(f.robot.receive());
    REQUIRE(std::holds_alternative<crtk_json::StateCommandItem>(c1));
    CHECK(std::get<crtk_json::StateCommandItem>(c1).command == StateCommand::kEnable);
    REQUIRE(std::holds_alternative<crtk_json::StateCommandItem>(c2));
    CHECK(std::get<crtk_json::StateCommandItem>(c2).command == StateCommand::kHome);
    REQUIRE(std::holds_alternative<crtk_json::ServoJp>(c3));
    CHECK(std::get<crtk_json::ServoJp>(c3).goal == q);
    REQUIRE(std::holds_alternative<crtk_json::JawServoJp>(c4));
    CHECK(std::get<crtk_json::JawServoJp>(c4).goal_rad == 0.35);
    CHECK(f.client.counters().commands_sent == 1 + 4);  // with the registration

    // Sent once: a second write has nothing to send.
    REQUIRE(f.client.write(now + 1ms).is_ok());
    CHECK_FALSE(f.robot.receive(50ms).has_value());
  }
  SECTION("hold and move_jp") {
    REQUIRE(f.client.move_jp(JointPositions{0, 0, 0.1, 0, 0, 0}).is_ok());
    REQUIRE(f.client.write(now).is_ok());
    const auto move = decode(f.robot.receive());
    REQUIRE(std::holds_alternative<crtk_json::MoveJp>(move));
    CHECK(std::get<crtk_json::MoveJp>(move).goal[2] == 0.1);
    REQUIRE(f.client.hold().is_ok());
    REQUIRE(f.client.write(now).is_ok());
    CHECK(std::holds_alternative<crtk_json::Hold>(decode(f.robot.receive())));
  }
  SECTION("the state command queue is bounded") {
    for (std::size_t i = 0; i < DvrkRobotIo::kMaxQueuedStateCommands; ++i) {
      REQUIRE(f.client.state_command(StateCommand::kEnable).is_ok());
    }
    CHECK_FALSE(f.client.state_command(StateCommand::kHome).is_ok());
  }
}

TEST_CASE("dvrk: motion commands need a fresh, enabled and homed robot", "[dvrk]") {
  Fixture f;
  f.start();
  const JointPositions q{0, 0, 0.1, 0, 0, 0};

  SECTION("stale") {
    CHECK(f.client.servo_jp(q).code() == StatusCode::kStale);
    CHECK(f.client.move_jp(q).code() == StatusCode::kStale);
    CHECK(f.client.jaw_servo_jp(0.1).code() == StatusCode::kStale);
    CHECK(f.client.hold().is_ok());  // stopping is always allowed
  }
  SECTION("not homed, or in FAULT") {
    f.stream(measured_js(1.0, 0.0));
    f.stream(operating_state(OperatingState::kEnabled, false, 1.0));
    REQUIRE(f.read_until_received(kT0, 2).is_ok());
    const Status not_homed = f.client.servo_jp(q);
    CHECK(not_homed.code() == StatusCode::kFault);  // the code the sim backend gives
    CHECK_THAT(not_homed.message(), Catch::Matchers::Contains("not enabled and homed"));
    f.stream(operating_state(OperatingState::kFault, false, 1.1));
    REQUIRE(f.read_until_received(kT0, 3).is_ok());
    const Status fault = f.client.servo_jp(q);
    CHECK(fault.code() == StatusCode::kFault);
    CHECK_THAT(fault.message(), Catch::Matchers::Contains("in FAULT"));
  }
  SECTION("non-finite input is refused and nothing is latched") {
    f.stream(measured_js(1.0, 0.0));
    f.stream(operating_state(OperatingState::kEnabled, true, 1.0));
    REQUIRE(f.read_until_received(kT0, 2).is_ok());
    JointPositions bad = q;
    bad[4] = std::nan("");
    CHECK(f.client.servo_jp(bad).code() == StatusCode::kInvalidArgument);
    CHECK(f.client.move_jp(bad).code() == StatusCode::kInvalidArgument);
    CHECK(f.client.jaw_servo_jp(INFINITY).code() == StatusCode::kInvalidArgument);
    REQUIRE(f.client.write(kT0).is_ok());
    CHECK_FALSE(f.robot.receive(50ms).has_value());
  }
}

TEST_CASE("dvrk: lifecycle, re-registration while silent, hold on deactivate", "[dvrk]") {
  Fixture f;
  CHECK(f.client.read(kT0).code() == StatusCode::kUnavailable);
  CHECK(f.client.write(kT0).code() == StatusCode::kUnavailable);
  CHECK(f.client.activate().code() == StatusCode::kUnavailable);
  f.start();

  // The first write follows the registration of activate(): nothing new to say yet.
  REQUIRE(f.client.write(kT0).is_ok());
  CHECK_FALSE(f.robot.receive(30ms).has_value());
  REQUIRE(f.client.write(kT0 + 99ms).is_ok());
  CHECK_FALSE(f.robot.receive(30ms).has_value());
  // Still silent 100 ms later: say hello again (a restarted streamer has forgotten us).
  REQUIRE(f.client.write(kT0 + 100ms).is_ok());
  CHECK(std::holds_alternative<crtk_json::Hold>(decode(f.robot.receive())));
  CHECK(f.client.protocol_counters().registrations == 2);

  // Once the robot streams, no more registrations.
  f.stream(measured_js(1.0, 0.0));
  REQUIRE(f.read_until_received(kT0 + 300ms, 1).is_ok());
  REQUIRE(f.client.write(kT0 + 300ms).is_ok());
  CHECK_FALSE(f.robot.receive(30ms).has_value());

  REQUIRE(f.client.deactivate().is_ok());
  CHECK(std::holds_alternative<crtk_json::Hold>(decode(f.robot.receive())));
  CHECK(f.client.read(kT0 + 301ms).code() == StatusCode::kUnavailable);
  CHECK(f.client.servo_jp(JointPositions{}).code() == StatusCode::kUnavailable);
}

TEST_CASE("dvrk: configure validates its settings and names socket errors", "[dvrk]") {
  DvrkRobotIoConfig cfg;
  cfg.port = 0;
  CHECK(DvrkRobotIo(cfg).configure().code() == StatusCode::kInvalidArgument);
  cfg.port = 48051;
  cfg.stale_after = Duration::zero();
  CHECK(DvrkRobotIo(cfg).configure().code() == StatusCode::kInvalidArgument);

  // A local port already in use.
  UdpTestPeer taken;
  cfg = DvrkRobotIoConfig{};
  cfg.local_port = taken.port();
  const Status s = DvrkRobotIo(cfg).configure();
  CHECK(s.code() == StatusCode::kUnavailable);
  CHECK_THAT(s.message(), Catch::Matchers::Contains("binding UDP port"));

  std::unique_ptr<RobotIo> io = make_dvrk_robot_io(DvrkRobotIoConfig{});
  CHECK(io->backend() == "dvrk");
}

}  // namespace needlepick
