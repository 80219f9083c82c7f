// The sawSocketStreamer emulation of firmware_sim, in process, against upstream's behaviour: it
// reads upstream's config format, sends only the configured read commands to the configured
// destination from an unbound socket, forwards operating_state events on change only, executes
// commands from whoever sends on that socket (bursts, void payloads, state_command ignored),
// re-targets to the last sender, serves the system streamer's power_on/home/power_off, injects
// faults repeatably; and the dvrk client drives the real simulated arm through it.
#include "firmware_sim/streamer/udp_streamer.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <functional>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "firmware_sim/backend/sim_robot_io.h"
#include "robot_io/crtk_json.h"
#include "robot_io/dvrk_robot_io.h"
#include "support/shipped_config.h"
#include "udp_test_peer.h"

namespace needlepick {
namespace {

using namespace std::chrono_literals;
using testing::UdpTestPeer;

// An arm that obeys at once: enough to see what reaches it and in which order.
class FakeArm final : public RobotIo {
 public:
  Status configure() override { return Status::ok(); }
  Status activate() override { return Status::ok(); }
  Status deactivate() override { return Status::ok(); }
  Status read(Timestamp now) override {
    ++counters_.reads;
    state_.measured_js.position = goal_;
    state_.measured_js.stamp = now;
    state_.measured_js.valid = true;
    state_.setpoint_js = state_.measured_js;
    state_.measured_cp.stamp = now;
    state_.setpoint_cp.stamp = now;
    state_.jaw_measured_js.position_rad = jaw_;
    state_.jaw_measured_js.stamp = now;
    state_.jaw_setpoint_js.stamp = now;
    state_.stale = false;
    return Status::ok();
  }
  Status write(Timestamp) override {
    ++counters_.writes;
    if (pending_command_) {
      delivered.push_back(std::string(state_command_name(*pending_command_)));
      if (*pending_command_ == StateCommand::kEnable) {
        state_.operating_state.state = OperatingState::kEnabled;
      }
      if (*pending_command_ == StateCommand::kHome) state_.operating_state.is_homed = true;
      pending_command_.reset();
    }
    if (pending_goal_) {
      delivered.push_back("servo_jp");
      goal_ = *pending_goal_;
      pending_goal_.reset();
    }
    return Status::ok();
  }
  const RobotState& state() const override { return state_; }
  RobotIoCounters counters() const override { return counters_; }
  Status state_command(StateCommand command) override {
    pending_command_ = command;
    return Status::ok();
  }
  Status servo_jp(const JointPositions& goal) override {
    if (state_.operating_state.state != OperatingState::kEnabled) {
      return Status{StatusCode::kFault, "not enabled"};
    }
    pending_goal_ = goal;
    return Status::ok();
  }
  Status jaw_servo_jp(double goal_rad) override {
    jaw_ = goal_rad;
    delivered.push_back("jaw/servo_jp");
    return Status::ok();
  }
  Status move_jp(const JointPositions& goal) override { return servo_jp(goal); }
  Status hold() override {
    delivered.push_back("hold");
    return Status::ok();
  }
  std::string_view backend() const override { return "fake"; }

  std::vector<std::string> delivered;

