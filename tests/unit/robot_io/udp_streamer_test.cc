// The sawSocketStreamer emulation of firmware_sim, in process: over a fake arm it must stream to
// the last valid sender, ignore and count garbage, deliver commands in order and inject faults
// repeatably; and the dvrk client must drive the real simulated arm through it.
#include "firmware_sim/udp_streamer.h"

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <functional>
#include <numbers>
#include <set>
#include <string>
#include <vector>

#include "robot_io/crtk_json.h"
#include "robot_io/dvrk_robot_io.h"
#include "robot_io/sim_robot_io.h"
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

UdpStreamerConfig loopback(std::uint64_t seed = 1) {
  UdpStreamerConfig cfg;
  cfg.host = "127.0.0.1";
  cfg.port = 0;
  cfg.seed = seed;
  return cfg;
}

std::string encode(const crtk_json::CommandItem& c) {
  Result<std::string> d = crtk_json::encode_command(c);
  REQUIRE(d.is_ok());
  return *d;
}

// Steps the streamer at `now` until it has received `count` datagrams (wall timeout 2 s).
void step_until_received(UdpStreamer& streamer, Timestamp now, std::uint64_t count) {
  const auto deadline = std::chrono::steady_clock::now() + 2s;
  (void)streamer.step(now);
  while (streamer.counters().datagrams_received < count &&
         std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(200us);
    (void)streamer.step(now);
  }
  REQUIRE(streamer.counters().datagrams_received >= count);
}

std::multiset<std::string> item_names(const std::vector<std::string>& datagrams) {
  std::multiset<std::string> names;
  for (const std::string& d : datagrams) {
    const Result<crtk_json::RobotItem> item = crtk_json::decode_robot_item(d);
    INFO(d);
    REQUIRE(item.is_ok());
    names.insert(std::string(crtk_json::item_name(*item)));
  }
  return names;
}

const std::multiset<std::string> kFullPeriod = {
    "measured_js",     "setpoint_js",     "measured_cp",    "setpoint_cp",
    "jaw/measured_js", "jaw/setpoint_js", "operating_state"};

}  // namespace

TEST_CASE("streamer: streams every period to the last valid sender", "[streamer]") {
  FakeArm arm;
  UdpStreamer streamer(arm, loopback());
  REQUIRE(streamer.open().is_ok());
  REQUIRE(streamer.local_port() != 0);
  UdpTestPeer client;

  // Nobody to stream to yet.
  (void)streamer.step(1ms);
  CHECK_FALSE(streamer.has_destination());
  CHECK_FALSE(client.receive(30ms).has_value());

  client.send_to(encode(crtk_json::Hold{}), streamer.local_port());
  step_until_received(streamer, 2ms, 1);
  CHECK(streamer.has_destination());
  CHECK(item_names(client.drain()) == kFullPeriod);

  (void)streamer.step(7ms);  // within the period, nothing changed: silence
  CHECK(client.drain(30ms).empty());
  (void)streamer.step(12ms);
  CHECK(item_names(client.drain()) == kFullPeriod);

  SECTION("operating_state goes out as soon as it changes") {
    client.send_to(encode(crtk_json::StateCommandItem{StateCommand::kEnable}),
                   streamer.local_port());
    step_until_received(streamer, 13ms, 2);
    (void)streamer.step(14ms);
    const std::vector<std::string> out = client.drain();
    CHECK(item_names(out) == std::multiset<std::string>{"operating_state"});
    const auto item = crtk_json::decode_robot_item(out.front());
    const auto& op = std::get<crtk_json::OperatingStateItem>(*item);
    CHECK(op.value.state == OperatingState::kEnabled);
    CHECK(op.stamp == Timestamp{13ms});
  }
  SECTION("a newer sender takes the stream") {
    UdpTestPeer other;
    other.send_to(encode(crtk_json::Hold{}), streamer.local_port());
    step_until_received(streamer, 13ms, 2);
    (void)streamer.step(22ms);
    CHECK(item_names(other.drain()) == kFullPeriod);
    CHECK(client.drain(30ms).empty());
  }
}

