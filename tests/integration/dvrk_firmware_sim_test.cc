// The dvrk backend against the real build/bin/firmware_sim over loopback UDP (issue 3): enable,
// home, servo a trajectory and read it back; with injected loss, duplication and reordering the
// client stays consistent and still reaches a joint goal; garbage sent to the simulator changes
// nothing. Also reports the datagram rates. Everything binds 127.0.0.1; the simulator is always
// killed at the end of the test (ChildProcess). Waits are for events with generous timeouts.
#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "child_process.h"
#include "robot_io/dvrk_robot_io.h"
#include "udp_test_peer.h"

#ifndef NEEDLEPICK_BIN_DIR
#error "NEEDLEPICK_BIN_DIR must be defined by the build"
#endif

namespace needlepick {
namespace {

using namespace std::chrono_literals;
using testing::ChildProcess;
using testing::UdpTestPeer;

const std::string kFirmwareSim = std::string(NEEDLEPICK_BIN_DIR) + "/firmware_sim";

std::uint16_t free_udp_port() {
  const UdpTestPeer probe;  // bound to 127.0.0.1:0, released at return
  return probe.port();
}

// One client session against one firmware_sim child, driven at 1 kHz on the steady clock. Every
// tick checks that the client's view is consistent: read() says kStale exactly when state()
// says stale, stale means more than stale_after since the last fresh state, and the robot
// timestamp of measured_js never goes backwards.
class Session {
 public:
  explicit Session(std::vector<std::string> sim_args) {
    // A free port can be taken between probing and binding: retry with another.
    for (int attempt = 0; attempt < 3; ++attempt) {
      const std::uint16_t port = free_udp_port();
      std::vector<std::string> args = {"--udp", "127.0.0.1:" + std::to_string(port)};
      args.insert(args.end(), sim_args.begin(), sim_args.end());
      sim_ = std::make_unique<ChildProcess>(kFirmwareSim, args);
      DvrkRobotIoConfig cfg;
      cfg.host = "127.0.0.1";
      cfg.port = port;
      cfg.stale_after = 50ms;
      client_ = std::make_unique<DvrkRobotIo>(cfg);
      REQUIRE(client_->configure().is_ok());
      REQUIRE(client_->activate().is_ok());
      // The first registration may precede the simulator's bind; the client repeats it.
      port_ = port;
      if (run_until([&] { return !client_->state().stale; }, 10s)) return;
      REQUIRE(!sim_->running());  // alive but silent would be a real failure
      client_.reset();
    }
    FAIL("firmware_sim did not start streaming");
  }

  DvrkRobotIo& client() { return *client_; }
  /// The simulator's UDP port.
  std::uint16_t port() const { return port_; }
  ChildProcess& sim() { return *sim_; }
  Timestamp now() const { return clock_.now(); }

  void tick() {
    const Timestamp now = clock_.now();
    const Status s = client_->read(now);
    const RobotState& st = client_->state();
    ++ticks_;
    if ((s.code() == StatusCode::kStale) != st.stale) ++inconsistent_;
    // Before the first state there is no last_update to measure from: stale by definition.
    if (st.seq > 0 && st.stale != (now - st.last_update > stale_after_)) ++inconsistent_;
    if (st.seq == 0 && !st.stale) ++inconsistent_;
    if (st.stale) ++stale_ticks_;
    if (st.measured_js.stamp < newest_stamp_) ++backwards_;
    newest_stamp_ = std::max(newest_stamp_, st.measured_js.stamp);
    (void)client_->write(now);
    deadline_ += 1ms;
    if (std::chrono::steady_clock::now() > deadline_ + 100ms) {
      deadline_ = std::chrono::steady_clock::now();  // the test was descheduled: do not burst
    }
    std::this_thread::sleep_until(deadline_);
  }

  bool run_until(const std::function<bool()>& done, Duration timeout) {
    const Timestamp end = clock_.now() + timeout;
    while (!done() && clock_.now() < end) tick();
    return done();
  }

  /// Keeps the loop running for `d`.
  void idle(Duration d) {
    (void)run_until([] { return false; }, d);
  }

