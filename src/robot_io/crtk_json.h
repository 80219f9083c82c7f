// CRTK items as JSON datagrams, in the format of dVRK's sawSocketStreamer: one item per datagram,
// `{"<command name>": <cisst JSON of its value>}`, shorter than 1023 bytes, no acks, no sequence
// numbers (docs/dvrk.md). Used by the `dvrk` backend (client side) and by the firmware_sim
// streamer emulation (robot side).
//
// The decoders face the network: they are pure functions of the datagram, never throw, and
// return either a complete item or an error — never a partially filled one. They reject
// datagrams of kMaxDatagramBytes + 1 or more bytes, JSON nested deeper than kMaxJsonDepth,
// syntax errors, wrong types, wrong array lengths, non-finite numbers (JSON has no NaN, but
// 1e999 overflows), timestamps outside [0, kMaxTimestamp_s] and rotations that are not proper
// orthonormal matrices. Fields the dVRK adds that we do not use ("MovingFrame",
// "ReferenceFrame", "AutomaticTimestamp", ...) are ignored.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "core/status.h"
#include "core/time.h"
#include "robot_io/robot_io.h"

namespace needlepick::crtk_json {

/// sawSocketStreamer reads into a 1024-byte buffer and NUL-terminates it, so a datagram must be
/// shorter than 1023 bytes.
inline constexpr std::size_t kMaxDatagramBytes = 1022;
/// The deepest legal item is `{"measured_cp":{"Position":{"Rotation":[[…]]}}}` (depth 5); a
/// little headroom for fields the dVRK may add.
inline constexpr int kMaxJsonDepth = 8;
/// Robot timestamps are seconds since the robot process started; the bound keeps the
/// conversion to nanoseconds (int64) well defined.
inline constexpr double kMaxTimestamp_s = 1e9;
/// Largest |RᵀR − I| entry (and |det R − 1|) accepted for a streamed rotation.
inline constexpr double kRotationTolerance = 1e-6;

/// Which of a CRTK pair an item is: `measured_*` or `setpoint_*`.
enum class StateKind { kMeasured, kSetpoint };

// ---- Robot → client ---------------------------------------------------------------------------

/// Most joints a streamed joint state may have (a snake-like tool has 8).
inline constexpr std::size_t kMaxStreamedJoints = 16;

/// dVRK 2.x names of the PSM joints, in order (what the arm streams and what we send).
inline constexpr std::array<std::string_view, kPsmJointCount> kPsmJointNames{
    "yaw", "pitch", "insertion", "roll", "wrist_pitch", "wrist_yaw"};

/// `measured_js` / `setpoint_js` (cisst prmStateJoint). `joint_count` is the length of
/// Position as streamed (0 for the null Position of an arm never powered since the dVRK
/// started); `value` holds the joints only when there are six (else its positions are zero and
/// `value.valid` is false: not ready, or a tool needlepick does not drive). A missing, null or
/// empty Velocity or Effort (cisst sends null for an empty vector) decodes as zeros.
struct JointStateItem {
  StateKind kind = StateKind::kMeasured;
  JointState value;
  int joint_count = kPsmJointCount;
  /// "Name" was absent, kPsmJointNames (dVRK 2.3 on), or the same with "outer_" (2.0–2.2).
  bool names_known = true;
};

/// `local/measured_cp` / `local/setpoint_cp` (frame K in R, `local` true) and `measured_cp` /
/// `setpoint_cp` (frame K in the arm's base frame, which includes e.g. the setup joints; not
/// used to control). cisst prmPositionCartesianGet.
struct CartesianItem {
  StateKind kind = StateKind::kMeasured;
  bool local = true;
  CartesianState value;
};

/// `jaw/measured_js` / `jaw/setpoint_js`: one joint.
struct JawItem {
  StateKind kind = StateKind::kMeasured;
  JawState value;
};

/// `operating_state` (cisst prmOperatingState: State, SubState, IsHomed, IsBusy), as a read
/// command or as an event. Its generic "Timestamp" field, when present and non-zero, is used to
/// ignore a reordered, older item.
struct OperatingStateItem {
  OperatingStateReport value;
  std::optional<Timestamp> stamp;
};

using RobotItem = std::variant<JointStateItem, CartesianItem, JawItem, OperatingStateItem>;

/// CRTK name of the item: "measured_js", "setpoint_cp", "jaw/measured_js", "operating_state", …
std::string_view item_name(const RobotItem& item);

/// Serialises one item (doubles with 17 significant digits, so decoding gives the same values).
/// Fails on non-finite values or if the datagram would reach 1023 bytes.
Result<std::string> encode_robot_item(const RobotItem& item);

/// Parses one streamed datagram. Never throws.
Result<RobotItem> decode_robot_item(std::string_view datagram) noexcept;

// ---- Client → robot ---------------------------------------------------------------------------

/// `{"servo_jp":{"Goal":[6]}}`: rad, insertion m.
struct ServoJp {
  JointPositions goal;
};
/// `{"move_jp":{"Goal":[6]}}`: rad, insertion m.
struct MoveJp {
  JointPositions goal;
};
/// `{"jaw/servo_jp":{"Goal":[q]}}`: rad.
struct JawServoJp {
  double goal_rad = 0.0;
};
/// `{"hold":""}` (a void command: the streamer ignores the payload).
struct Hold {};
/// `{"state_command":"enable"}`. The arm's state_command takes a std::string, which the streamer
/// cannot deserialise (cisst has no JSON reader for it): a real arm ignores it. Decoded only so
/// that the emulation can ignore it with a warning, as the real one does; never sent.
struct StateCommandItem {
  StateCommand command = StateCommand::kDisable;
};
/// The void commands of the dVRK system's `Main` interface, through the system streamer:
/// `{"power_on":""}`, `{"home":""}`, `{"power_off":""}`.
struct SystemCommand {
  enum class Kind { kPowerOn, kHome, kPowerOff };
  Kind kind = Kind::kPowerOff;
};

using CommandItem =
    std::variant<ServoJp, MoveJp, JawServoJp, Hold, StateCommandItem, SystemCommand>;

/// Name of the command: "servo_jp", "move_jp", "jaw/servo_jp", "hold", "state_command",
/// "power_on", "home", "power_off".
std::string_view command_name(const CommandItem& command);

/// Serialises one command. Fails on non-finite goals.
Result<std::string> encode_command(const CommandItem& command);

/// Parses one incoming command datagram. Never throws. The void commands (`hold`, `power_on`,
/// `home`, `power_off`) accept any payload, which sawSocketStreamer ignores.
Result<CommandItem> decode_command(std::string_view datagram) noexcept;

/// The name of the one item of a well-formed datagram, whatever its payload (the system
/// streamer's heartbeat, e.g. `{"calibration_mode":null}`). Never throws.
Result<std::string> decode_item_name(std::string_view datagram) noexcept;

}  // namespace needlepick::crtk_json