 private:
  RobotState state_;
  RobotIoCounters counters_;
  std::optional<StateCommand> pending_command_;
  std::optional<JointPositions> pending_goal_;
  JointPositions goal_;
  double jaw_ = 0.0;
};

// The simulated arm of firmware_sim, configured and active, DISABLED.
std::unique_ptr<sim_backend::SimRobotIo> active_sim_arm(std::uint64_t seed = 1) {
  SimRobotIoConfig sim_cfg;
  sim_cfg.config_file = default_firmware_sim_config_path(shipped_config_dir());
  sim_cfg.seed = seed;
  std::unique_ptr<sim_backend::SimRobotIo> arm =
      sim_backend::make_sim_robot_io(sim_cfg, shipped_config_dir());
  REQUIRE(arm->configure().is_ok());
  REQUIRE(arm->activate().is_ok());
  return arm;
}

sim_streamer::StreamerConfig arm_streamer(std::uint16_t port, bool event_only = false) {
  sim_streamer::StreamerConfig c;
  c.ip = "127.0.0.1";
  c.port = port;
  c.read_commands = {{"measured_js", "prmStateJoint"},
                     {"setpoint_js", "prmStateJoint"},
                     {"local/measured_cp", "prmPositionCartesianGet"},
                     {"jaw/measured_js", "prmStateJoint"},
                     {"jaw/setpoint_js", "prmStateJoint"}};
  if (!event_only) c.read_commands.push_back({"operating_state", "prmOperatingState"});
  c.void_commands = {"hold"};
  c.write_commands = {{"servo_jp", "prmPositionJointSet"},
                      {"jaw/servo_jp", "prmPositionJointSet"},
                      {"state_command", "mtsStdString"}};
  c.write_events = {"operating_state"};
  return c;
}

sim_streamer::StreamerConfig system_streamer(std::uint16_t port) {
  sim_streamer::StreamerConfig c;
  c.ip = "127.0.0.1";
  c.port = port;
  c.read_commands = {{"calibration_mode", "mtsBool"}};
  c.void_commands = {"power_on", "home", "power_off"};
  return c;
}

sim_streamer::UdpStreamerConfig config_for(std::uint16_t client_port, std::uint64_t seed = 1) {
  sim_streamer::UdpStreamerConfig cfg;
  cfg.arm = arm_streamer(client_port);
  cfg.faults.seed = seed;
  return cfg;
}

std::string encode(const crtk_json::CommandItem& c) {
  Result<std::string> d = crtk_json::encode_command(c);
  REQUIRE(d.is_ok());
  return *d;
}

// Runs `periods` streamer periods (10 ms each) from `now`, a millisecond at a time.
Timestamp run_periods(sim_streamer::UdpStreamer& streamer, Timestamp now, int periods) {
  for (int i = 0; i < periods * 10; ++i) {
    now += 1ms;
    (void)streamer.step(now);
  }
  return now;
}

// Steps until the streamer has received `count` datagrams (wall timeout 2 s).
Timestamp step_until_received(sim_streamer::UdpStreamer& streamer, Timestamp now,
                              std::uint64_t count) {
  const auto deadline = std::chrono::steady_clock::now() + 2s;
  now = run_periods(streamer, now, 1);
  while (streamer.counters().datagrams_received < count &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(200us);
    now = run_periods(streamer, now, 1);
  }
  REQUIRE(streamer.counters().datagrams_received >= count);
  return now;
}

std::multiset<std::string> item_names(const std::vector<std::string>& datagrams) {
  std::multiset<std::string> names;
  for (const std::string& d : datagrams) {
    INFO(d);
    REQUIRE(!d.empty());
    CHECK(d.back() == '\n');  // Json::FastWriter
    const Result<std::string> name = crtk_json::decode_item_name(d);
    REQUIRE(name.is_ok());
    names.insert(*name);
  }
  return names;
}

}  // namespace

TEST_CASE("streamer: upstream's config format, comments and a string port, errors named",
          "[streamer]") {
  const sim_streamer::StreamerConfig c =
      sim_streamer::parse_streamer_config(R"(/* -*- Mode: Javascript -*- */
{
    "ip": "127.0.0.1",
    "port": "48051",
    "read-commands": [ { "name": "measured_js", "type": "prmStateJoint" } ],
    "void-commands": ["hold"],
    "write-commands": [ { "name": "servo_jp", "type": "prmPositionJointSet" } ],
    "write-events": ["operating_state"]
})",
                                          "streamerPSM1.json");
  CHECK(c.ip == "127.0.0.1");
  CHECK(c.port == 48051);
  REQUIRE(c.read_commands.size() == 1);
  CHECK(c.read_commands[0].name == "measured_js");
  CHECK(c.void_commands == std::vector<std::string>{"hold"});
  CHECK(c.write_events == std::vector<std::string>{"operating_state"});
  // The deprecated "data" key of older files is read too.
  CHECK(
      sim_streamer::parse_streamer_config(
          R"({"ip":"127.0.0.1","port":"48052","data":[{"name":"measured_js","type":"prmStateJoint"}]})",
          "f")
          .read_commands.size() == 1);
  CHECK_THROWS_WITH(sim_streamer::parse_streamer_config(R"({"port":"1"})", "f.json"),
                    Catch::Contains("f.json") && Catch::Contains("\"ip\""));
  CHECK_THROWS_WITH(
      sim_streamer::parse_streamer_config(R"({"ip":"127.0.0.1","port":"99999"})", "f"),
      Catch::Contains("port"));
  CHECK_THROWS_WITH(sim_streamer::parse_streamer_config(
                        R"({"ip":"127.0.0.1","port":"1","read-commands":[{"name":"x"}]})", "f"),
                    Catch::Contains("\"type\""));
  CHECK(sim_streamer::load_streamer_config(std::filesystem::path(NEEDLEPICK_SOURCE_DIR) /
                                           "config/dvrk/streamer-PSM1.json")
            .read_commands.size() == 6);
  // What the simulated arm cannot serve is refused at once.
  FakeArm arm;
  sim_streamer::UdpStreamerConfig bad = config_for(1);
  bad.arm.read_commands.push_back({"body/measured_cf", "prmForceCartesianGet"});
  CHECK_THROWS_WITH(sim_streamer::UdpStreamer(arm, bad), Catch::Contains("body/measured_cf"));
  bad = config_for(1);
  bad.arm.read_commands[0].type = "prmPositionCartesianGet";
  CHECK_THROWS_WITH(sim_streamer::UdpStreamer(arm, bad), Catch::Contains("prmStateJoint"));
}