TEST_CASE("streamer: garbage is counted, never applied, and cannot steal the stream",
          "[streamer][hostile]") {
  FakeArm arm;
  UdpStreamer streamer(arm, loopback());
  REQUIRE(streamer.open().is_ok());
  UdpTestPeer client;
  client.send_to(encode(crtk_json::StateCommandItem{StateCommand::kEnable}), streamer.local_port());
  step_until_received(streamer, 1ms, 1);
  (void)client.drain();
  arm.delivered.clear();

  UdpTestPeer attacker;
  const std::vector<std::string> garbage = {
      "",
      "garbage",
      std::string(5000, 'x'),
      std::string(3000, '['),
      R"({"servo_jp":{"Goal":[0,0,0,0,0]}})",
      R"({"servo_jp":{"Goal":[0,0,0,0,0,0,0]}})",
      R"({"servo_jp":{"Goal":[0,0,1e999,0,0,0]}})",
      R"({"servo_jp":{"Goal":[0,"0",0,0,0,0]}})",
      R"({"jaw/servo_jp":{"Goal":[1e999]}})",
      R"({"state_command":"explode"})",
      R"({"hold":"","state_command":"disable"})",
      std::string(R"({"servo_jp":{"Goal":[0.1,0.1,0.1,0.1,0.1,0.1]}})").append(1100, ' '),
  };
  for (const std::string& d : garbage) attacker.send_to(d, streamer.local_port());
  step_until_received(streamer, 2ms, 1 + garbage.size());

  CHECK(streamer.counters().datagrams_rejected == garbage.size());
  CHECK(streamer.counters().commands_applied == 1);
  CHECK(arm.delivered.empty());
  CHECK(arm.state().measured_js.position == JointPositions{});
  CHECK_FALSE(streamer.last_rejection().empty());
  // The stream still goes to the client, not to the attacker.
  (void)streamer.step(20ms);
  CHECK(item_names(client.drain()) == kFullPeriod);
  CHECK(attacker.drain(30ms).empty());
}

TEST_CASE("streamer: commands reach the arm one by one in arrival order", "[streamer]") {
  FakeArm arm;
  UdpStreamer streamer(arm, loopback());
  REQUIRE(streamer.open().is_ok());
  UdpTestPeer client;
  const JointPositions q{0.1, 0.2, 0.03, 0.4, 0.5, 0.6};
  client.send_to(encode(crtk_json::StateCommandItem{StateCommand::kEnable}), streamer.local_port());
  client.send_to(encode(crtk_json::StateCommandItem{StateCommand::kHome}), streamer.local_port());
  client.send_to(encode(crtk_json::ServoJp{q}), streamer.local_port());
  client.send_to(encode(crtk_json::JawServoJp{0.3}), streamer.local_port());
  step_until_received(streamer, 1ms, 4);
  CHECK(arm.delivered == std::vector<std::string>{"enable", "home", "servo_jp", "jaw/servo_jp"});
  CHECK(streamer.counters().commands_applied == 4);

  SECTION("a command the arm refuses is counted as refused") {
    FakeArm disabled;
    UdpStreamer streamer3(disabled, loopback());
    REQUIRE(streamer3.open().is_ok());
    client.send_to(encode(crtk_json::ServoJp{q}), streamer3.local_port());
    step_until_received(streamer3, 1ms, 1);
    CHECK(streamer3.counters().commands_refused == 1);
    CHECK(streamer3.counters().commands_applied == 0);
  }
}

