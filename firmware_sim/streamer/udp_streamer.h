// sawSocketStreamer emulation: puts any RobotIo — in firmware_sim the simulated arm — behind the
// dVRK's JSON-over-UDP bridge exactly as upstream's mtsSocketStreamer behaves (docs/dvrk.md), so
// that the `dvrk` backend is tested against the real topology over real sockets. A plain object
// stepped by its owner, so tests can drive it in process.
//
// Upstream behaviour emulated (jhu-saw/sawSocketStreamer mtsSocketStreamer.cpp, cisst osaSocket):
//  * configured by upstream's JSON file (StreamerConfig): "ip"/"port" is the *destination*;
//    "read-commands" [{name, type}] are sent every period, each as its own datagram
//    `{"<name>": <value>}\n`; "void-commands" [names] and "write-commands" [{name, type}] are
//    executed when they arrive; "write-events" [names] are forwarded when they fire
//    (operating_state: on change);
//  * the socket is never bound: the first send takes an ephemeral port, and a streamer that
//    never sends (no read command, no event) can never receive;
//  * every datagram received re-targets the stream to its sender (osaSocket::Receive), even one
//    that does not parse;
//  * each period: forward the queued events, send the read commands, then drain every pending
//    datagram and execute its items in key order (a burst of servo_jp: the last one wins);
//  * void commands ignore their payload; a write command whose payload does not deserialise is
//    logged and not executed; `state_command` (a std::string, which cisst cannot read from JSON)
//    arrives empty and the arm only warns: ignored with a warning;
//  * the optional system streamer serves the dVRK system's `Main` interface: void commands
//    power_on (enable every arm), home (enable if needed, then home) and power_off (disable),
//    and the read command calibration_mode (an mtsBool, which cisst serialises as null).
//
// The simulated arm itself (the RobotIo) is stepped at 1 kHz by step(); the streamer runs once
// per `period`. Optional fault injection, seeded and so repeatable: drop, duplicate or delay by
// one period each sent datagram; drop, apply twice, or hold back until after the next command
// each received command datagram.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/frames.h"
#include "core/status.h"
#include "core/time.h"
#include "firmware_sim/streamer/streamer_config.h"
#include "robot_io/robot_io.h"

namespace needlepick::sim_streamer {

struct StreamerFaults {
  /// Each a probability in [0, 1] per sent datagram. Default 0.
  double drop_probability = 0.0;
  double duplicate_probability = 0.0;
  double reorder_probability = 0.0;  // delay by one period
  /// The same, per received command datagram. Default 0.
  double command_drop_probability = 0.0;
  double command_duplicate_probability = 0.0;
  double command_reorder_probability = 0.0;  // apply after the next command
  std::uint64_t seed = 1;
};

struct UdpStreamerConfig {
  StreamerConfig arm;
  std::optional<StreamerConfig> system;
  /// The streamer's period (its constructor-arg "Period"). Default 10 ms, as upstream's example.
  Duration period = std::chrono::milliseconds(10);
  StreamerFaults faults;
};

struct UdpStreamerCounters {
  std::uint64_t datagrams_received = 0;
  /// Commands the RobotIo accepted / refused (e.g. servo_jp while DISABLED).
  std::uint64_t commands_applied = 0;
  std::uint64_t commands_refused = 0;
  /// Datagrams that did not parse, payloads that did not deserialise, names not configured.
  std::uint64_t datagrams_rejected = 0;
  /// `state_command` writes ignored (the string cannot pass), with a warning.
  std::uint64_t state_commands_ignored = 0;
  /// Commands executed on the system streamer (power_on, home, power_off).
  std::uint64_t system_commands = 0;
  std::uint64_t datagrams_sent = 0;
  std::uint64_t send_errors = 0;
  std::uint64_t receive_errors = 0;
  std::uint64_t injected_drops = 0;
  std::uint64_t injected_duplicates = 0;
  std::uint64_t injected_reorders = 0;
  std::uint64_t injected_command_drops = 0;
  std::uint64_t injected_command_duplicates = 0;
  std::uint64_t injected_command_reorders = 0;
  /// robot.read()/write() calls that returned an error.
  std::uint64_t robot_errors = 0;
  std::uint64_t encode_errors = 0;
  /// Streamer periods run, and servo_jp commands executed (figures for docs/dvrk.md).
  std::uint64_t periods = 0;
  std::uint64_t servo_jp_executed = 0;
};

class UdpStreamer {
 public:
  static constexpr std::size_t kMaxDatagramsPerPeriod = 4096;

  /// `robot` must outlive the streamer and be configured and active. Throws
  /// std::invalid_argument for a read command the emulation cannot serve or a bad probability.
  UdpStreamer(RobotIo& robot, UdpStreamerConfig cfg);
  ~UdpStreamer();
  UdpStreamer(const UdpStreamer&) = delete;
  UdpStreamer& operator=(const UdpStreamer&) = delete;

  /// Opens the (unbound) sockets and resolves the destinations.
  Status open();
  /// Ephemeral source ports after the first send (0 before).
  std::uint16_t arm_port() const;
  std::uint16_t system_port() const;

  /// One millisecond of the arm at `now` (its clock), and a streamer period when one is due.
  /// Never blocks or throws; returns the first error, after doing everything else.
  Status step(Timestamp now);

  const UdpStreamerCounters& counters() const { return counters_; }
  /// The last warning or rejection ("" if none).
  const std::string& last_warning() const { return last_warning_; }

  /// The arm's base frame in the emulation: `measured_cp` = X_base · `local/measured_cp` (a
  /// fixed setup-joint pose), so that a client reading the wrong one sees a wrong frame.
  static Pose base_frame();

 private:
  struct Endpoint;  // one streamer component: socket, destination, config

  void run_period(Timestamp now);
  void forward_events(Endpoint& e, Timestamp now);
  void send_read_commands(Endpoint& e, Timestamp now);
  void receive(Endpoint& e, Timestamp now);
  void execute(Endpoint& e, std::string_view datagram, Timestamp now);
  void execute_item(Endpoint& e, const std::string& name, const std::string& item_json,
                    Timestamp now);
  void emit(Endpoint& e, std::string datagram);
  void send_raw(Endpoint& e, const std::string& datagram);
  void warn(std::string message);

  RobotIo& robot_;
  UdpStreamerConfig cfg_;
  std::unique_ptr<Endpoint> arm_;
  std::unique_ptr<Endpoint> system_;
  struct Faults;
  std::unique_ptr<Faults> faults_;
  UdpStreamerCounters counters_;
  std::string last_warning_;
  std::optional<Timestamp> next_period_;
  std::optional<OperatingStateReport> last_event_state_;
  bool home_after_enable_ = false;
  // What a real arm streams before and between power (send_read_commands).
  std::optional<OperatingStateReport> last_op_;
  Timestamp op_stamp_{0};
  bool powered_once_ = false;
  bool tool_engaged_ = false;
  RobotState last_powered_;
};

}  // namespace needlepick::sim_streamer