TEST_CASE("streamer: only the configured read commands, to the destination, from an ephemeral port",
          "[streamer]") {
  FakeArm arm;
  UdpTestPeer client;  // binds the port the streamer sends to
  sim_streamer::UdpStreamer streamer(arm, config_for(client.port()));
  REQUIRE(streamer.open().is_ok());
  CHECK(streamer.arm_port() == 0);  // not bound before it sends
  Timestamp now = run_periods(streamer, Timestamp{0}, 3);
  const std::vector<std::string> got = client.drain();
  const std::multiset<std::string> names = item_names(got);
  for (const char* n : {"measured_js", "setpoint_js", "local/measured_cp", "jaw/measured_js",
                        "jaw/setpoint_js", "operating_state"}) {
    INFO(n);
    CHECK(names.count(n) == 3);
  }
  CHECK(names.count("setpoint_cp") == 0);
  CHECK(names.count("measured_cp") == 0);
  CHECK(streamer.arm_port() != 0);
  CHECK(client.last_sender().port() == streamer.arm_port());
  CHECK(streamer.counters().periods == 3);
  (void)now;
}

TEST_CASE("streamer: measured_cp includes the base frame, local/measured_cp does not",
          "[streamer]") {
  FakeArm arm;
  UdpTestPeer client;
  sim_streamer::UdpStreamerConfig cfg = config_for(client.port());
  cfg.arm.read_commands = {{"measured_cp", "prmPositionCartesianGet"},
                           {"local/measured_cp", "prmPositionCartesianGet"}};
  sim_streamer::UdpStreamer streamer(arm, cfg);
  REQUIRE(streamer.open().is_ok());
  run_periods(streamer, Timestamp{0}, 1);
  const std::vector<std::string> got = client.drain();
  REQUIRE(got.size() == 2);
  for (const std::string& d : got) {
    const Result<crtk_json::RobotItem> item = crtk_json::decode_robot_item(d);
    REQUIRE(item.is_ok());
    const auto& cp = std::get<crtk_json::CartesianItem>(*item);
    const Pose expected = cp.local ? Pose::Identity() : sim_streamer::UdpStreamer::base_frame();
    CHECK(cp.value.X_RK.isApprox(expected, 1e-12));
  }
}

