// The dvrk backend against an in-test streamer that behaves as upstream's sawSocketStreamer: it
// sends state datagrams to the client's bound port from a socket of its own (an ephemeral port)
// and takes commands on that socket. Time is injected: read(now)/write(now) get explicit
// timestamps, so staleness and the servo rate are tested without sleeping; the I/O thread is
// waited for with generous wall-clock timeouts, never timed.
#include "robot_io/dvrk_robot_io.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <functional>
#include <string>

#include "control/joint_controller.h"
#include "kinematics/psm_model.h"
#include "support/shipped_config.h"
#include "udp_test_peer.h"

namespace needlepick {
namespace {

using namespace std::chrono_literals;
using crtk_json::StateKind;
using testing::UdpTestPeer;

constexpr Timestamp kT0 = 10s;
const JointPositions kQ{0.05, -0.1, 0.08, 0.2, 0.3, -0.3};

crtk_json::RobotItem measured_js(double stamp_s, double q0, bool valid = true) {
  crtk_json::JointStateItem item;
  item.kind = StateKind::kMeasured;
  item.value.position = kQ;
  item.value.position[0] = q0;
  item.value.stamp = from_seconds(stamp_s);
  item.value.valid = valid;
  return item;
}

crtk_json::RobotItem setpoint_js(double stamp_s, const JointPositions& q) {
  crtk_json::JointStateItem item;
  item.kind = StateKind::kSetpoint;
  item.value.position = q;
  item.value.stamp = from_seconds(stamp_s);
  item.value.valid = true;
  return item;
}

crtk_json::RobotItem operating_state(OperatingState state, bool homed, double stamp_s) {
  crtk_json::OperatingStateItem item;
  item.value = OperatingStateReport{state, homed, false, homed ? "HOMED" : "ENABLED"};
  if (stamp_s > 0) item.stamp = from_seconds(stamp_s);
  return item;
}

crtk_json::RobotItem local_cp(double stamp_s) {
  crtk_json::CartesianItem cp;
  cp.kind = StateKind::kMeasured;
  cp.local = true;
  cp.value.X_RK.translation() = Vector3(0.01, -0.02, -0.1);
  cp.value.stamp = from_seconds(stamp_s);
  cp.value.valid = true;
  return cp;
}

crtk_json::RobotItem jaw(StateKind kind, double stamp_s) {
  crtk_json::JawItem j;
  j.kind = kind;
  j.value = JawState{0.4, 0.0, 0.0, from_seconds(stamp_s), true};
  return j;
}

std::string encode(const crtk_json::RobotItem& item) {
  Result<std::string> d = crtk_json::encode_robot_item(item);
  REQUIRE(d.is_ok());
  return *d + "\n";  // as upstream's Json::FastWriter
}

crtk_json::CommandItem decode(const std::string& datagram) {
  Result<crtk_json::CommandItem> c = crtk_json::decode_command(datagram);
  INFO(datagram);
  REQUIRE(c.is_ok());
  return *c;
}

DvrkRobotIoConfig loopback_config(bool with_system = false) {
  DvrkRobotIoConfig cfg;
  cfg.arm_listen = "127.0.0.1:0";  // any free port; the test streams to arm_port()
  cfg.streamer_host = "127.0.0.1";
  if (with_system) cfg.system_listen = "127.0.0.1:0";
  cfg.stale_after = 50ms;
  cfg.items_grace = 200ms;
  return cfg;
}

struct Fixture {
  UdpTestPeer streamer;  // an ephemeral port, as the real streamer's unbound socket
  DvrkRobotIo client;
  Timestamp now = kT0;

  explicit Fixture(DvrkRobotIoConfig cfg = loopback_config()) : client(std::move(cfg)) {
    REQUIRE(client.configure().is_ok());
    REQUIRE(client.activate().is_ok());
    REQUIRE(client.arm_port() != 0);
  }

  void stream(const crtk_json::RobotItem& item) {
    streamer.send_to(encode(item), client.arm_port());
  }

  // Reads at `now` until `ok` holds (wall timeout 2 s).
  Status read_until(const std::function<bool()>& ok) {
    Status last = client.read(now);
    const auto deadline = std::chrono::steady_clock::now() + 2s;
    while (!ok() && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(200us);
      last = client.read(now);
    }
    REQUIRE(ok());
    return last;
  }
  Status read_until_received(std::uint64_t count) {
    return read_until([&] {
      return client.counters().messages_received + client.protocol_counters().foreign +
                 client.counters().messages_rejected >=
             count;
    });
  }

