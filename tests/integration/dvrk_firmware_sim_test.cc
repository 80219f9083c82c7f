// The dvrk backend against the real build/bin/firmware_sim over loopback UDP, in upstream
// sawSocketStreamer's topology (docs/dvrk.md): firmware_sim's streamers send to the "ip"/"port" of
// their configuration files, from unbound (ephemeral) sockets, and the client binds those ports.
// Enable and home through the system streamer, servo a trajectory and read it back; with injected
// loss, duplication and reordering in both directions the client stays consistent and still
// reaches a joint goal; garbage sent to the streamer changes nothing on the arm; a streamer
// configured as upstream's PSM1 example is named as lacking items and gets nothing at all; a
// `state_command` string sent by hand is ignored by the arm. Also reports the datagram rates and
// the bring-up time. Everything binds 127.0.0.1; the simulator is always killed at the end of the
// test (ChildProcess). Waits are for events with generous timeouts.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <catch2/catch.hpp>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <numbers>
#include <optional>
#include <random>
#include <sstream>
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
const std::filesystem::path kArmStreamer =
    std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "dvrk" / "streamer-PSM1.json";
const std::filesystem::path kSystemStreamer =
    std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "dvrk" / "streamer-system.json";
const std::filesystem::path kUpstreamArmStreamer = std::filesystem::path(NEEDLEPICK_SOURCE_DIR) /
                                                   "tests" / "data" / "dvrk" /
                                                   "streamerPSM1-upstream.json";

/// A streamer configuration file (upstream's format: C comments allowed).
nlohmann::json read_streamer_json(const std::filesystem::path& file) {
  std::ifstream in(file);
  REQUIRE(in.good());
  std::stringstream text;
  text << in.rdbuf();
  nlohmann::json j = nlohmann::json::parse(text.str(), nullptr, /*allow_exceptions=*/false,
                                           /*ignore_comments=*/true);
  REQUIRE(j.is_object());
  return j;
}

/// Holds a UDP port on 127.0.0.1 until a streamer's first datagram shows where it sends from.
/// Close-on-exec (unlike UdpTestPeer's Asio socket), so that firmware_sim, forked while it is
/// open, does not inherit it and keep the port bound after it is handed to the client.
class PortHolder {
 public:
  PortHolder() : fd_(::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0)) {
    REQUIRE(fd_ >= 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    REQUIRE(::bind(fd_, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0);
    socklen_t n = sizeof a;
    REQUIRE(::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &n) == 0);
    port_ = ntohs(a.sin_port);
  }
  ~PortHolder() { ::close(fd_); }
  PortHolder(const PortHolder&) = delete;
  PortHolder& operator=(const PortHolder&) = delete;

  std::uint16_t port() const { return port_; }
  /// The source port of the first datagram that arrives within `timeout` (0 if none does).
  std::uint16_t first_sender_port(std::chrono::milliseconds timeout) {
    pollfd p{fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(timeout.count())) <= 0) return 0;
    char buffer[2048];
    sockaddr_in from{};
    socklen_t n = sizeof from;
    if (::recvfrom(fd_, buffer, sizeof buffer, 0, reinterpret_cast<sockaddr*>(&from), &n) < 0) {
      return 0;
    }
    return ntohs(from.sin_port);
  }

 private:
  int fd_;
  std::uint16_t port_ = 0;
};