TEST_CASE("streamer: fault injection is seeded and repeatable", "[streamer]") {
  const auto run = [](std::uint64_t seed) {
    FakeArm arm;
    UdpStreamerConfig cfg = loopback(seed);
    cfg.drop_probability = 0.2;
    cfg.duplicate_probability = 0.1;
    cfg.reorder_probability = 0.1;
    UdpStreamer streamer(arm, cfg);
    REQUIRE(streamer.open().is_ok());
    UdpTestPeer client;
    client.send_to(encode(crtk_json::Hold{}), streamer.local_port());
    step_until_received(streamer, 0ms, 1);
    std::vector<std::string> received;
    for (int period = 1; period <= 100; ++period) {
      (void)streamer.step(Timestamp{period * 10ms});
      // Drain between periods: loopback keeps the send order, so what arrives shows the
      // injected order exactly.
      for (std::string& d : client.drain(5ms)) received.push_back(std::move(d));
    }
    return std::make_pair(streamer.counters(), received);
  };
  const auto [c1, r1] = run(42);
  const auto [c2, r2] = run(42);
  const auto [c3, r3] = run(43);
  CHECK(r1 == r2);
  CHECK(c1.injected_drops == c2.injected_drops);
  CHECK(r1 != r3);
  // 101 periods × 7 items; generous binomial bounds (mean 141 drops).
  const std::uint64_t generated = 101 * 7;
  CHECK(c1.injected_drops > generated / 10);
  CHECK(c1.injected_drops < generated * 3 / 10);
  CHECK(c1.injected_duplicates > 0);
  CHECK(c1.injected_reorders > 0);
  CHECK(c1.datagrams_sent == r1.size());
  // Every generated item is dropped, sent (maybe twice) or still delayed at the end (at most
  // one period's worth).
  const std::uint64_t expected = generated - c1.injected_drops + c1.injected_duplicates;
  CHECK(c1.datagrams_sent <= expected);
  CHECK(c1.datagrams_sent + kFullPeriod.size() >= expected);

  // Reordering shows up as measured_js stamps that go backwards in arrival order.
  int backwards = 0;
  Timestamp newest{-1};
  for (const std::string& d : r1) {
    const auto item = crtk_json::decode_robot_item(d);
    REQUIRE(item.is_ok());
    if (const auto* js = std::get_if<crtk_json::JointStateItem>(&*item)) {
      if (js->kind != crtk_json::StateKind::kMeasured) continue;
      if (js->value.stamp < newest) ++backwards;
      newest = std::max(newest, js->value.stamp);
    }
  }
  CHECK(backwards > 0);
}

TEST_CASE("streamer: command-direction faults drop, repeat and reorder commands", "[streamer]") {
  FakeArm arm;
  UdpStreamerConfig cfg = loopback();
  UdpTestPeer client;
  const auto send_state = [&](UdpStreamer& st, StateCommand c) {
    client.send_to(encode(crtk_json::StateCommandItem{c}), st.local_port());
  };
  SECTION("dropped: never applied") {
    cfg.command_drop_probability = 1.0;
    UdpStreamer streamer(arm, cfg);
    REQUIRE(streamer.open().is_ok());
    send_state(streamer, StateCommand::kEnable);
    step_until_received(streamer, 1ms, 1);
    CHECK(arm.delivered.empty());
    CHECK(streamer.counters().injected_command_drops == 1);
    CHECK_FALSE(streamer.has_destination());  // a lost command registers nobody
  }
  SECTION("duplicated: applied twice") {
    cfg.command_duplicate_probability = 1.0;
    UdpStreamer streamer(arm, cfg);
    REQUIRE(streamer.open().is_ok());
    send_state(streamer, StateCommand::kEnable);
    step_until_received(streamer, 1ms, 1);
    CHECK(arm.delivered == std::vector<std::string>{"enable", "enable"});
    CHECK(streamer.counters().injected_command_duplicates == 1);
  }
  SECTION("reordered: applied after the next command, or one step late") {
    cfg.command_reorder_probability = 1.0;  // one held at a time: every other one
    UdpStreamer streamer(arm, cfg);
    REQUIRE(streamer.open().is_ok());
    send_state(streamer, StateCommand::kEnable);
    send_state(streamer, StateCommand::kHome);
    step_until_received(streamer, 1ms, 2);
    CHECK(arm.delivered == std::vector<std::string>{"home", "enable"});
    send_state(streamer, StateCommand::kPause);
    step_until_received(streamer, 2ms, 3);
    CHECK(arm.delivered.size() == 2);  // held back
    (void)streamer.step(3ms);
    CHECK(arm.delivered == std::vector<std::string>{"home", "enable", "pause"});
    CHECK(streamer.counters().injected_command_reorders == 2);
  }
}