  // Every item needlepick needs, once, at robot time `t`: fresh, talking, ENABLED and homed.
  void stream_all(double t, OperatingState state = OperatingState::kEnabled, bool homed = true) {
    const std::uint64_t before = client.counters().messages_received;
    stream(operating_state(state, homed, t));
    stream(measured_js(t, 0.05));
    stream(setpoint_js(t, kQ));
    stream(local_cp(t));
    stream(jaw(StateKind::kMeasured, t));
    stream(jaw(StateKind::kSetpoint, t));
    (void)read_until_received(before + 6);
  }

  std::vector<std::string> commands() { return streamer.drain(100ms); }
};

}  // namespace

TEST_CASE("dvrk: state from an ephemeral-port streamer, commands back to that port", "[dvrk]") {
  Fixture f;
  CHECK(f.client.backend() == "dvrk");
  CHECK(f.client.state().stale);
  CHECK(f.client.read(f.now).code() == StatusCode::kStale);
  CHECK(f.client.counters().stale_transitions == 0);

  f.stream_all(1.0);
  CHECK(f.client.read(f.now).is_ok());
  const RobotState& s = f.client.state();
  CHECK_FALSE(s.stale);
  CHECK(s.link_problem.empty());
  CHECK(s.operating_state.state == OperatingState::kEnabled);
  CHECK(s.operating_state.sub_state == "HOMED");
  JointPositions expected = kQ;
  expected[0] = 0.05;
  CHECK(s.measured_js.position == expected);
  CHECK(s.setpoint_js.valid);
  CHECK(s.measured_cp.X_RK.translation().isApprox(Vector3(0.01, -0.02, -0.1)));
  CHECK(s.jaw_measured_js.position_rad == 0.4);
  CHECK(f.client.talking());

  REQUIRE(f.client.servo_jp(kQ).is_ok());
  REQUIRE(f.client.write(f.now).is_ok());
  const std::optional<std::string> d = f.streamer.receive();
  REQUIRE(d.has_value());
  // Sent from the bound socket to the streamer's own (ephemeral) port.
  CHECK(f.streamer.last_sender().port() == f.client.arm_port());
  const crtk_json::CommandItem c = decode(*d);
  const auto* servo = std::get_if<crtk_json::ServoJp>(&c);
  REQUIRE(servo != nullptr);
  CHECK(servo->goal == kQ);
}

TEST_CASE("dvrk: the first command is within one servo step of the measured joints", "[dvrk]") {
  Fixture f;
  f.stream_all(1.0);
  REQUIRE(f.client.read(f.now).is_ok());
  const PsmModel model(load_psm_kinematics(default_psm_kinematics_path(shipped_config_dir())));
  control::JointControlConfig jcfg;
  control::JointController joints(model, jcfg);
  control::JointTarget far;
  far.q = kQ;
  far.q[0] += 0.5;
  far.q[2] += 0.05;
  far.stamp = f.now;
  far.reach_by = f.now + 100ms;
  far.seq = 1;
  joints.set_target(far);
  f.now += 1ms;
  (void)f.client.read(f.now);
  joints.step(f.now, f.client.state(), f.client);
  REQUIRE(f.client.write(f.now).is_ok());
  const std::optional<std::string> d = f.streamer.receive();
  REQUIRE(d.has_value());
  const crtk_json::CommandItem c = decode(*d);
  const auto* servo = std::get_if<crtk_json::ServoJp>(&c);
  REQUIRE(servo != nullptr);
  const JointPositions& measured = f.client.state().measured_js.position;
  for (int i = 0; i < kPsmJointCount; ++i) {
    INFO("joint " << i);
    const double step = jcfg.max_velocity[static_cast<std::size_t>(i)] * 0.001;
    CHECK(std::abs(servo->goal[i] - measured[i]) <= step + 1e-12);
  }
}

TEST_CASE("dvrk: no command of any kind before a valid measured_js and a known state", "[dvrk]") {
  Fixture f;
  SECTION("nothing heard: hold and state commands are refused, nothing is sent") {
    CHECK(f.client.hold().code() == StatusCode::kUnavailable);
    CHECK_FALSE(f.client.servo_jp(kQ).is_ok());
    CHECK(f.client.write(f.now).is_ok());
    CHECK(f.commands().empty());
  }
  SECTION("an operating state alone is not enough") {
    f.stream(operating_state(OperatingState::kEnabled, true, 1.0));
    (void)f.read_until_received(1);
    CHECK_FALSE(f.client.talking());
    CHECK_FALSE(f.client.hold().is_ok());
    CHECK(f.client.write(f.now).is_ok());
    CHECK(f.commands().empty());
  }
  SECTION("measured_js with Valid false") {
    f.stream(operating_state(OperatingState::kEnabled, true, 1.0));
    f.stream(measured_js(1.0, 0.0, false));
    (void)f.read_until_received(2);
    CHECK_FALSE(f.client.talking());
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("not valid"));
    CHECK_FALSE(f.client.servo_jp(kQ).is_ok());
    CHECK(f.commands().empty());
  }
  SECTION("measured_js without any operating state") {
    f.stream(measured_js(1.0, 0.0));
    (void)f.read_until_received(1);
    CHECK_FALSE(f.client.talking());
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("operating_state"));
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("read-commands"));
    CHECK(f.client.hold().code() == StatusCode::kUnavailable);
    CHECK(f.commands().empty());
  }
}

