// The `dvrk` RobotIo backend: a client of the dVRK's sawSocketStreamer components (JSON over UDP;
// docs/dvrk.md). The sockets, encoding and decoding live in DvrkLink's I/O thread; this object
// runs on the caller's (control) thread and only exchanges fixed-size values with it, so read()
// and write() never build JSON, touch a socket or allocate in their steady state.
//
// Safety rules, in the order they are checked by read():
//  * nothing is ready before a valid `measured_js` (Valid true, six finite positions, the dVRK
//    2.x PSM joint names) and a known operating state (not UNDEFINED) have arrived; until then
//    no command of any kind is sent, not even `hold`;
//  * an 8-joint (snake-like) or otherwise unknown tool, `Valid: false`, or an operating state
//    that never arrived (the streamer forwards `operating_state` as an event on change only,
//    unless it is also one of its read commands) leave the arm "not ready", with the reason in
//    `state().link_problem`;
//  * once the first state datagram is `items_grace` old, every item needlepick needs that never
//    arrived is named in link_problem, with what to add to the streamer's read-commands;
//  * the robot is stale when, for `stale_after` (caller's clock), no valid datagram arrived or,
//    for an ENABLED arm, no item newer than the last of its kind (its clock stopped); a
//    DISABLED dVRK arm repeats one sample, stamp and all, and that alone is not stale.
// Motion commands are refused unless the robot is fresh, has no link problem, and is ENABLED
// and homed. servo_jp / jaw/servo_jp go out at `servo_rate_hz` (the streamer executes what
// arrived once per period, the last of a burst winning); hold goes out at once.
//
// State commands: the arm's `state_command` takes a string, which the streamer cannot pass, so
// enable / home / disable become the system streamer's `power_on` / `home` / `power_off` when
// `system_listen` is configured (and it and the arm's defined state were heard: a cold arm
// streams no valid joints until it is powered); otherwise they are refused (the operator powers
// and homes the arm in the dVRK console). unhome, pause and resume are never available. Note
// that the system's commands act on every arm of the dVRK, not only this PSM.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>

#include "robot_io/dvrk_link.h"
#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick {

/// The read commands needlepick needs from the arm streamer, with why (docs/dvrk.md).
struct DvrkRequiredItem {
  DvrkItem item;
  std::string_view name;  // as in the streamer config
  std::string_view type;  // its cisst type, as in the streamer config
};
inline constexpr std::array<DvrkRequiredItem, 6> kDvrkRequiredItems{{
    {DvrkItem::kMeasuredJs, "measured_js", "prmStateJoint"},
    {DvrkItem::kSetpointJs, "setpoint_js", "prmStateJoint"},
    {DvrkItem::kLocalMeasuredCp, "local/measured_cp", "prmPositionCartesianGet"},
    {DvrkItem::kJawMeasuredJs, "jaw/measured_js", "prmStateJoint"},
    {DvrkItem::kJawSetpointJs, "jaw/setpoint_js", "prmStateJoint"},
    {DvrkItem::kOperatingState, "operating_state", "prmOperatingState"},
}};

class DvrkRobotIo final : public RobotIo {
 public:
  static constexpr std::size_t kMaxQueuedStateCommands = 4;

  explicit DvrkRobotIo(DvrkRobotIoConfig cfg);
  ~DvrkRobotIo() override;
  DvrkRobotIo(const DvrkRobotIo&) = delete;
  DvrkRobotIo& operator=(const DvrkRobotIo&) = delete;

  /// Binds the listen addresses (an error names the field and the address).
  Status configure() override;
  /// Starts the I/O thread and accepting state.
  Status activate() override;
  /// Sends `hold` if the arm was ready, then stops the I/O thread; configure() state is kept.
  Status deactivate() override;

  Status read(Timestamp now) override;
  Status write(Timestamp now) override;

  const RobotState& state() const override { return state_; }
  RobotIoCounters counters() const override { return link_.counters; }
  const DvrkProtocolCounters& protocol_counters() const { return link_.protocol; }
  /// Why the last rejected datagram was rejected ("" if none was).
  std::string last_rejection() const { return std::string(link_.last_rejection.data()); }
  /// Bound ports after configure() (0 before / without a system streamer).
  std::uint16_t arm_port() const { return link_impl_.arm_port(); }
  std::uint16_t system_port() const { return link_impl_.system_port(); }
  /// The link has heard a valid measured_js and a defined operating state (commands may go).
  bool talking() const { return talking_; }
  /// servo_jp datagrams handed to the I/O thread.
  std::uint64_t servo_sent() const { return servo_sent_; }

  Status state_command(StateCommand command) override;
  Status servo_jp(const JointPositions& goal) override;
  Status jaw_servo_jp(double goal_rad) override;
  Status move_jp(const JointPositions& goal) override;
  Status hold() override;
  Status state_command_supported(StateCommand command) const override;

  std::string_view backend() const override { return "dvrk"; }

 private:
  /// What is wrong with the link, as a short code; the message is built only when it changes.
  enum class Problem {
    kNone,
    kNoState,
    kJointCount,
    kUnknownJoints,
    kMeasuredInvalid,
    kNoOperatingState,
    kUndefined,
    kMissingItems,
  };
  Problem diagnose(Timestamp now) const;
  /// power_on / home / power_off may go: the system streamer and a defined state were heard.
  bool state_commands_allowed() const;
  void describe(Problem p);
  Status check_motion_allowed(std::string_view what) const;
  bool post(const LinkCommand& c);

  DvrkRobotIoConfig cfg_;
  DvrkLink link_impl_;
  bool configured_ = false;
  bool active_ = false;

  LinkState link_;
  RobotState state_;
  std::uint64_t seen_update_seq_ = 0;
  std::uint64_t seen_heard_seq_ = 0;
  std::optional<Timestamp> first_heard_;
  std::optional<Timestamp> last_heard_;  // any valid datagram
  std::optional<Timestamp> last_new_;    // an item newer than the last of its kind
  bool talking_ = false;
  Problem problem_ = Problem::kNone;
  std::uint32_t described_missing_ = 0;

  // Latched commands.
  std::array<StateCommand, kMaxQueuedStateCommands> queued_state_commands_{};
  std::size_t queued_state_count_ = 0;
  std::optional<LinkCommand> pending_motion_;
  std::optional<double> pending_jaw_rad_;
  bool hold_pending_ = false;
  std::optional<Timestamp> last_servo_sent_;
  Duration servo_period_;
  std::uint64_t servo_sent_ = 0;
};

/// The `dvrk` backend for the factory.
std::unique_ptr<RobotIo> make_dvrk_robot_io(const DvrkRobotIoConfig& cfg);

}  // namespace needlepick