TEST_CASE("streamer: operating_state as an event fires on change only", "[streamer]") {
  std::unique_ptr<sim_backend::SimRobotIo> arm = active_sim_arm();
  UdpTestPeer client;
  UdpTestPeer system_client;
  sim_streamer::UdpStreamerConfig cfg;
  cfg.arm = arm_streamer(client.port(), /*event_only=*/true);
  cfg.system = system_streamer(system_client.port());
  sim_streamer::UdpStreamer streamer(*arm, cfg);
  REQUIRE(streamer.open().is_ok());
  Timestamp now = run_periods(streamer, Timestamp{0}, 20);
  // The state the streamer found is never sent: a late client cannot learn it.
  CHECK(item_names(client.drain()).count("operating_state") == 0);
  // power_on through the system streamer changes it: one event per change.
  REQUIRE(!system_client.drain().empty());  // calibration_mode heartbeats
  system_client.reply(R"({"power_on":""})");
  now = step_until_received(streamer, now, 1);
  std::vector<std::string> got;
  for (int i = 0; i < 10; ++i) {  // read as it comes: a loopback buffer holds only so much
    now = run_periods(streamer, now, 10);
    for (std::string& d : client.drain(5ms)) got.push_back(std::move(d));
  }
  const std::multiset<std::string> names = item_names(got);
  CHECK(names.count("operating_state") >= 1);
  CHECK(names.count("operating_state") <= 3);  // POWERING, ENABLED: on change only
  CHECK(names.count("measured_js") >= 100);
  CHECK(arm->state().operating_state.state == OperatingState::kEnabled);
  CHECK(streamer.counters().system_commands == 1);
}

TEST_CASE("streamer: commands from whoever sends, bursts, void payloads, strings ignored",
          "[streamer]") {
  FakeArm arm;
  UdpTestPeer client;
  sim_streamer::UdpStreamer streamer(arm, config_for(client.port()));
  REQUIRE(streamer.open().is_ok());
  Timestamp now = run_periods(streamer, Timestamp{0}, 1);
  REQUIRE(!client.drain().empty());
  // A void command's payload is ignored; a state_command string cannot pass.
  client.reply(R"({"hold":{"anything":[1,2]}})");
  client.reply(R"({"state_command":"enable"})");
  now = step_until_received(streamer, now, 2);
  CHECK(arm.delivered == std::vector<std::string>{"hold"});
  CHECK(streamer.counters().state_commands_ignored == 1);
  CHECK_THAT(streamer.last_warning(), Catch::Contains("state_command"));
  CHECK(arm.state().operating_state.state == OperatingState::kDisabled);

  // A burst within one period: all executed in order, the last servo_jp is the arm's goal.
  REQUIRE(arm.state_command(StateCommand::kEnable).is_ok());
  (void)arm.write(now);
  arm.delivered.clear();
  for (int i = 1; i <= 10; ++i) {
    JointPositions q;
    q[0] = 0.01 * i;
    client.reply(encode(crtk_json::ServoJp{q}));
  }
  now = step_until_received(streamer, now, 12);
  CHECK(streamer.counters().servo_jp_executed == 10);
  now = run_periods(streamer, now, 1);
  CHECK(arm.state().measured_js.position[0] == Approx(0.1));

  // Not configured, malformed, or not deserialisable: counted, not executed.
  client.reply(R"({"move_jp":{"Goal":[0,0,0,0,0,0]}})");
  client.reply(R"({"servo_jp":{"Goal":[1,2,3]}})");
  client.reply("{not json");
  now = step_until_received(streamer, now, 15);
  CHECK(streamer.counters().datagrams_rejected == 3);
  CHECK(arm.state().measured_js.position[0] == Approx(0.1));
}

TEST_CASE("streamer: every datagram received re-targets the stream to its sender", "[streamer]") {
  FakeArm arm;
  UdpTestPeer client;
  UdpTestPeer other;
  sim_streamer::UdpStreamer streamer(arm, config_for(client.port()));
  REQUIRE(streamer.open().is_ok());
  Timestamp now = run_periods(streamer, Timestamp{0}, 1);
  REQUIRE(!client.drain().empty());
  other.send_to("garbage", streamer.arm_port());  // as osaSocket::Receive does, even garbage
  now = step_until_received(streamer, now, 1);
  client.drain();
  run_periods(streamer, now, 2);
  CHECK_FALSE(other.drain().empty());
  CHECK(client.drain().empty());
}