TEST_CASE("dvrk: UNDEFINED, snake-like and unknown tools are not ready, with a reason", "[dvrk]") {
  Fixture f;
  SECTION("UNDEFINED") {
    f.stream_all(1.0, OperatingState::kUndefined, false);
    CHECK(f.client.read(f.now).code() == StatusCode::kFailedPrecondition);
    CHECK(f.client.state().operating_state.state == OperatingState::kUndefined);
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("UNDEFINED"));
    CHECK_FALSE(f.client.talking());
  }
  SECTION("an 8-joint tool") {
    f.stream_all(1.0);
    f.streamer.send_to(
        R"({"measured_js":{"Name":["yaw","pitch","insertion","roll","a","b","c","d"],)"
        R"("Position":[0,0,0.1,0,0,0,0,0],"Velocity":null,"Effort":null,"Timestamp":2.0,)"
        R"("Valid":true,"AutomaticTimestamp":true}})"
        "\n",
        f.client.arm_port());
    (void)f.read_until([&] { return !f.client.state().link_problem.empty(); });
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("8 joints"));
    CHECK_FALSE(f.client.talking());
    CHECK(f.client.servo_jp(kQ).code() == StatusCode::kFailedPrecondition);
  }
  SECTION("the 7 controller joints before the tool is engaged") {
    f.stream_all(1.0);
    f.streamer.send_to(
        R"({"measured_js":{"Name":["yaw","pitch","insertion","disc_1","disc_2","disc_3",)"
        R"("disc_4"],"Position":[0,0,0.1,0,0,0,0],"Timestamp":2.0,"Valid":true}})",
        f.client.arm_port());
    (void)f.read_until([&] { return !f.client.state().link_problem.empty(); });
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("7 joints"));
  }
  SECTION("six joints with other names") {
    f.stream_all(1.0);
    f.streamer.send_to(R"({"measured_js":{"Name":["j1","j2","j3","j4","j5","j6"],)"
                       R"("Position":[0,0,0.1,0,0,0],"Timestamp":2.0,"Valid":true}})",
                       f.client.arm_port());
    (void)f.read_until([&] { return !f.client.state().link_problem.empty(); });
    CHECK_THAT(f.client.state().link_problem, Catch::Contains("unknown tool"));
  }
}

TEST_CASE("dvrk: a streamer that lacks needed items is named with what to add", "[dvrk]") {
  Fixture f;
  // Upstream's PSM1 example: measured_js, jaw/measured_js, setpoint_cp, jaw/setpoint_js; the
  // operating state as an event only (here: sent once, before we listened).
  crtk_json::CartesianItem setpoint_cp;
  setpoint_cp.kind = StateKind::kSetpoint;
  setpoint_cp.local = false;
  setpoint_cp.value.valid = true;
  setpoint_cp.value.stamp = 1s;
  f.stream(measured_js(1.0, 0.0));
  f.stream(jaw(StateKind::kMeasured, 1.0));
  f.stream(setpoint_cp);
  f.stream(jaw(StateKind::kSetpoint, 1.0));
  (void)f.read_until_received(4);
  CHECK_FALSE(f.client.talking());
  f.now += 300ms;  // past items_grace
  (void)f.client.read(f.now);
  const std::string& p = f.client.state().link_problem;
  CHECK_THAT(p, Catch::Contains("does not send setpoint_js, local/measured_cp, operating_state"));
  CHECK_THAT(p, Catch::Contains(R"({"name": "setpoint_js", "type": "prmStateJoint"})"));
  CHECK(f.client.write(f.now).is_ok());
  CHECK(f.commands().empty());
}