/// Writes `j` to a fresh file in the temporary directory, removed by the returned guard.
class TempFile {
 public:
  TempFile(const nlohmann::json& j, const std::string& stem) {
    static int counter = 0;
    path_ = std::filesystem::temp_directory_path() /
            ("needlepick_" + stem + "_" + std::to_string(::getpid()) + "_" +
             std::to_string(counter++) + ".json");
    std::ofstream(path_) << j.dump(2);
  }
  ~TempFile() {
    std::error_code ec;
    std::filesystem::remove(path_, ec);
  }
  TempFile(const TempFile&) = delete;
  TempFile& operator=(const TempFile&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

/// Adds a write command to a streamer configuration (e.g. state_command, which needlepick's own
/// streamer-PSM1.json does not list).
void add_write_command(nlohmann::json& streamer, const std::string& name, const std::string& type) {
  streamer["write-commands"].push_back({{"name", name}, {"type", type}});
}

struct SessionOptions {
  std::vector<std::string> sim_args;
  /// The arm streamer's configuration; its "port" is rewritten to the client's.
  std::filesystem::path arm_streamer = kArmStreamer;
  std::function<void(nlohmann::json&)> edit_arm;
  /// With the system streamer (power_on, home, power_off), as config/dvrk/.
  bool system_streamer = true;
};

// One client session against one firmware_sim child, driven at 1 kHz on the steady clock. Every
// tick checks that the client's view is consistent: read() says kStale exactly when state()
// says stale, stale means more than stale_after since the last fresh state, and the robot
// timestamp of measured_js never goes backwards.
class Session {
 public:
  explicit Session(const SessionOptions& options) {
    // The streamers send to the ports of their files; the client binds them. A PortHolder
    // holds each port first, so that the streamers' source ports (where commands go) can be
    // learnt from their first datagrams, then hands it to the client. A free port can be taken
    // in between: retry with another.
    for (int attempt = 0; attempt < 3; ++attempt) {
      std::optional<PortHolder> arm_peer;
      std::optional<PortHolder> system_peer;
      arm_peer.emplace();
      nlohmann::json arm = read_streamer_json(options.arm_streamer);
      arm["port"] = std::to_string(arm_peer->port());
      if (options.edit_arm) options.edit_arm(arm);
      arm_file_ = std::make_unique<TempFile>(arm, "streamer_arm");
      std::vector<std::string> args = {"--streamer-config", arm_file_->path().string()};
      if (options.system_streamer) {
        system_peer.emplace();
        nlohmann::json system = read_streamer_json(kSystemStreamer);
        system["port"] = std::to_string(system_peer->port());
        system_file_ = std::make_unique<TempFile>(system, "streamer_system");
        args.push_back("--system-streamer-config");
        args.push_back(system_file_->path().string());
      }
      args.insert(args.end(), options.sim_args.begin(), options.sim_args.end());
      sim_ = std::make_unique<ChildProcess>(kFirmwareSim, args);

      // Alive and configured, firmware_sim streams at once.
      arm_source_port_ = arm_peer->first_sender_port(10s);
      REQUIRE(arm_source_port_ != 0);
      arm_listen_port_ = arm_peer->port();
      if (system_peer) {
        system_source_port_ = system_peer->first_sender_port(10s);
        REQUIRE(system_source_port_ != 0);
        system_listen_port_ = system_peer->port();
      }
      arm_peer.reset();
      system_peer.reset();

      DvrkRobotIoConfig cfg;
      cfg.arm_listen = "127.0.0.1:" + std::to_string(arm_listen_port_);
      if (options.system_streamer) {
        cfg.system_listen = "127.0.0.1:" + std::to_string(system_listen_port_);
      }
      cfg.stale_after = stale_after_;
      client_ = std::make_unique<DvrkRobotIo>(cfg);
      if (const Status s = client_->configure(); !s.is_ok()) {
        WARN("configure: " << s.message());  // the port was taken meanwhile
        continue;
      }
      REQUIRE(client_->arm_port() == arm_listen_port_);
      REQUIRE(client_->activate().is_ok());
      if (run_until([&] { return !client_->state().stale; }, 10s)) return;
      REQUIRE(!sim_->running());  // alive but silent would be a real failure
      client_.reset();
    }
    FAIL("could not start a firmware_sim session");
  }

  DvrkRobotIo& client() { return *client_; }
  /// The streamers' source ports: where they take commands.
  std::uint16_t arm_source_port() const { return arm_source_port_; }
  std::uint16_t system_source_port() const { return system_source_port_; }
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

  /// enable + home (the system streamer's power_on + home). The datagrams have no acks and a
  /// lossy link can drop them: repeated, as needlepick's bring-up does, while the arm shows no
  /// sign of having got them (DISABLED and not powering, or ENABLED, not homed and not homing).
  bool enable_and_home() {
    // The emulated arm starts cold (never powered: no valid joints yet), as a dVRK does; power
    // and homing go once it and the system streamer have been heard.
    REQUIRE(run_until(
        [&] {
          return !client_->state().stale && client_->state().operating_state_received &&
                 client_->protocol_counters().system_received > 0;
        },
        10s));
    const Timestamp t0 = clock_.now();
    request(StateCommand::kEnable);
    request(StateCommand::kHome);
    Timestamp sent = t0;
    const bool ok = run_until(
        [&] {
          if (ready()) return true;
          const OperatingStateReport& op = client_->state().operating_state;
          if (clock_.now() - sent < 500ms || op.is_busy || client_->state().stale) return false;
          if (op.state == OperatingState::kDisabled) {
            request(StateCommand::kEnable);
            request(StateCommand::kHome);
            ++bringup_repeats_;
          } else if (op.state == OperatingState::kEnabled && !op.is_homed) {
            request(StateCommand::kHome);
            ++bringup_repeats_;
          }
          sent = clock_.now();
          return false;
        },
        30s);
    bringup_s_ = to_seconds(clock_.now() - t0);
    return ok;
  }

  void request(StateCommand c) {
    const Status s = client_->state_command(c);
    INFO(state_command_name(c) << ": " << s.message());
    REQUIRE(s.is_ok());
  }

  bool ready() const {
    const OperatingStateReport& op = client_->state().operating_state;
    return !client_->state().stale && client_->state().link_problem.empty() &&
           op.state == OperatingState::kEnabled && op.is_homed && !op.is_busy;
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
  double bringup_s() const { return bringup_s_; }
  int bringup_repeats() const { return bringup_repeats_; }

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
  std::unique_ptr<TempFile> arm_file_;
  std::unique_ptr<TempFile> system_file_;
  std::unique_ptr<ChildProcess> sim_;
  std::unique_ptr<DvrkRobotIo> client_;
  std::uint16_t arm_listen_port_ = 0;
  std::uint16_t system_listen_port_ = 0;
  std::uint16_t arm_source_port_ = 0;
  std::uint16_t system_source_port_ = 0;
  Timestamp newest_stamp_{-1};
  JointPositions last_goal_;
  std::uint64_t ticks_ = 0;
  std::uint64_t inconsistent_ = 0;
  std::uint64_t backwards_ = 0;
  std::uint64_t stale_ticks_ = 0;
  std::uint64_t servo_refused_ = 0;
  double bringup_s_ = 0.0;
  int bringup_repeats_ = 0;
};

bool near(const JointPositions& a, const JointPositions& b, double tol_rad, double tol_m) {
  for (int i = 0; i < kPsmJointCount; ++i) {
    const double tol = i == kInsertionJoint ? tol_m : tol_rad;
    if (std::abs(a[i] - b[i]) > tol) return false;
  }
  return true;
}

std::uint64_t count(const nlohmann::json& summary, const char* key) {
  INFO("firmware_sim summary has no " << key << ": " << summary.dump());
  REQUIRE(summary.contains(key));
  return summary[key].get<std::uint64_t>();
}

/// The operating states in the arm stream that `peer` receives from `from_port` over `window`.
std::vector<std::string> operating_states_received(UdpTestPeer& peer, std::uint16_t from_port,
                                                   Duration window) {
  std::vector<std::string> states;
  const auto end = std::chrono::steady_clock::now() + window;
  while (std::chrono::steady_clock::now() < end) {
    const std::optional<std::string> d = peer.try_receive();
    if (!d) {
      std::this_thread::sleep_for(200us);
      continue;
    }
    if (peer.last_sender().port() != from_port) continue;
    const nlohmann::json j = nlohmann::json::parse(*d, nullptr, false);
    if (j.is_object() && j.contains("operating_state") && j["operating_state"].is_object()) {
      states.push_back(j["operating_state"].value("State", std::string("?")));
    }
  }
  return states;
}

SessionOptions sim_args(std::vector<std::string> args) {
  SessionOptions o;
  o.sim_args = std::move(args);
  return o;
}

}  // namespace

TEST_CASE("firmware_sim: --help and bad arguments", "[integration][firmware_sim]") {
  ChildProcess help(kFirmwareSim, {"--help"});
  REQUIRE(help.wait(10s) == 0);
  CHECK_THAT(help.stdout_text(), Catch::Matchers::Contains("--streamer-config FILE"));
  CHECK_THAT(help.stdout_text(), Catch::Matchers::Contains("--system-streamer-config FILE"));

  ChildProcess missing(kFirmwareSim, {"--seed", "3"});
  REQUIRE(missing.wait(10s) == 2);
  const auto error = nlohmann::json::parse(missing.stdout_text(), nullptr, false);
  REQUIRE(error.is_object());
  CHECK(error["error"]["code"] == "invalid_argument");

  ChildProcess bad_probability(kFirmwareSim,
                               {"--streamer-config", kArmStreamer.string(), "--drop", "2"});
  CHECK(bad_probability.wait(10s) == 2);

  // A read command the arm does not provide is a configuration error, named.
  nlohmann::json unknown = read_streamer_json(kArmStreamer);
  unknown["read-commands"].push_back({{"name", "no_such_command"}, {"type", "prmStateJoint"}});
  const TempFile unknown_file(unknown, "streamer_unknown");
  ChildProcess bad_config(kFirmwareSim, {"--streamer-config", unknown_file.path().string()});
  REQUIRE(bad_config.wait(10s) == 1);
  const auto config_error = nlohmann::json::parse(bad_config.stdout_text(), nullptr, false);
  REQUIRE(config_error.is_object());
  CHECK(config_error["error"]["code"] == "config");
  CHECK_THAT(config_error["error"]["message"].get<std::string>(),
             Catch::Matchers::Contains("no_such_command"));
}

TEST_CASE("dvrk backend drives firmware_sim over UDP", "[integration][dvrk]") {
  Session session(sim_args({"--seed", "1"}));
  DvrkRobotIo& client = session.client();
  CHECK(client.state().operating_state.state == OperatingState::kDisabled);  // as it starts
  REQUIRE(session.enable_and_home());
  WARN("bring-up (power_on + home through the system streamer) took "
       << session.bringup_s() << " s, " << session.bringup_repeats() << " repeats");
  CHECK(client.protocol_counters().system_commands_sent >= 2);
  CHECK(client.state().link_problem.empty());

  const RobotIoCounters before = client.counters();
  const std::uint64_t servo_before = client.servo_sent();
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
  CHECK(client.protocol_counters().foreign == 0);

  const double state_rate =
      static_cast<double>(after.messages_received - before.messages_received) / elapsed_s;
  const double command_rate =
      static_cast<double>(after.commands_sent - before.commands_sent) / elapsed_s;
  const double servo_rate = static_cast<double>(client.servo_sent() - servo_before) / elapsed_s;
  // Rates are reported, not asserted (no timing verdicts); the accounting must add up exactly.
  CHECK(after.messages_received > before.messages_received);

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(count(summary, "datagrams_rejected") == 0);
  CHECK(count(summary, "state_commands_ignored") == 0);
  CHECK(count(summary, "commands_applied") + count(summary, "commands_refused") ==
        count(summary, "datagrams_received"));
  CHECK(count(summary, "commands_applied") > 0);
  CHECK(count(summary, "system_commands") >= 2);
  CHECK(count(summary, "servo_jp_executed") > 0);
  CHECK(count(summary, "servo_jp_executed") <= client.servo_sent());
  const double uptime_s = summary["uptime_s"].get<double>();
  WARN("UDP rates while servoing (control loop at 1 kHz, default servo_rate_hz): "
       << state_rate << " state datagrams/s received, " << command_rate << " commands/s sent ("
       << servo_rate << " servo_jp/s); firmware_sim: "
       << static_cast<double>(count(summary, "datagrams_sent")) / uptime_s
       << " datagrams/s sent over " << uptime_s << " s, " << count(summary, "periods")
       << " periods, " << count(summary, "servo_jp_executed") << " servo_jp executed of "
       << client.servo_sent() << " sent; max |measured - commanded| " << max_error
       << " (rad/m) on a 3 s cosine");

  // With the simulator gone the client reports a silent robot.
  REQUIRE(session.run_until([&] { return client.state().stale; }, 2s));
  CHECK(client.read(session.now()).code() == StatusCode::kStale);
  CHECK(client.counters().stale_transitions >= 1);

  // The link thread publishes its counters after each round: compare them once it has
  // stopped (deactivate joins it), not while a datagram may be sent but not yet counted.
  REQUIRE(client.deactivate().is_ok());
  CHECK(count(summary, "datagrams_received") <= client.counters().commands_sent);
  CHECK(count(summary, "datagrams_sent") >= client.counters().messages_received);
}

TEST_CASE("dvrk backend stays consistent under loss, duplication and reordering",
          "[integration][dvrk][faults]") {
  SessionOptions options;
  options.sim_args = {"--seed",
                      "7",
                      "--drop",
                      "0.2",
                      "--reorder",
                      "0.1",
                      "--duplicate",
                      "0.1",
                      "--command-drop",
                      "0.2",
                      "--command-reorder",
                      "0.1",
                      "--command-duplicate",
                      "0.1"};
  Session session(options);
  DvrkRobotIo& client = session.client();
  REQUIRE(session.enable_and_home());
  WARN("bring-up over the lossy link took " << session.bringup_s() << " s, "
                                            << session.bringup_repeats() << " repeats");

  // A joint goal by move_jp (the dVRK plans the trajectory), repeated while the arm shows no
  // sign of having got it (the command can be lost) ...
  const JointPositions goal{0.3, -0.2, 0.1, 0.5, 0.2, -0.2};
  std::optional<Timestamp> sent;
  bool moved = false;
  const bool reached = session.run_until(
      [&] {
        const RobotState& st = client.state();
        moved = moved || st.operating_state.is_busy;
        if (session.ready() && near(st.measured_js.position, goal, 3e-3, 3e-4)) return true;
        if (!moved && (!sent || session.now() - *sent > 1s) && client.move_jp(goal).is_ok()) {
          sent = session.now();
        }
        return false;
      },
      20s);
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
  CHECK(session.inconsistent() == 0);
  CHECK(session.backwards() == 0);
  CHECK(p.out_of_order > 0);  // the faults did happen and were ignored
  CHECK(p.duplicates > 0);
  CHECK(client.counters().messages_rejected == 0);

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(count(summary, "injected_drops") > 0);
  CHECK(count(summary, "injected_reorders") > 0);
  CHECK(count(summary, "injected_duplicates") > 0);
  CHECK(count(summary, "injected_command_drops") > 0);
  CHECK(count(summary, "injected_command_reorders") > 0);
  CHECK(count(summary, "injected_command_duplicates") > 0);
  CHECK(count(summary, "datagrams_rejected") == 0);
  WARN(
      "under 20% drop, 10% duplicate, 10% reorder of the stream and 20% drop, 10% duplicate, "
      "10% reorder of the commands: "
      << p.out_of_order << " out-of-order and " << p.duplicates << " duplicate items ignored, "
      << client.counters().stale_transitions << " stale episodes, " << session.stale_ticks()
      << " stale ticks of " << session.ticks() << ", " << session.servo_refused()
      << " servo_jp refused while stale; firmware_sim dropped "
      << count(summary, "injected_command_drops") << " of " << count(summary, "datagrams_received")
      << " commands; max |measured - commanded| " << max_error);
}

TEST_CASE("garbage datagrams sent to firmware_sim change nothing", "[integration][dvrk][hostile]") {
  Session session(sim_args({"--seed", "3"}));
  DvrkRobotIo& client = session.client();
  REQUIRE(session.enable_and_home());
  session.idle(200ms);  // let the arm settle
  const JointPositions before = client.state().measured_js.position;

  // Each datagram has exactly one item the streamer rejects (no parse, no deserialisation, or a
  // command its configuration does not list, such as servo_jf and state_command here).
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
      R"({"servo_jf":{"Goal":[0.5,0,0.1,0,0,0]}})",
      R"({"jaw/servo_jp":{"Goal":[0.5,0.5]}})",
      R"({"state_command":"disable "})",
      R"({"state_command":"DISABLE"})",
      R"({"hold":"","state_command":"disable"})",  // hold runs: the arm at rest stays
      R"([{"state_command":"disable"}])",
      R"({"power_off":""})",  // a system command, on the arm's streamer
  };
  std::mt19937_64 rng(99);
  for (int i = 0; i < 40; ++i) {
    std::string noise(1 + rng() % 900, '\0');
    for (char& c : noise) c = static_cast<char>(rng() & 0xff);
    garbage.push_back(noise);
  }

  UdpTestPeer attacker;
  for (const std::string& d : garbage) {
    attacker.send_to(d, session.arm_source_port());
    session.tick();
  }
  session.idle(300ms);
  // As upstream (osaSocket::Receive), every datagram received re-targets the stream to its
  // sender, even one that does not parse: the attacker now gets it, and the client is starved.
  const std::vector<std::string> states =
      operating_states_received(attacker, session.arm_source_port(), 100ms);
  CHECK(!states.empty());
  for (const std::string& s : states) CHECK(s == "ENABLED");
  CHECK(session.run_until([&] { return client.state().stale; }, 2s));
  // The client takes it back by sending a command that changes nothing on an arm at rest.
  REQUIRE(client.hold().is_ok());
  CHECK(session.run_until([&] { return session.ready(); }, 5s));
  (void)attacker.drain(50ms);
  CHECK(attacker.drain(100ms).empty());

  const RobotState& st = client.state();
  CHECK(near(st.measured_js.position, before, 1e-3, 1e-4));
  CHECK(st.operating_state.state == OperatingState::kEnabled);
  CHECK(st.operating_state.is_homed);

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(count(summary, "datagrams_rejected") == garbage.size());
  CHECK(count(summary, "state_commands_ignored") == 0);  // not listed: rejected
}

TEST_CASE("a state_command string sent by hand to firmware_sim's streamer is ignored",
          "[integration][dvrk][hostile]") {
  // Even with state_command listed in the arm streamer's write-commands, the std::string payload
  // cannot pass through the streamer: the arm gets "" and only warns (as a real dVRK).
  SessionOptions options;
  options.sim_args = {"--seed", "5"};
  options.edit_arm = [](nlohmann::json& arm) {
    add_write_command(arm, "state_command", "std::string");
  };
  Session session(options);
  DvrkRobotIo& client = session.client();
  REQUIRE(session.run_until(
      [&] { return !client.state().stale && client.state().operating_state_received; }, 5s));
  REQUIRE(client.state().operating_state.state == OperatingState::kDisabled);

  UdpTestPeer hand;
  for (const char* d : {R"({"state_command":"enable"})", R"({"state_command":"home"})",
                        R"({"state_command":"enable"})"}) {
    hand.send_to(d, session.arm_source_port());
    session.idle(100ms);
  }
  session.idle(1s);  // long enough for an enable to power the arm, were it obeyed
  // The stream now goes to the hand sender (any datagram re-targets it): the arm as it is.
  const std::vector<std::string> states =
      operating_states_received(hand, session.arm_source_port(), 200ms);
  REQUIRE(!states.empty());
  for (const std::string& s : states) CHECK(s == "DISABLED");

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(count(summary, "state_commands_ignored") == 3);
  CHECK(count(summary, "commands_applied") == 0);
  CHECK(count(summary, "system_commands") == 0);
  CHECK(count(summary, "datagrams_rejected") == 0);
}

TEST_CASE("a streamer configured as upstream's PSM1 example gets nothing and is named lacking",
          "[integration][dvrk]") {
  // tests/data/dvrk/streamerPSM1-upstream.json: no setpoint_js, no local/measured_cp, and
  // operating_state only as an event (which fires on change only, so never for an arm at rest).
  SessionOptions options;
  options.sim_args = {"--seed", "2"};
  options.arm_streamer = kUpstreamArmStreamer;
  options.system_streamer = false;
  Session session(options);
  DvrkRobotIo& client = session.client();
  CHECK(!client.talking());
  CHECK(client.state_command(StateCommand::kEnable).code() == StatusCode::kFailedPrecondition);
  CHECK(client.state_command(StateCommand::kHome).code() == StatusCode::kFailedPrecondition);

  const bool named = session.run_until(
      [&] { return client.state().link_problem.find("does not send") != std::string::npos; }, 10s);
  const std::string problem = client.state().link_problem;
  INFO("link_problem: " << problem);
  REQUIRE(named);
  WARN("upstream's PSM1 example streamer: link_problem \"" << problem << "\"");
  CHECK_THAT(problem, Catch::Matchers::Contains("setpoint_js"));
  CHECK_THAT(problem, Catch::Matchers::Contains("local/measured_cp"));
  CHECK_THAT(problem, Catch::Matchers::Contains("operating_state"));
  CHECK_THAT(problem, Catch::Matchers::Contains("read-commands"));
  // The items it does send are not named.
  CHECK(problem.find("jaw/measured_js") == std::string::npos);
  CHECK(problem.find("jaw/setpoint_js") == std::string::npos);

  // Nothing at all goes out, whatever the caller asks.
  CHECK(client.hold().code() == StatusCode::kUnavailable);
  CHECK(client.servo_jp(client.state().measured_js.position).code() != StatusCode::kOk);
  CHECK(client.jaw_servo_jp(0.1).code() != StatusCode::kOk);
  session.idle(500ms);
  CHECK(!client.talking());
  CHECK(client.counters().commands_sent == 0);
  CHECK(client.servo_sent() == 0);
  CHECK(client.state().operating_state_received == false);
  CHECK(client.read(session.now()).code() == StatusCode::kFailedPrecondition);

  const nlohmann::json summary = session.stop_sim();
  INFO(summary.dump());
  CHECK(count(summary, "datagrams_received") == 0);
  CHECK(count(summary, "datagrams_sent") > 0);
}

}  // namespace needlepick
