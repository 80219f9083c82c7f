// CRTK items as JSON datagrams, in the format of dVRK's sawSocketStreamer (DESIGN A4): one item
// per datagram, `{"<crtk name>": <payload>}`, shorter than 1023 bytes, no acks, no sequence
// numbers. Used by the `dvrk` backend (client side) and by the firmware_sim streamer (robot side).
//
// The decoders face the network: they are pure functions of the datagram, never throw, and
// return either a complete item or an error — never a partially filled one. They reject
// datagrams of kMaxDatagramBytes + 1 or more bytes, JSON nested deeper than kMaxJsonDepth,
// syntax errors, wrong types, wrong array lengths, non-finite numbers (JSON has no NaN, but
// 1e999 overflows), timestamps outside [0, kMaxTimestampS] and rotations that are not proper
// orthonormal matrices. Fields the dVRK adds that we do not use ("MovingFrame",
// "ReferenceFrame", "AutomaticTimestamp", ...) are ignored.
#pragma once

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
inline constexpr double kMaxTimestampS = 1e9;
/// Largest |RᵀR − I| entry (and |det R − 1|) accepted for a streamed rotation.
inline constexpr double kRotationTolerance = 1e-6;

/// Which of a CRTK pair an item is: `measured_*` or `setpoint_*`.
enum class StateKind { kMeasured, kSetpoint };

// ---- Robot → client ---------------------------------------------------------------------------

/// `measured_js` / `setpoint_js`: six joints in dVRK order. A missing, null or empty Velocity or
/// Effort (the dVRK sends null when it has none) decodes as zeros.
struct JointStateItem {
  StateKind kind = StateKind::kMeasured;
  JointState value;
};

/// `measured_cp` / `setpoint_cp`: frame K in R.
struct CartesianItem {
  StateKind kind = StateKind::kMeasured;
  CartesianState value;
};

/// `jaw/measured_js` / `jaw/setpoint_js`: one joint.
struct JawItem {
  StateKind kind = StateKind::kMeasured;
  JawState value;
};

/// `operating_state`. The dVRK event may carry the generic "Timestamp" field; when present the
/// client uses it to ignore a reordered, older event.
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
/// `{"hold":""}`.
struct Hold {};
/// `{"state_command":"enable"}` and the other CRTK state commands.
struct StateCommandItem {
  StateCommand command = StateCommand::kDisable;
};

using CommandItem = std::variant<ServoJp, MoveJp, JawServoJp, Hold, StateCommandItem>;

/// CRTK name of the command: "servo_jp", "move_jp", "jaw/servo_jp", "hold", "state_command".
std::string_view command_name(const CommandItem& command);

/// Serialises one command. Fails on non-finite goals.
Result<std::string> encode_command(const CommandItem& command);

/// Parses one incoming command datagram. Never throws. `hold` accepts "", null or {} as payload
/// (sawSocketStreamer ignores the payload of a void command).
Result<CommandItem> decode_command(std::string_view datagram) noexcept;

}  // namespace needlepick::crtk_json