TEST_CASE("dvrk: operating_state as an event on change or as a read command", "[dvrk]") {
  Fixture f;
  SECTION("an event without a timestamp, once") {
    f.stream(operating_state(OperatingState::kDisabled, false, 0.0));
    f.stream(measured_js(1.0, 0.0));
    (void)f.read_until_received(2);
    CHECK(f.client.talking());
    CHECK(f.client.state().operating_state.state == OperatingState::kDisabled);
    f.stream(operating_state(OperatingState::kEnabled, false, 0.0));
    (void)f.read_until(
        [&] { return f.client.state().operating_state.state == OperatingState::kEnabled; });
    CHECK(f.client.protocol_counters().operating_state_repeats == 0);
  }
  SECTION("a read command repeats every period, and a reordered older one is ignored") {
    f.stream(operating_state(OperatingState::kEnabled, true, 2.0));
    f.stream(operating_state(OperatingState::kEnabled, true, 2.01));
    f.stream(operating_state(OperatingState::kDisabled, false, 1.99));
    (void)f.read_until_received(3);
    CHECK(f.client.state().operating_state.state == OperatingState::kEnabled);
    CHECK(f.client.counters().out_of_order == 1);
    CHECK(f.client.protocol_counters().operating_state_repeats >= 1);
  }
}

TEST_CASE("dvrk: a silent robot goes stale after stale_after on the caller's clock", "[dvrk]") {
  Fixture f;
  f.stream_all(1.0);
  REQUIRE(f.client.read(f.now).is_ok());
  f.now += 40ms;
  CHECK(f.client.read(f.now).is_ok());
  f.now += 20ms;  // 60 ms of silence > 50 ms
  CHECK(f.client.read(f.now).code() == StatusCode::kStale);
  CHECK(f.client.state().stale);
  CHECK(f.client.counters().stale_transitions == 1);
  CHECK(f.client.servo_jp(kQ).code() == StatusCode::kStale);
  SECTION("a duplicate of old state does not refresh it") {
    f.stream(measured_js(1.0, 0.05));
    (void)f.read_until([&] { return f.client.counters().duplicates >= 1; });
    CHECK(f.client.state().stale);
  }
  SECTION("new state does") {
    f.stream(measured_js(1.1, 0.06));
    (void)f.read_until([&] { return !f.client.state().stale; });
    CHECK(f.client.state().measured_js.position[0] == 0.06);
  }
}

TEST_CASE("dvrk: reordered and duplicated datagrams never move state backwards", "[dvrk]") {
  Fixture f;
  f.stream_all(1.0);
  f.stream(measured_js(3.0, 0.3));
  f.stream(measured_js(2.0, 0.2));  // late
  f.stream(measured_js(3.0, 0.3));  // duplicate
  (void)f.read_until(
      [&] { return f.client.counters().out_of_order >= 1 && f.client.counters().duplicates >= 1; });
  CHECK(f.client.state().measured_js.position[0] == 0.3);
  SECTION("kinds are ordered independently") {
    f.stream(setpoint_js(2.5, kQ));
    (void)f.read_until([&] { return f.client.state().setpoint_js.stamp == from_seconds(2.5); });
  }
}

TEST_CASE("dvrk: malformed datagrams and other hosts are dropped and change nothing", "[dvrk]") {
  Fixture f;
  f.stream_all(1.0);
  const RobotState before = f.client.state();
  for (const char* garbage :
       {"", "{", "[1,2]", R"({"measured_js":{"Position":[1,2,3]}})",
        R"({"measured_js":{"Position":[0,0,0,0,0,"x"],"Timestamp":5,"Valid":true}})",
        R"({"operating_state":{"State":"MAYBE","IsHomed":true,"IsBusy":false}})"}) {
    f.streamer.send_to(garbage, f.client.arm_port());
  }
  (void)f.read_until([&] { return f.client.counters().messages_rejected >= 6; });
  UdpTestPeer stranger("127.0.0.2", 0);  // loopback, but another host address
  stranger.send_to(encode(measured_js(9.0, 0.9)), f.client.arm_port());
  (void)f.read_until([&] { return f.client.protocol_counters().foreign >= 1; });
  CHECK(f.client.state().measured_js.position == before.measured_js.position);
  CHECK_FALSE(f.client.last_rejection().empty());
  // Commands still go to the streamer, never to the stranger.
  REQUIRE(f.client.hold().is_ok());
  REQUIRE(f.client.write(f.now).is_ok());
  CHECK(f.streamer.receive().has_value());
  CHECK_FALSE(stranger.receive(100ms).has_value());
}

