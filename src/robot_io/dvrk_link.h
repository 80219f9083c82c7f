// The network side of the `dvrk` backend: one non-real-time I/O thread that owns the UDP sockets
// and does every encoding, decoding and system call, so that the control thread only exchanges
// fixed-size values with it (a latest-value mailbox for state, a bounded queue for commands).
//
// Topology, as upstream's sawSocketStreamer works (docs/dvrk.md): a streamer component sends each
// of its read commands every period as its own datagram to its configured "ip"/"port" — the
// address this link binds (`arm_listen`, and `system_listen` for the system streamer) — from a
// socket it never binds (an ephemeral port), and it executes the commands that arrive on that
// same socket. So the link
//  * binds the listen addresses and accepts datagrams from the streamer host on any port;
//    datagrams from another host are counted (`foreign`) and dropped;
//  * sends each command to the source address of the latest valid state datagram of that
//    streamer (a command with no known destination is counted and dropped: nothing is sent
//    before the arm has spoken);
//  * applies, per item kind, only a state item newer than the newest applied (robot Timestamp),
//    so loss, duplication and reordering never move state backwards; after a silence of
//    kOrderingResetSilence the ordering restarts (a restarted dVRK restarts its clock);
//  * publishes a complete LinkState after every batch of datagrams.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <thread>

#include "core/latest_value.h"
#include "core/spsc_queue.h"
#include "core/status.h"
#include "core/time.h"
#include "robot_io/crtk_json.h"
#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick {

/// State items a streamer can send, as bits of LinkState::seen_items.
enum class DvrkItem : std::uint32_t {
  kMeasuredJs = 1u << 0,
  kSetpointJs = 1u << 1,
  kLocalMeasuredCp = 1u << 2,
  kLocalSetpointCp = 1u << 3,
  kMeasuredCp = 1u << 4,
  kSetpointCp = 1u << 5,
  kJawMeasuredJs = 1u << 6,
  kJawSetpointJs = 1u << 7,
  kOperatingState = 1u << 8,
};
inline constexpr std::uint32_t bit(DvrkItem item) { return static_cast<std::uint32_t>(item); }

/// Counters of the link, beyond RobotIoCounters.
struct DvrkProtocolCounters {
  /// Datagrams from a host other than the streamer host (dropped).
  std::uint64_t foreign = 0;
  /// Socket errors on receive or send other than would_block.
  std::uint64_t socket_errors = 0;
  /// Commands dropped because the streamer's address was not known yet.
  std::uint64_t no_destination = 0;
  /// Posts refused because the queue to the I/O thread was full (DvrkRobotIo keeps the command
  /// and posts it, or a newer one, on a later tick).
  std::uint64_t queue_full = 0;
  /// Valid datagrams from the system streamer (its heartbeat read command).
  std::uint64_t system_received = 0;
  /// Commands sent to the system streamer (power_on, home, power_off).
  std::uint64_t system_commands_sent = 0;
  /// Operating-state items received, and how many of them repeated the previous one (a read
  /// command repeats every period; an event comes only on change).
  std::uint64_t operating_state_items = 0;
  std::uint64_t operating_state_repeats = 0;
};

/// Everything the I/O thread knows, published as one value. Fixed size: copying it allocates
/// nothing beyond what RobotState's short strings need.
struct LinkState {
  RobotState robot;  // `stale`, `last_update` and `seq` are left to the caller
  RobotIoCounters counters;
  DvrkProtocolCounters protocol;
  /// Bits of DvrkItem seen since open().
  std::uint32_t seen_items = 0;
  /// measured_js as received: joint count and whether the names are the dVRK 2.x PSM's.
  int joint_count = 0;
  bool joint_names_known = false;
  /// The operating state was "UNDEFINED".
  bool operating_state_undefined = false;
  /// Increases with every applied (new) state item.
  std::uint64_t update_seq = 0;
  /// Increases with every valid datagram from the arm streamer, new or not: the streamer is
  /// alive (a DISABLED dVRK arm repeats the same measured_js, stamp and all, every period).
  std::uint64_t heard_seq = 0;
  /// The system streamer has been heard (its commands have a destination).
  bool system_heard = false;
  /// Why the last rejected datagram was rejected ("" if none was); truncated.
  std::array<char, 160> last_rejection{};
};

/// A command for the I/O thread to encode and send.
struct LinkCommand {
  enum class Kind : std::uint8_t {
    kServoJp,
    kMoveJp,
    kJawServoJp,
    kHold,
    kPowerOn,
    kHome,
    kPowerOff
  };
  Kind kind = Kind::kHold;
  std::array<double, kPsmJointCount> goal{};
  double jaw_rad = 0.0;
};

class DvrkLink {
 public:
  /// Silence after which robot timestamps may restart from zero.
  static constexpr Duration kOrderingResetSilence = std::chrono::seconds(1);
  static constexpr std::size_t kCommandQueueCapacity = 64;
  static constexpr std::size_t kMaxDatagramsPerBatch = 4096;

  explicit DvrkLink(DvrkRobotIoConfig cfg);
  ~DvrkLink();
  DvrkLink(const DvrkLink&) = delete;
  DvrkLink& operator=(const DvrkLink&) = delete;

  /// Resolves and binds the listen addresses; an error names the address and the field.
  Status open();
  /// Starts the I/O thread (after open()); stop() joins it. Both idempotent.
  void start();
  void stop();
  bool running() const { return thread_.joinable(); }

  /// Bound ports after open() (0 before, or without a system streamer).
  std::uint16_t arm_port() const;
  std::uint16_t system_port() const;

  // ---- Control-thread side (wait-free, allocation-free) ----
  /// The newest published state, if newer than the last one read.
  bool read_if_new(LinkState& out) { return state_.read_if_new(out); }
  /// Queues a command for the I/O thread and wakes it; false (and counted) when the queue is
  /// full.
  bool post(const LinkCommand& command);
  std::uint64_t queue_full() const { return queue_full_.load(std::memory_order_relaxed); }

 private:
  struct Sockets;  // Boost.Asio stays out of this header.

  void run();
  void receive_arm(LinkState& s, Timestamp now, bool& changed);
  void receive_system(LinkState& s);
  void send_commands(LinkState& s);
  bool apply(LinkState& s, const crtk_json::RobotItem& item);
  static void mark_seen(LinkState& s, std::string_view name);
  bool is_newer(LinkState& s, std::size_t kind, Timestamp stamp);
  void reject(LinkState& s, const std::string& why);

  DvrkRobotIoConfig cfg_;
  std::unique_ptr<Sockets> sockets_;
  std::thread thread_;
  std::atomic<bool> stop_{false};
  LatestValue<LinkState> state_;
  SpscQueue<LinkCommand> commands_{kCommandQueueCapacity};
  std::atomic<std::uint64_t> queue_full_{0};

  // I/O-thread-owned.
  static constexpr std::size_t kItemKinds = 9;
  std::array<std::optional<Timestamp>, kItemKinds> newest_{};
  std::optional<Timestamp> last_receive_;
  bool have_last_operating_state_ = false;
  OperatingStateReport last_operating_state_;
};

}  // namespace needlepick
