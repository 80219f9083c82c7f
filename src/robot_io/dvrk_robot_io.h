// The `dvrk` RobotIo backend: a client of dVRK's sawSocketStreamer (JSON over UDP, DESIGN A4).
//
// Protocol, as the streamer speaks it: one CRTK item per datagram (crtk_json.h), streamed every
// period (10 ms in the dVRK example) to the last address that sent it a command; no acks, no
// sequence numbers. So this client
//  * registers itself: activate() sends `{"hold":""}` — the one command that is harmless in any
//    state — so that the streamer learns our address; while the robot is silent (stale), write()
//    repeats that `hold` every kRegisterInterval when nothing else was sent, so that a restarted
//    streamer finds us again (and a silent arm is told to stop, the safe reaction);
//  * drains every pending datagram in read(now) without blocking (non-blocking socket, receive
//    until would_block; at most kMaxDatagramsPerRead per call so a flood cannot stall the
//    caller) and applies, per item kind, only one newer than the newest applied (robot
//    Timestamp), so loss, duplication and reordering never move state backwards;
//  * accepts datagrams from the configured robot endpoint only; malformed ones are counted in
//    `messages_rejected` and never applied (all-or-nothing per datagram);
//  * declares the robot stale when no new state item arrived for `stale_after` (default 50 ms,
//    measured on the caller's clock): `state().stale` becomes true, read() returns kStale and
//    `stale_transitions` counts fresh → stale changes. After a silence of kOrderingResetSilence
//    the timestamp ordering is reset, because a restarted dVRK restarts its clock (far longer
//    than any reordering delay, so it cannot let an old datagram through).
//
// Commands are latched and sent by the next write(now): queued state commands first (up to
// kMaxQueuedStateCommands, in order), then the latest motion command (servo_jp, move_jp or hold;
// the newest replaces an unsent one), then the latest jaw/servo_jp. Motion commands are refused
// unless the robot is fresh (kStale otherwise) and ENABLED and homed (kFault otherwise, as the
// sim backend) — the dVRK would ignore them anyway, and control must not act on a stale robot.
// `hold` is always latched.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "robot_io/crtk_json.h"
#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick {

/// Counters specific to the UDP protocol, beyond RobotIoCounters.
/// (Duplicated and reordered items are counted in RobotIoCounters.)
struct DvrkProtocolCounters {
  /// Datagrams from an address other than the robot's (also counted as rejected).
  std::uint64_t foreign = 0;
  /// Socket errors on receive or send other than would_block.
  std::uint64_t socket_errors = 0;
  /// `hold` datagrams sent to (re)register with the streamer.
  std::uint64_t registrations = 0;
};

class DvrkRobotIo final : public RobotIo {
 public:
  /// Repeat of the registration `hold` while the robot is silent.
  static constexpr Duration kRegisterInterval = std::chrono::milliseconds(100);
  /// Silence after which robot timestamps may restart from zero.
  static constexpr Duration kOrderingResetSilence = std::chrono::seconds(1);
  static constexpr std::size_t kMaxDatagramsPerRead = 4096;
  static constexpr std::size_t kMaxQueuedStateCommands = 4;

  explicit DvrkRobotIo(DvrkRobotIoConfig cfg);
  ~DvrkRobotIo() override;
  DvrkRobotIo(const DvrkRobotIo&) = delete;
  DvrkRobotIo& operator=(const DvrkRobotIo&) = delete;

  /// Resolves the robot address and binds the local UDP socket (to 127.0.0.1 when the robot is
  /// on loopback, otherwise to all interfaces) on `local_port`.
  Status configure() override;
  /// Sends the registration `hold` and starts accepting state.
  Status activate() override;
  /// Sends `hold`, drops unsent commands and stops; configure() state is kept.
  Status deactivate() override;

  Status read(Timestamp now) override;
  Status write(Timestamp now) override;

  const RobotState& state() const override { return state_; }
  RobotIoCounters counters() const override { return counters_; }
  const DvrkProtocolCounters& protocol_counters() const { return protocol_; }
  /// Why the last rejected datagram was rejected ("" if none was).
  const std::string& last_rejection() const { return last_rejection_; }
  /// Local UDP port after configure() (0 before).
  std::uint16_t local_port() const;

  Status state_command(StateCommand command) override;
  Status servo_jp(const JointPositions& goal) override;
  Status jaw_servo_jp(double goal_rad) override;
  Status move_jp(const JointPositions& goal) override;
  Status hold() override;

  std::string_view backend() const override { return "dvrk"; }

 private:
  struct Socket;  // Boost.Asio stays out of this header.

  /// Applies one decoded item; false when it was older than or equal to the newest of its kind.
  bool apply(const crtk_json::RobotItem& item);
  bool is_newer(std::optional<Timestamp>& newest, Timestamp stamp);
  Status check_motion_allowed(std::string_view what) const;
  Status send(const crtk_json::CommandItem& command);

  DvrkRobotIoConfig cfg_;
  std::unique_ptr<Socket> socket_;
  bool active_ = false;

  RobotState state_;
  RobotIoCounters counters_;
  DvrkProtocolCounters protocol_;
  std::string last_rejection_;

  // Newest applied robot timestamp per item kind.
  std::optional<Timestamp> newest_measured_js_;
  std::optional<Timestamp> newest_setpoint_js_;
  std::optional<Timestamp> newest_measured_cp_;
  std::optional<Timestamp> newest_setpoint_cp_;
  std::optional<Timestamp> newest_jaw_measured_;
  std::optional<Timestamp> newest_jaw_setpoint_;
  std::optional<Timestamp> newest_operating_state_;
  bool received_any_ = false;

  // Latched commands.
  std::array<StateCommand, kMaxQueuedStateCommands> queued_state_commands_{};
  std::size_t queued_state_count_ = 0;
  std::optional<crtk_json::CommandItem> pending_motion_;
  std::optional<double> pending_jaw_rad_;
  std::optional<Timestamp> last_send_;
};

/// The `dvrk` backend for the factory.
std::unique_ptr<RobotIo> make_dvrk_robot_io(const DvrkRobotIoConfig& cfg);

}  // namespace needlepick