TEST_CASE("dvrk: servo_jp goes out at servo_rate_hz, hold at once", "[dvrk]") {
  DvrkRobotIoConfig cfg = loopback_config();
  cfg.servo_rate_hz = 100.0;
  cfg.stale_after = 10s;  // the fake time below runs without new state
  Fixture f(cfg);
  f.stream_all(1.0);
  REQUIRE(f.client.read(f.now).is_ok());
  // 100 ms of a 1 kHz control loop: 10 servo_jp, each with the newest goal.
  for (int tick = 0; tick < 100; ++tick) {
    f.now += 1ms;
    (void)f.client.read(f.now);
    JointPositions q = kQ;
    q[0] += 1e-4 * tick;
    REQUIRE(f.client.servo_jp(q).is_ok());
    REQUIRE(f.client.write(f.now).is_ok());
  }
  const std::vector<std::string> sent = f.commands();
  CHECK(f.client.servo_sent() == 10);
  CHECK(sent.size() == 10);
  REQUIRE_FALSE(sent.empty());
  const crtk_json::CommandItem last = decode(sent.back());
  const auto* servo = std::get_if<crtk_json::ServoJp>(&last);
  REQUIRE(servo != nullptr);
  CHECK(servo->goal[0] == Approx(kQ[0] + 1e-4 * 90));  // the goal of the sending tick
  REQUIRE(f.client.hold().is_ok());
  f.now += 1ms;
  REQUIRE(f.client.write(f.now).is_ok());
  const std::optional<std::string> hold = f.streamer.receive();
  REQUIRE(hold.has_value());
  CHECK(std::holds_alternative<crtk_json::Hold>(decode(*hold)));
}

TEST_CASE("dvrk: power and homing only through the system streamer", "[dvrk]") {
  SECTION("without one, refused with what the operator does instead") {
    Fixture f;
    f.stream_all(1.0, OperatingState::kDisabled, false);
    const Status s = f.client.state_command(StateCommand::kEnable);
    CHECK(s.code() == StatusCode::kFailedPrecondition);
    CHECK_THAT(s.message(), Catch::Contains("dVRK console"));
    CHECK_FALSE(f.client.state_command_supported(StateCommand::kHome).is_ok());
    CHECK(f.client.write(f.now).is_ok());
    CHECK(f.commands().empty());
  }
  SECTION("with one, enable/home/disable become power_on/home/power_off") {
    Fixture f(loopback_config(true));
    REQUIRE(f.client.system_port() != 0);
    UdpTestPeer system;
    system.send_to("{\"calibration_mode\":null}\n", f.client.system_port());
    f.stream_all(1.0, OperatingState::kDisabled, false);
    (void)f.read_until([&] { return f.client.protocol_counters().system_received >= 1; });
    REQUIRE(f.client.state_command(StateCommand::kEnable).is_ok());
    REQUIRE(f.client.state_command(StateCommand::kHome).is_ok());
    REQUIRE(f.client.write(f.now).is_ok());
    const std::vector<std::string> got = system.drain(100ms);
    REQUIRE(got.size() == 2);
    CHECK(got[0] == R"({"power_on":""})");
    CHECK(got[1] == R"({"home":""})");
    CHECK(f.commands().empty());  // nothing went to the arm streamer
    REQUIRE(f.client.state_command(StateCommand::kDisable).is_ok());
    REQUIRE(f.client.write(f.now).is_ok());
    const std::optional<std::string> off = system.receive();
    REQUIRE(off.has_value());
    CHECK(*off == R"({"power_off":""})");
  }
  SECTION("unhome, pause and resume are never available") {
    Fixture f(loopback_config(true));
    CHECK(f.client.state_command(StateCommand::kPause).code() == StatusCode::kFailedPrecondition);
    CHECK(f.client.state_command(StateCommand::kUnhome).code() == StatusCode::kFailedPrecondition);
  }
}