  bool enable_and_home() {
    REQUIRE(client_->state_command(StateCommand::kEnable).is_ok());
    REQUIRE(client_->state_command(StateCommand::kHome).is_ok());
    return run_until([&] { return ready(); }, 20s);
  }

  bool ready() const {
    const OperatingStateReport& op = client_->state().operating_state;
    return !client_->state().stale && op.state == OperatingState::kEnabled && op.is_homed &&
           !op.is_busy;
  }

  /// Servo a cosine from the current position by `delta` over `duration`, holding the final goal
  /// for `settle`. Returns the largest |measured − commanded| seen (rad or m, per joint max).
  double servo_cosine(const Vector6& delta, Duration duration, Duration settle) {
    const JointPositions start = client_->state().measured_js.position;
    const Timestamp t0 = clock_.now();
    double max_error = 0.0;
    while (clock_.now() < t0 + duration + settle) {
      const double s = std::min(1.0, to_seconds(clock_.now() - t0) / to_seconds(duration));
      const double blend = (1.0 - std::cos(std::numbers::pi * s)) / 2.0;
      last_goal_ = JointPositions(start.vector() + blend * delta);
      // Refused only while the robot is stale: the arm then holds, and we try the next tick.
      if (!client_->servo_jp(last_goal_).is_ok()) ++servo_refused_;
      tick();
      if (!client_->state().stale) {
        max_error = std::max(max_error,
                             (client_->state().measured_js.position.vector() - last_goal_.vector())
                                 .cwiseAbs()
                                 .maxCoeff());
      }
    }
    return max_error;
  }

  const JointPositions& last_goal() const { return last_goal_; }
  std::uint64_t ticks() const { return ticks_; }
  std::uint64_t inconsistent() const { return inconsistent_; }
  std::uint64_t backwards() const { return backwards_; }
  std::uint64_t stale_ticks() const { return stale_ticks_; }
  std::uint64_t servo_refused() const { return servo_refused_; }

  /// SIGTERM, exit code 0 and the one-line JSON summary.
  nlohmann::json stop_sim() {
    REQUIRE(sim_->terminate() == 0);
    const std::string out = sim_->stdout_text();
    INFO("firmware_sim stdout: " << out);
    const nlohmann::json summary = nlohmann::json::parse(out, nullptr, false);
    REQUIRE(summary.is_object());
    REQUIRE(summary.contains("datagrams_received"));
    return summary;
  }