TEST_CASE("streamer: system streamer power_on, home (enabling first), power_off", "[streamer]") {
  std::unique_ptr<sim_backend::SimRobotIo> arm = active_sim_arm();
  UdpTestPeer client;
  UdpTestPeer system_client;
  sim_streamer::UdpStreamerConfig cfg = config_for(client.port());
  cfg.system = system_streamer(system_client.port());
  sim_streamer::UdpStreamer streamer(*arm, cfg);
  REQUIRE(streamer.open().is_ok());
  Timestamp now = run_periods(streamer, Timestamp{0}, 1);
  const std::vector<std::string> beats = system_client.drain();
  REQUIRE(!beats.empty());
  CHECK(beats.front() == "{\"calibration_mode\":null}\n");
  system_client.reply(R"({"home":""})");  // a DISABLED arm: enabled first, then homed
  now = step_until_received(streamer, now, 1);
  const auto deadline = now + 20s;
  while (now < deadline && !(arm->state().operating_state.state == OperatingState::kEnabled &&
                             arm->state().operating_state.is_homed)) {
    now = run_periods(streamer, now, 10);
  }
  CHECK(arm->state().operating_state.is_homed);
  system_client.reply(R"({"power_off":""})");
  now = step_until_received(streamer, now, 2);
  now = run_periods(streamer, now, 5);
  CHECK(arm->state().operating_state.state == OperatingState::kDisabled);
  CHECK(streamer.counters().system_commands == 2);
}

TEST_CASE("streamer: injected faults are repeatable for a seed", "[streamer]") {
  const auto run = [](std::uint64_t seed) {
    FakeArm arm;
    UdpTestPeer client;
    sim_streamer::UdpStreamerConfig cfg = config_for(client.port(), seed);
    cfg.faults.drop_probability = 0.2;
    cfg.faults.duplicate_probability = 0.2;
    cfg.faults.reorder_probability = 0.2;
    sim_streamer::UdpStreamer streamer(arm, cfg);
    REQUIRE(streamer.open().is_ok());
    run_periods(streamer, Timestamp{0}, 50);
    const sim_streamer::UdpStreamerCounters& c = streamer.counters();
    return std::vector<std::uint64_t>{c.injected_drops, c.injected_duplicates, c.injected_reorders,
                                      c.datagrams_sent};
  };
  const std::vector<std::uint64_t> a = run(3);
  CHECK(a == run(3));
  CHECK(a[0] > 0);
  CHECK(a[1] > 0);
  CHECK(a[2] > 0);
  CHECK_THROWS(sim_streamer::UdpStreamer(*std::make_unique<FakeArm>(), [] {
    sim_streamer::UdpStreamerConfig c = config_for(1);
    c.faults.drop_probability = 2.0;
    return c;
  }()));
}

namespace {

// One thread, one simulated time line for both ends: the streamer's arm and the client share
// `now`, so the run is deterministic apart from the loopback delivery itself.
struct InProcessDvrk {
  std::unique_ptr<sim_backend::SimRobotIo> arm;
  std::unique_ptr<sim_streamer::UdpStreamer> streamer;
  std::unique_ptr<DvrkRobotIo> client;
  Timestamp now{0};
  Timestamp newest_stamp{-1};

  explicit InProcessDvrk(bool upstream_example) {
    arm = active_sim_arm(5);
    DvrkRobotIoConfig client_cfg;
    client_cfg.arm_listen = "127.0.0.1:0";
    client_cfg.system_listen = upstream_example ? "" : "127.0.0.1:0";
    client_cfg.servo_rate_hz = 100.0;  // matched to the streamer period: one per period
    // Both loops run on the test's clock, a tick per loop turn, while the client's I/O thread
    // runs in real time: an I/O thread late by some milliseconds (sanitizers, a loaded machine;
    // seen in CI under ASan) must not look like a silent arm here. Staleness has its own tests.
    client_cfg.stale_after = std::chrono::seconds(1);
    client = std::make_unique<DvrkRobotIo>(client_cfg);
    REQUIRE(client->configure().is_ok());
    REQUIRE(client->activate().is_ok());
    sim_streamer::UdpStreamerConfig cfg;
    cfg.arm = sim_streamer::load_streamer_config(std::filesystem::path(NEEDLEPICK_SOURCE_DIR) /
                                                 (upstream_example
                                                      ? "tests/data/dvrk/streamerPSM1-upstream.json"
                                                      : "config/dvrk/streamer-PSM1.json"));
    cfg.arm.port = client->arm_port();
    if (!upstream_example) {
      cfg.system = sim_streamer::load_streamer_config(std::filesystem::path(NEEDLEPICK_SOURCE_DIR) /
                                                      "config/dvrk/streamer-system.json");
      cfg.system->port = client->system_port();
    }
    streamer = std::make_unique<sim_streamer::UdpStreamer>(*arm, cfg);
    REQUIRE(streamer->open().is_ok());
  }

