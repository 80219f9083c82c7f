// sawSocketStreamer emulation (DESIGN B4): puts any RobotIo — in firmware_sim the simulated arm —
// behind the dVRK's JSON-over-UDP protocol, so that the `dvrk` backend is tested over real
// sockets. A plain object stepped by its owner, so tests can drive it in process.
//
// Each step(now):
//  1. calls robot.read(now);
//  2. drains every pending datagram (non-blocking; at most kMaxDatagramsPerStep), decodes it with
//     crtk_json::decode_command and delivers a valid command to the RobotIo at once (the command
//     call, then robot.write(now)), so commands take effect one by one in arrival order, as
//     sawSocketStreamer calls the arm per datagram. Malformed, oversized, wrong-length or
//     non-finite datagrams are counted and never applied; a datagram that decodes also makes its
//     sender the stream destination ("replies to the last sender") — garbage cannot steal the
//     stream;
//  3. calls robot.write(now) (the arm's watchdog wants one per cycle, command or not);
//  4. every `stream_period` sends measured_js, setpoint_js, measured_cp, setpoint_cp,
//     jaw/measured_js, jaw/setpoint_js and operating_state, one item per datagram, to the
//     destination; operating_state also goes out as soon as it changes. Its Timestamp is `now`.
//
// Optional fault injection, seeded and so repeatable. On the sending side: drop a datagram, send
// it twice, or delay it by one stream period so that it arrives after the next period's items —
// an old measured_js after a newer one, which the client must ignore. On the receiving side (the
// command direction): drop a received command, apply it twice, or hold it back and apply it
// after the next command (or one step later when none comes) — an old servo_jp goal after a
// newer one, as a reordering network would deliver it to the dVRK, which has no sequence numbers.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "core/status.h"
#include "core/time.h"
#include "robot_io/robot_io.h"

namespace needlepick {

struct UdpStreamerConfig {
  /// Address and UDP port to listen on. Defaults 127.0.0.1 and 48051 (dVRK's PSM1 example);
  /// port 0 picks a free one (see UdpStreamer::local_port).
  std::string host = "127.0.0.1";
  int port = 48051;
  /// Period of the state stream. Default 10 ms, as the dVRK example.
  Duration stream_period = std::chrono::milliseconds(10);
  /// Fault injection, each a probability in [0, 1] per sent datagram. Default 0.
  double drop_probability = 0.0;
  double duplicate_probability = 0.0;
  double reorder_probability = 0.0;  // delay by one stream period
  /// The same, per received command datagram. Default 0.
  double command_drop_probability = 0.0;
  double command_duplicate_probability = 0.0;
  double command_reorder_probability = 0.0;  // apply after the next command
  /// Seed of the fault injection. Default 1.
  std::uint64_t seed = 1;
};

struct UdpStreamerCounters {
  std::uint64_t datagrams_received = 0;
  /// Valid commands the RobotIo accepted.
  std::uint64_t commands_applied = 0;
  /// Valid commands the RobotIo refused (e.g. servo_jp while DISABLED).
  std::uint64_t commands_refused = 0;
  /// Malformed, oversized, wrong-length or non-finite datagrams; never applied.
  std::uint64_t datagrams_rejected = 0;
  std::uint64_t datagrams_sent = 0;
  std::uint64_t send_errors = 0;
  std::uint64_t receive_errors = 0;
  /// Fault injection.
  std::uint64_t injected_drops = 0;
  std::uint64_t injected_duplicates = 0;
  std::uint64_t injected_reorders = 0;
  std::uint64_t injected_command_drops = 0;
  std::uint64_t injected_command_duplicates = 0;
  std::uint64_t injected_command_reorders = 0;
  /// robot.read()/write() calls that returned an error.
  std::uint64_t robot_errors = 0;
  /// State items the codec refused to encode (non-finite values); never put on the wire.
  std::uint64_t encode_errors = 0;
};

class UdpStreamer {
 public:
  static constexpr std::size_t kMaxDatagramsPerStep = 1024;

  /// `robot` must outlive the streamer and be configured and active.
  UdpStreamer(RobotIo& robot, UdpStreamerConfig cfg);
  ~UdpStreamer();
  UdpStreamer(const UdpStreamer&) = delete;
  UdpStreamer& operator=(const UdpStreamer&) = delete;

  /// Binds the socket; an error names the address.
  Status open();
  /// Bound port after open() (0 before).
  std::uint16_t local_port() const;

  /// One cycle at `now` (the RobotIo's clock). Never blocks or throws; returns the first error
  /// of the cycle, after doing everything else.
  Status step(Timestamp now);

  const UdpStreamerCounters& counters() const { return counters_; }
  /// Why the last datagram was rejected or refused ("" if none was).
  const std::string& last_rejection() const { return last_rejection_; }
  /// True once some sender has sent a valid command.
  bool has_destination() const;

 private:
  struct Impl;  // socket, destination, fault-injection state

  void receive_commands(Timestamp now);
  /// Decodes one received datagram and applies it (the command path of step 2).
  void handle_command(std::string_view datagram, Timestamp now);
  void stream_state(Timestamp now, bool full);
  void emit(std::string datagram);
  void send_raw(const std::string& datagram);

  RobotIo& robot_;
  UdpStreamerConfig cfg_;
  std::unique_ptr<Impl> impl_;
  UdpStreamerCounters counters_;
  std::string last_rejection_;
  std::optional<Timestamp> next_stream_;
  std::optional<OperatingStateReport> last_sent_operating_state_;
};

}  // namespace needlepick