TEST_CASE("streamer: refuses bad settings", "[streamer]") {
  FakeArm arm;
  UdpStreamerConfig cfg = loopback();
  cfg.drop_probability = 1.5;
  CHECK(UdpStreamer(arm, cfg).open().code() == StatusCode::kInvalidArgument);
  cfg = loopback();
  cfg.stream_period = Duration::zero();
  CHECK(UdpStreamer(arm, cfg).open().code() == StatusCode::kInvalidArgument);
  UdpStreamer first(arm, loopback());
  REQUIRE(first.open().is_ok());
  cfg = loopback();
  cfg.port = first.local_port();
  const Status taken = UdpStreamer(arm, cfg).open();
  CHECK(taken.code() == StatusCode::kUnavailable);
  CHECK_THAT(taken.message(), Catch::Matchers::Contains("binding 127.0.0.1:"));
}

TEST_CASE("dvrk client drives the simulated arm through the streamer in process",
          "[streamer][dvrk][sim]") {
  // One thread, one simulated time line for both ends: the streamer's arm and the client share
  // `now`, so the run is deterministic apart from the loopback delivery itself.
  SimRobotIoConfig sim_cfg;
  sim_cfg.config_file = default_firmware_sim_config_path();
  sim_cfg.seed = 5;
  std::unique_ptr<SimRobotIo> arm = make_sim_robot_io(sim_cfg);
  REQUIRE(arm->configure().is_ok());
  REQUIRE(arm->activate().is_ok());
  UdpStreamer streamer(*arm, loopback());
  REQUIRE(streamer.open().is_ok());

  DvrkRobotIoConfig client_cfg;
  client_cfg.port = streamer.local_port();
  DvrkRobotIo client(client_cfg);
  REQUIRE(client.configure().is_ok());
  REQUIRE(client.activate().is_ok());

  Timestamp now{0};
  Timestamp newest_stamp{-1};
  // One millisecond of both loops; a short pause lets loopback deliver without timing claims.
  const auto tick = [&] {
    now += 1ms;
    (void)streamer.step(now);
    std::this_thread::sleep_for(50us);
    (void)client.read(now);
    // Never backwards, whatever arrives.
    REQUIRE(client.state().measured_js.stamp >= newest_stamp);
    newest_stamp = client.state().measured_js.stamp;
    (void)client.write(now);
  };
  const auto run_until = [&](const std::function<bool()>& done, Duration limit) {
    const Timestamp end = now + limit;
    while (!done() && now < end) tick();
    return done();
  };

  REQUIRE(run_until([&] { return !client.state().stale; }, 2s));
  REQUIRE(client.state_command(StateCommand::kEnable).is_ok());
  REQUIRE(client.state_command(StateCommand::kHome).is_ok());
  REQUIRE(run_until(
      [&] {
        const auto& op = client.state().operating_state;
        return op.state == OperatingState::kEnabled && op.is_homed && !op.is_busy;
      },
      10s));

  // Servo a slow cosine on yaw and insertion; measured_js must follow within a few mrad.
  const JointPositions start = client.state().measured_js.position;
  const Timestamp t0 = now;
  double max_error = 0.0;
  JointPositions goal = start;
  while (now < t0 + 2s) {
    const double s = to_seconds(now - t0);
    goal = start;
    goal[0] += 0.1 * (1.0 - std::cos(std::numbers::pi * s / 2.0)) / 2.0;
    goal[2] += 0.01 * (1.0 - std::cos(std::numbers::pi * s / 2.0)) / 2.0;
    REQUIRE(client.servo_jp(goal).is_ok());
    tick();
    max_error = std::max(max_error, std::abs(client.state().measured_js.position[0] - goal[0]));
  }
  for (int i = 0; i < 300; ++i) {  // settle on the last goal
    REQUIRE(client.servo_jp(goal).is_ok());
    tick();
  }
  const JointState& js = client.state().measured_js;
  CHECK(std::abs(js.position[0] - goal[0]) < 2e-3);
  CHECK(std::abs(js.position[2] - goal[2]) < 2e-4);
  CHECK(max_error < 0.02);
  CHECK(client.counters().messages_rejected == 0);
  CHECK(streamer.counters().datagrams_rejected == 0);
  // Only the registration `hold` of a DISABLED arm may be refused (the arm needs power to hold).
  CHECK(streamer.counters().commands_refused <= client.protocol_counters().registrations);
  INFO("max |measured - commanded| yaw during the cosine: " << max_error << " rad");
}

}  // namespace needlepick