TEST_CASE("dvrk: deactivate holds a talking arm, configure names bad settings", "[dvrk]") {
  {
    Fixture f;
    f.stream_all(1.0);
    REQUIRE(f.client.read(f.now).is_ok());
    REQUIRE(f.client.deactivate().is_ok());
    const std::optional<std::string> d = f.streamer.receive();
    REQUIRE(d.has_value());
    CHECK(std::holds_alternative<crtk_json::Hold>(decode(*d)));
    CHECK(f.client.read(f.now).code() == StatusCode::kUnavailable);
  }
  DvrkRobotIoConfig cfg = loopback_config();
  cfg.arm_listen = "127.0.0.1";
  Status s = DvrkRobotIo(cfg).configure();
  CHECK(s.code() == StatusCode::kInvalidArgument);
  CHECK_THAT(s.message(), Catch::Contains("arm_listen"));
  const UdpTestPeer taken;
  cfg.arm_listen = "127.0.0.1:" + std::to_string(taken.port());
  s = DvrkRobotIo(cfg).configure();
  CHECK_FALSE(s.is_ok());
  CHECK_THAT(s.message(), Catch::Contains("binding dvrk.arm_listen"));
  std::unique_ptr<RobotIo> io = make_dvrk_robot_io(loopback_config());
  CHECK(io->backend() == "dvrk");
}

}  // namespace needlepick

namespace needlepick {

TEST_CASE("dvrk: a cold arm (never powered) is heard, not stale, and can be powered on", "[dvrk]") {
  Fixture f(loopback_config(true));
  UdpTestPeer system;
  // Before the system streamer is heard, a state command is refused, not dropped.
  f.stream(operating_state(OperatingState::kDisabled, false, 0.0));
  (void)f.read_until_received(1);
  const Status early = f.client.state_command(StateCommand::kEnable);
  CHECK(early.code() == StatusCode::kUnavailable);
  CHECK_THAT(early.message(), Catch::Contains("system streamer has not been heard"));
  // What a dVRK streams for an arm never powered since it started: null vectors, the same stamp
  // every period; and the system streamer's heartbeat.
  const std::string cold_js =
      R"({"measured_js":{"AutomaticTimestamp":true,"Effort":null,"Name":null,"Position":null,)"
      R"("Timestamp":0,"Valid":false,"Velocity":null}})"
      "\n";
  for (int period = 0; period < 3; ++period) {
    f.streamer.send_to(cold_js, f.client.arm_port());
    system.send_to("{\"calibration_mode\":null}\n", f.client.system_port());
    f.now += 10ms;
    (void)f.read_until([&] {
      return f.client.protocol_counters().system_received >= static_cast<std::uint64_t>(period + 1);
    });
  }
  (void)f.read_until([&] { return f.client.counters().messages_received >= 4; });
  CHECK_FALSE(f.client.state().stale);  // a DISABLED arm repeating itself is alive
  CHECK_THAT(f.client.state().link_problem, Catch::Contains("not valid yet"));
  CHECK_THAT(f.client.state().link_problem, Catch::Contains("not powered"));
  CHECK_FALSE(f.client.talking());
  CHECK_FALSE(f.client.hold().is_ok());  // nothing to the arm
  REQUIRE(f.client.state_command(StateCommand::kEnable).is_ok());
  REQUIRE(f.client.write(f.now).is_ok());
  const std::optional<std::string> on = system.receive();
  REQUIRE(on.has_value());
  CHECK(*on == R"({"power_on":""})");
  CHECK(f.commands().empty());
}

TEST_CASE("dvrk: an ENABLED arm whose joints stop advancing is stale", "[dvrk]") {
  Fixture f;
  f.stream_all(1.0);
  REQUIRE(f.client.read(f.now).is_ok());
  // The same measured_js again and again (the streamer alive, the arm's clock stopped).
  for (int i = 0; i < 8; ++i) {
    f.now += 10ms;
    f.stream(measured_js(1.0, 0.05));
    (void)f.read_until(
        [&] { return f.client.counters().duplicates >= static_cast<std::uint64_t>(i + 1); });
  }
  CHECK(f.client.state().stale);
  CHECK(f.client.servo_jp(kQ).code() == StatusCode::kStale);
}

TEST_CASE("dvrk: hold also drops a pending jaw setpoint", "[dvrk]") {
  DvrkRobotIoConfig cfg = loopback_config();
  cfg.stale_after = 10s;
  Fixture f(cfg);
  f.stream_all(1.0);
  REQUIRE(f.client.read(f.now).is_ok());
  REQUIRE(f.client.jaw_servo_jp(0.3).is_ok());
  REQUIRE(f.client.hold().is_ok());
  REQUIRE(f.client.write(f.now).is_ok());
  const std::vector<std::string> sent = f.commands();
  REQUIRE(sent.size() == 1);
  CHECK(std::holds_alternative<crtk_json::Hold>(decode(sent[0])));
}

}  // namespace needlepick