 private:
  SteadyClock clock_;
  std::chrono::steady_clock::time_point deadline_ = std::chrono::steady_clock::now();
  const Duration stale_after_ = 50ms;
  std::unique_ptr<ChildProcess> sim_;
  std::unique_ptr<DvrkRobotIo> client_;
  std::uint16_t port_ = 0;
  Timestamp newest_stamp_{-1};
  JointPositions last_goal_;
  std::uint64_t ticks_ = 0;
  std::uint64_t inconsistent_ = 0;
  std::uint64_t backwards_ = 0;
  std::uint64_t stale_ticks_ = 0;
  std::uint64_t servo_refused_ = 0;
};

bool near(const JointPositions& a, const JointPositions& b, double tol_rad, double tol_m) {
  for (int i = 0; i < kPsmJointCount; ++i) {
    const double tol = i == kInsertionJoint ? tol_m : tol_rad;
    if (std::abs(a[i] - b[i]) > tol) return false;
  }
  return true;
}

}  // namespace

TEST_CASE("firmware_sim: --help and bad arguments", "[integration][firmware_sim]") {
  ChildProcess help(kFirmwareSim, {"--help"});
  REQUIRE(help.wait(10s) == 0);
  CHECK_THAT(help.stdout_text(), Catch::Matchers::Contains("--udp HOST:PORT"));

  ChildProcess missing(kFirmwareSim, {"--seed", "3"});
  REQUIRE(missing.wait(10s) == 2);
  const auto error = nlohmann::json::parse(missing.stdout_text(), nullptr, false);
  REQUIRE(error.is_object());
  CHECK(error["error"]["code"] == "invalid_argument");

  ChildProcess bad_probability(kFirmwareSim, {"--udp", "127.0.0.1:0", "--drop", "2"});
  CHECK(bad_probability.wait(10s) == 2);
}

TEST_CASE("dvrk backend drives firmware_sim over UDP", "[integration][dvrk]") {
  Session session({"--seed", "1"});
  DvrkRobotIo& client = session.client();
  REQUIRE(session.enable_and_home());

  const RobotIoCounters before = client.counters();
  const Timestamp t_before = session.now();
  Vector6 delta;
  delta << 0.2, -0.15, 0.03, 0.4, 0.3, -0.3;
  const double max_error = session.servo_cosine(delta, 3s, 500ms);
  const double elapsed_s = to_seconds(session.now() - t_before);
  const RobotIoCounters after = client.counters();

  const JointState& js = client.state().measured_js;
  INFO("final measured " << js.position.vector().transpose() << " goal "
                         << session.last_goal().vector().transpose());
  CHECK(near(js.position, session.last_goal(), 3e-3, 3e-4));
  CHECK(max_error < 0.05);
  CHECK(session.inconsistent() == 0);
  CHECK(session.backwards() == 0);
  CHECK(client.counters().messages_rejected == 0);

  const double state_rate =
      static_cast<double>(after.messages_received - before.messages_received) / elapsed_s;
  const double command_rate =
      static_cast<double>(after.commands_sent - before.commands_sent) / elapsed_s;
  WARN("UDP rates while servoing at 1 kHz: " << state_rate << " state datagrams/s received, "
                                             << command_rate << " commands/s sent; max |measured"
                                             << " - commanded| " << max_error
                                             << " (rad/m) on a 3 s cosine");
  // Rates are reported, not asserted (no timing verdicts); the accounting must add up exactly.
  CHECK(after.messages_received > before.messages_received);

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  const auto count = [&](const char* key) { return summary[key].get<std::uint64_t>(); };
  CHECK(count("datagrams_rejected") == 0);
  CHECK(count("datagrams_received") <= client.counters().commands_sent);
  CHECK(count("commands_applied") + count("commands_refused") == count("datagrams_received"));
  CHECK(count("commands_applied") > 0);
  CHECK(count("datagrams_sent") >= client.counters().messages_received);

  // With the simulator gone the client reports a silent robot.
  REQUIRE(session.run_until([&] { return client.state().stale; }, 2s));
  CHECK(client.read(session.now()).code() == StatusCode::kStale);
  CHECK(client.counters().stale_transitions >= 1);
}

TEST_CASE("dvrk backend stays consistent under loss, duplication and reordering",
          "[integration][dvrk][faults]") {
  Session session({"--seed", "7", "--drop", "0.2", "--reorder", "0.1", "--duplicate", "0.1"});
  DvrkRobotIo& client = session.client();
  REQUIRE(session.enable_and_home());

  // A joint goal by move_jp (the dVRK plans the trajectory) ...
  const JointPositions goal{0.3, -0.2, 0.1, 0.5, 0.2, -0.2};
  REQUIRE(session.run_until([&] { return client.move_jp(goal).is_ok(); }, 2s));
  const bool reached = session.run_until(
      [&] {
        return session.ready() && near(client.state().measured_js.position, goal, 3e-3, 3e-4);
      },
      15s);
  CHECK(reached);

  // ... and a servoed cosine back towards home.
  Vector6 delta;
  delta << -0.3, 0.2, -0.04, -0.5, -0.2, 0.2;
  const double max_error = session.servo_cosine(delta, 2s, 500ms);
  CHECK(near(client.state().measured_js.position, session.last_goal(), 3e-3, 3e-4));

  // A frozen simulator is a silent robot: stale within stale_after (plus a tick), and fresh and
  // still ENABLED once it runs again (it catches up its 1 ms steps, so its watchdog is fed).
  const std::uint64_t transitions = client.counters().stale_transitions;
  session.sim().send_signal(SIGSTOP);
  const Timestamp frozen_at = session.now();
  REQUIRE(session.run_until([&] { return client.state().stale; }, 2s));
  const Duration detected_after = session.now() - frozen_at;
  session.idle(200ms);
  CHECK(client.servo_jp(session.last_goal()).code() == StatusCode::kStale);
  session.sim().send_signal(SIGCONT);
  CHECK(session.run_until([&] { return session.ready(); }, 5s));
  CHECK(client.counters().stale_transitions >= transitions + 1);
  CHECK(near(client.state().measured_js.position, session.last_goal(), 3e-3, 3e-4));
  WARN("frozen firmware_sim reported stale after " << to_seconds(detected_after) * 1e3 << " ms");

  const RobotIoCounters p = client.counters();
  WARN("under 20% drop, 10% duplicate, 10% reorder: "
       << p.out_of_order << " out-of-order and " << p.duplicates << " duplicate items ignored, "
       << client.counters().stale_transitions << " stale episodes, " << session.stale_ticks()
       << " stale ticks of " << session.ticks() << ", " << session.servo_refused()
       << " servo_jp refused while stale; max |measured - "
       << "commanded| " << max_error);
  CHECK(session.inconsistent() == 0);
  CHECK(session.backwards() == 0);
  CHECK(p.out_of_order > 0);  // the faults did happen and were ignored
  CHECK(p.duplicates > 0);
  CHECK(client.counters().messages_rejected == 0);

  const nlohmann::json summary = session.stop_sim();
  CHECK(summary["injected_drops"].get<std::uint64_t>() > 0);
  CHECK(summary["injected_reorders"].get<std::uint64_t>() > 0);
  CHECK(summary["injected_duplicates"].get<std::uint64_t>() > 0);
}

TEST_CASE("garbage datagrams sent to firmware_sim change nothing", "[integration][dvrk][hostile]") {
  Session session({"--seed", "3"});
  DvrkRobotIo& client = session.client();
  REQUIRE(session.enable_and_home());
  session.idle(200ms);  // let the arm settle
  const JointPositions before = client.state().measured_js.position;

  std::vector<std::string> garbage = {
      "",
      "garbage",
      "{",
      std::string(4000, 'x'),
      std::string(1200, '['),
      R"({"servo_jp":{"Goal":[0.5,0.5,0.2,0,0,0]}} )" + std::string(1100, ' '),
      R"({"servo_jp":{"Goal":[0.5,0.5,0.2,0,0]}})",
      R"({"servo_jp":{"Goal":[0.5,0.5,0.2,0,0,0,0]}})",
      R"({"servo_jp":{"Goal":[0.5,1e999,0.2,0,0,0]}})",
      R"({"servo_jp":{"Goal":[0.5,"0.5",0.2,0,0,0]}})",
      R"({"move_jp":{"Goal":[-1e999,0,0.1,0,0,0]}})",
      R"({"jaw/servo_jp":{"Goal":[0.5,0.5]}})",
      R"({"state_command":"disable "})",
      R"({"state_command":"DISABLE"})",
      R"({"hold":"","state_command":"disable"})",
      R"([{"state_command":"disable"}])",
  };
  std::mt19937_64 rng(99);
  for (int i = 0; i < 40; ++i) {
    std::string noise(1 + rng() % 900, '\0');
    for (char& c : noise) c = static_cast<char>(rng() & 0xff);
    garbage.push_back(noise);
  }

  UdpTestPeer attacker;
  for (const std::string& d : garbage) {
    attacker.send_to(d, session.port());
    session.tick();
  }
  session.idle(300ms);

  const RobotState& st = client.state();
  CHECK(session.run_until([&] { return session.ready(); }, 2s));
  CHECK(near(st.measured_js.position, before, 1e-3, 1e-4));
  CHECK(st.operating_state.state == OperatingState::kEnabled);
  CHECK(st.operating_state.is_homed);
  CHECK(attacker.drain(100ms).empty());  // the stream was not stolen

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(summary["datagrams_rejected"].get<std::size_t>() == garbage.size());
}

}  // namespace needlepick