  // One millisecond of both loops; a short pause lets loopback and the I/O thread deliver,
  // without timing claims.
  void tick() {
    now += 1ms;
    (void)streamer->step(now);
    std::this_thread::sleep_for(50us);
    (void)client->read(now);
    REQUIRE(client->state().measured_js.stamp >= newest_stamp);  // never backwards
    newest_stamp = client->state().measured_js.stamp;
    (void)client->write(now);
  }
  bool run_until(const std::function<bool()>& done, Duration limit) {
    const Timestamp end = now + limit;
    while (!done() && now < end) tick();
    return done();
  }
};

}  // namespace

TEST_CASE("dvrk client brings up and servos the simulated arm through the emulation",
          "[streamer][dvrk][sim]") {
  InProcessDvrk d(false);
  DvrkRobotIo& client = *d.client;
  // The emulated arm starts cold, as a dVRK that was never powered: heard, not valid yet.
  REQUIRE(d.run_until(
      [&] { return !client.state().stale && client.protocol_counters().system_received > 0; }, 2s));
  CHECK_FALSE(client.talking());
  CHECK_THAT(client.state().link_problem, Catch::Contains("not valid yet"));
  REQUIRE(client.state_command(StateCommand::kEnable).is_ok());
  REQUIRE(client.state_command(StateCommand::kHome).is_ok());
  REQUIRE(d.run_until(
      [&] {
        const auto& op = client.state().operating_state;
        return op.state == OperatingState::kEnabled && op.is_homed && !op.is_busy;
      },
      20s));
  CHECK(client.state().link_problem.empty());

  // Servo a slow cosine on yaw and insertion; measured_js must follow within a few mrad.
  const JointPositions start = client.state().measured_js.position;
  const Timestamp t0 = d.now;
  double max_error = 0.0;
  JointPositions goal = start;
  while (d.now < t0 + 2s) {
    const double s = to_seconds(d.now - t0);
    goal = start;
    goal[0] += 0.1 * (1.0 - std::cos(std::numbers::pi * s / 2.0)) / 2.0;
    goal[2] += 0.01 * (1.0 - std::cos(std::numbers::pi * s / 2.0)) / 2.0;
    REQUIRE(client.servo_jp(goal).is_ok());
    d.tick();
    max_error = std::max(max_error, std::abs(client.state().measured_js.position[0] - goal[0]));
  }
  for (int i = 0; i < 300; ++i) {  // settle on the last goal
    REQUIRE(client.servo_jp(goal).is_ok());
    d.tick();
  }
  const JointState& js = client.state().measured_js;
  CHECK(std::abs(js.position[0] - goal[0]) < 2e-3);
  CHECK(std::abs(js.position[2] - goal[2]) < 2e-4);
  CHECK(max_error < 0.02);
  CHECK(client.counters().messages_rejected == 0);
  CHECK(d.streamer->counters().datagrams_rejected == 0);
  CHECK(d.streamer->counters().commands_refused == 0);
  // At 100 Hz: about one servo_jp per streamer period, not ten.
  const double per_period = static_cast<double>(d.streamer->counters().servo_jp_executed) /
                            static_cast<double>(d.streamer->counters().periods);
  CHECK(per_period <= 1.5);
  INFO("max |measured - commanded| yaw during the cosine: " << max_error << " rad");
}

TEST_CASE("dvrk client sends nothing to upstream's PSM1 example and names what is missing",
          "[streamer][dvrk][sim]") {
  InProcessDvrk d(true);
  DvrkRobotIo& client = *d.client;
  d.run_until([&] { return !client.state().link_problem.empty() && d.now > 1500ms; }, 3s);
  CHECK_THAT(client.state().link_problem, Catch::Contains("setpoint_js") &&
                                              Catch::Contains("local/measured_cp") &&
                                              Catch::Contains("operating_state"));
  CHECK_FALSE(client.talking());
  CHECK(client.state_command(StateCommand::kEnable).code() == StatusCode::kFailedPrecondition);
  CHECK(d.streamer->counters().datagrams_received == 0);
}

}  // namespace needlepick
