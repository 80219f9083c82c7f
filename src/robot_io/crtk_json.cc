#include "robot_io/crtk_json.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <exception>
#include <nlohmann/json.hpp>
#include <utility>

namespace needlepick::crtk_json {
namespace {

using nlohmann::json;

constexpr const char* kJawName = "jaw";

Status invalid(std::string message) {
  return Status{StatusCode::kInvalidArgument, std::move(message)};
}

// Hostile text echoed into an error message is cut short and reduced to printable ASCII, so
// that the message is safe to log or to embed in JSON.
std::string printable(std::string_view text) {
  constexpr std::size_t kMaxEcho = 40;
  std::string out;
  for (const char c : text.substr(0, kMaxEcho)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > kMaxEcho) out += "...";
  return out;
}

// Size and nesting are checked on the raw bytes, before the parser allocates anything.
Status check_envelope(std::string_view datagram) {
  if (datagram.empty()) return invalid("empty datagram");
  if (datagram.size() > kMaxDatagramBytes) {
    return invalid("datagram of " + std::to_string(datagram.size()) + " bytes exceeds " +
                   std::to_string(kMaxDatagramBytes));
  }
  int depth = 0;
  bool in_string = false;
  bool escaped = false;
  for (const char c : datagram) {
    if (in_string) {
      if (escaped) {
        escaped = false;
      } else if (c == '\\') {
        escaped = true;
      } else if (c == '"') {
        in_string = false;
      }
      continue;
    }
    switch (c) {
      case '"':
        in_string = true;
        break;
      case '{':
      case '[':
        if (++depth > kMaxJsonDepth) {
          return invalid("JSON nested deeper than " + std::to_string(kMaxJsonDepth));
        }
        break;
      case '}':
      case ']':
        --depth;
        break;
      default:
        break;
    }
  }
  return Status::ok();
}

// Parses a datagram that must hold exactly one item: `root` is then {name: payload}.
Status parse_single_item(std::string_view datagram, json& root) {
  if (Status s = check_envelope(datagram); !s) return s;
  root = json::parse(datagram.begin(), datagram.end(), nullptr, /*allow_exceptions=*/false);
  if (root.is_discarded()) return invalid("not valid JSON (or a number overflows)");
  if (!root.is_object() || root.size() != 1) {
    return invalid("a datagram must be a JSON object with exactly one item");
  }
  return Status::ok();
}

const json* member(const json& object, const char* key) {
  const auto it = object.find(key);
  return it == object.end() ? nullptr : &*it;
}

std::string field(std::string_view item, const char* key) { return std::string(item) + "." + key; }

Status read_number(const json& value, const std::string& what, double& out) {
  if (!value.is_number()) return invalid(what + " must be a number");
  const double x = value.get<double>();
  if (!std::isfinite(x)) return invalid(what + " must be finite");
  out = x;
  return Status::ok();
}

// An array of exactly `count` finite numbers.
template <std::size_t N>
Status read_numbers(const json* value, const std::string& what, std::array<double, N>& out) {
  if (value == nullptr) return invalid(what + " is missing");
  if (!value->is_array()) return invalid(what + " must be an array");
  if (value->size() != N) {
    return invalid(what + " must have " + std::to_string(N) + " elements, not " +
                   std::to_string(value->size()));
  }
  std::array<double, N> tmp{};
  for (std::size_t i = 0; i < N; ++i) {
    if (Status s = read_number((*value)[i], what + "[" + std::to_string(i) + "]", tmp[i]); !s) {
      return s;
    }
  }
  out = tmp;
  return Status::ok();
}

// Like read_numbers, but a missing, null or empty array means "not available" and gives zeros.
template <std::size_t N>
Status read_optional_numbers(const json* value, const std::string& what,
                             std::array<double, N>& out) {
  if (value == nullptr || value->is_null() || (value->is_array() && value->empty())) {
    out.fill(0.0);
    return Status::ok();
  }
  return read_numbers(value, what, out);
}

Status read_bool(const json* value, const std::string& what, bool& out) {
  if (value == nullptr) return invalid(what + " is missing");
  if (!value->is_boolean()) return invalid(what + " must be true or false");
  out = value->get<bool>();
  return Status::ok();
}

Status read_string(const json* value, const std::string& what, std::string& out) {
  if (value == nullptr) return invalid(what + " is missing");
  if (!value->is_string()) return invalid(what + " must be a string");
  out = value->get<std::string>();
  return Status::ok();
}

Status read_timestamp(const json* value, const std::string& what, Timestamp& out) {
  if (value == nullptr) return invalid(what + " is missing");
  double s = 0.0;
  if (Status st = read_number(*value, what, s); !st) return st;
  if (s < 0.0 || s > kMaxTimestamp_s) {
    return invalid(what + " must be within [0, " + std::to_string(kMaxTimestamp_s) + "] s");
  }
  out = Timestamp{std::llround(s * 1e9)};
  return Status::ok();
}

// "Name" is optional; when present it must name `count` joints.
Status check_names(const json* value, const std::string& what, std::size_t count) {
  if (value == nullptr || value->is_null()) return Status::ok();
  if (!value->is_array() || value->size() != count) {
    return invalid(what + " must be an array of " + std::to_string(count) + " strings");
  }
  for (const json& name : *value) {
    if (!name.is_string()) return invalid(what + " must contain strings only");
  }
  return Status::ok();
}

Status require_object(const json& payload, std::string_view item) {
  if (!payload.is_object()) return invalid(std::string(item) + " payload must be an object");
  return Status::ok();
}

// A joint-state array of any length up to kMaxStreamedJoints; `count` is set from Position.
Status read_joint_array(const json* value, const std::string& what, bool optional,
                        std::size_t& count, std::array<double, kMaxStreamedJoints>& out) {
  if (optional && (value == nullptr || value->is_null() || (value->is_array() && value->empty()))) {
    out.fill(0.0);
    return Status::ok();
  }
  if (value == nullptr) return invalid(what + " is missing");
  if (!value->is_array()) return invalid(what + " must be an array");
  if (value->empty() || value->size() > kMaxStreamedJoints) {
    return invalid(what + " must have 1.." + std::to_string(kMaxStreamedJoints) +
                   " elements, not " + std::to_string(value->size()));
  }
  if (optional && value->size() != count) {
    return invalid(what + " must have " + std::to_string(count) + " elements like Position, not " +
                   std::to_string(value->size()));
  }
  std::array<double, kMaxStreamedJoints> tmp{};
  for (std::size_t i = 0; i < value->size(); ++i) {
    if (Status s = read_number((*value)[i], what + "[" + std::to_string(i) + "]", tmp[i]); !s) {
      return s;
    }
  }
  count = value->size();
  out = tmp;
  return Status::ok();
}

Result<RobotItem> decode_joint_state(const json& payload, std::string_view name, StateKind kind) {
  if (Status s = require_object(payload, name); !s) return s;
  std::array<double, kMaxStreamedJoints> position{};
  std::array<double, kMaxStreamedJoints> velocity{};
  std::array<double, kMaxStreamedJoints> effort{};
  std::size_t count = 0;
  JointStateItem item;
  item.kind = kind;
  const json* position_json = member(payload, "Position");
  if (position_json != nullptr &&
      (position_json->is_null() || (position_json->is_array() && position_json->empty()))) {
    // A dVRK arm that was never powered since its start streams empty (null) vectors: present,
    // not ready. Only the stamp and Valid are read.
    item.joint_count = 0;
    item.names_known = false;
    Status st =
        read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), item.value.stamp);
    if (st) st = read_bool(member(payload, "Valid"), field(name, "Valid"), item.value.valid);
    if (!st) return st;
    item.value.valid = false;
    return RobotItem{item};
  }
  Status s = read_joint_array(position_json, field(name, "Position"), false, count, position);
  if (s) s = check_names(member(payload, "Name"), field(name, "Name"), count);
  if (s) {
    s = read_joint_array(member(payload, "Velocity"), field(name, "Velocity"), true, count,
                         velocity);
  }
  if (s) {
    s = read_joint_array(member(payload, "Effort"), field(name, "Effort"), true, count, effort);
  }
  if (s)
    s = read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), item.value.stamp);
  if (s) s = read_bool(member(payload, "Valid"), field(name, "Valid"), item.value.valid);
  if (!s) return s;
  item.joint_count = static_cast<int>(count);
  const json* names = member(payload, "Name");
  if (names != nullptr && !names->is_null()) {
    // dVRK 2.3 on: yaw, pitch, …; 2.0–2.2: outer_yaw, outer_pitch, … (the same joints).
    item.names_known = count == kPsmJointCount;
    for (std::size_t i = 0; item.names_known && i < count; ++i) {
      const std::string& n = (*names)[i].get_ref<const std::string&>();
      item.names_known = n == kPsmJointNames[i] || n == "outer_" + std::string(kPsmJointNames[i]);
    }
  }
  if (count != kPsmJointCount) {
    item.value.valid = false;  // positions stay zero: not a tool we drive
    return RobotItem{item};
  }
  std::array<double, kPsmJointCount> p{};
  std::array<double, kPsmJointCount> v{};
  std::array<double, kPsmJointCount> e{};
  std::copy_n(position.begin(), kPsmJointCount, p.begin());
  std::copy_n(velocity.begin(), kPsmJointCount, v.begin());
  std::copy_n(effort.begin(), kPsmJointCount, e.begin());
  item.value.position = JointPositions::from_array(p);
  item.value.velocity = JointVelocities::from_array(v);
  item.value.effort = JointEfforts::from_array(e);
  return RobotItem{item};
}

Result<RobotItem> decode_jaw(const json& payload, std::string_view name, StateKind kind) {
  if (Status s = require_object(payload, name); !s) return s;
  const json* position_json = member(payload, "Position");
  if (position_json != nullptr &&
      (position_json->is_null() || (position_json->is_array() && position_json->empty()))) {
    // No tool engaged yet: the dVRK streams an empty jaw state. Present, not valid.
    JawItem empty;
    empty.kind = kind;
    Status st =
        read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), empty.value.stamp);
    if (!st) return st;
    empty.value.valid = false;
    return RobotItem{empty};
  }
  std::array<double, 1> position{};
  std::array<double, 1> velocity{};
  std::array<double, 1> effort{};
  JawItem item;
  item.kind = kind;
  Status s = check_names(member(payload, "Name"), field(name, "Name"), 1);
  if (s) s = read_numbers(member(payload, "Position"), field(name, "Position"), position);
  if (s) s = read_optional_numbers(member(payload, "Velocity"), field(name, "Velocity"), velocity);
  if (s) s = read_optional_numbers(member(payload, "Effort"), field(name, "Effort"), effort);
  if (s)
    s = read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), item.value.stamp);
  if (s) s = read_bool(member(payload, "Valid"), field(name, "Valid"), item.value.valid);
  if (!s) return s;
  item.value.position_rad = position[0];
  item.value.velocity_rad_s = velocity[0];
  item.value.effort_nm = effort[0];
  return RobotItem{item};
}

Result<RobotItem> decode_cartesian(const json& payload, std::string_view name, StateKind kind,
                                   bool local) {
  if (Status s = require_object(payload, name); !s) return s;
  const json* pose = member(payload, "Position");
  if (pose == nullptr || !pose->is_object()) {
    return invalid(field(name, "Position") + " must be an object {Rotation, Translation}");
  }
  const json* rotation = member(*pose, "Rotation");
  const std::string rotation_what = field(name, "Position.Rotation");
  if (rotation == nullptr || !rotation->is_array() || rotation->size() != 3) {
    return invalid(rotation_what + " must be an array of 3 rows");
  }
  Rotation R;
  for (std::size_t r = 0; r < 3; ++r) {
    std::array<double, 3> row{};
    const std::string what = rotation_what + "[" + std::to_string(r) + "]";
    if (Status s = read_numbers(&(*rotation)[r], what, row); !s) return s;
    const auto ri = static_cast<Eigen::Index>(r);
    R.row(ri) << row[0], row[1], row[2];
  }
  if (!is_rotation(R, kRotationTolerance)) {
    return invalid(rotation_what + " is not a proper rotation (orthonormal, det +1)");
  }
  std::array<double, 3> translation{};
  CartesianItem item;
  item.kind = kind;
  item.local = local;
  Status s =
      read_numbers(member(*pose, "Translation"), field(name, "Position.Translation"), translation);
  if (s)
    s = read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), item.value.stamp);
  if (s) s = read_bool(member(payload, "Valid"), field(name, "Valid"), item.value.valid);
  if (!s) return s;
  item.value.X_RK = Pose::Identity();
  item.value.X_RK.linear() = R;
  item.value.X_RK.translation() = Vector3(translation[0], translation[1], translation[2]);
  return RobotItem{item};
}

Result<RobotItem> decode_operating_state(const json& payload, std::string_view name) {
  if (Status s = require_object(payload, name); !s) return s;
  OperatingStateItem item;
  std::string state_name;
  Status s = read_string(member(payload, "State"), field(name, "State"), state_name);
  if (s) s = read_bool(member(payload, "IsHomed"), field(name, "IsHomed"), item.value.is_homed);
  if (s) s = read_bool(member(payload, "IsBusy"), field(name, "IsBusy"), item.value.is_busy);
  if (s && member(payload, "SubState") != nullptr) {
    s = read_string(member(payload, "SubState"), field(name, "SubState"), item.value.sub_state);
  }
  if (s && member(payload, "Timestamp") != nullptr) {
    Timestamp stamp{0};
    s = read_timestamp(member(payload, "Timestamp"), field(name, "Timestamp"), stamp);
    if (stamp.count() > 0) item.stamp = stamp;  // an event that was never stamped says 0
  }
  if (!s) return s;
  const Result<OperatingState> state = parse_operating_state(state_name);
  if (!state) return invalid(field(name, "State") + " '" + printable(state_name) + "' is unknown");
  item.value.state = *state;
  return RobotItem{item};
}

template <std::size_t N>
json to_json_array(const std::array<double, N>& a) {
  json out = json::array();
  for (const double x : a) out.push_back(x);
  return out;
}

json seconds(Timestamp t) { return static_cast<double>(t.count()) / 1e9; }

Result<std::string> finish(const json& root) {
  // `replace` keeps a non-UTF-8 sub-state from throwing; it never happens with our own names.
  std::string out = root.dump(-1, ' ', false, json::error_handler_t::replace);
  if (out.size() > kMaxDatagramBytes) {
    return invalid("encoded item of " + std::to_string(out.size()) + " bytes exceeds " +
                   std::to_string(kMaxDatagramBytes));
  }
  return out;
}

std::string_view kind_prefix(StateKind kind) {
  return kind == StateKind::kMeasured ? "measured" : "setpoint";
}

struct RobotItemName {
  std::string_view operator()(const JointStateItem& i) const {
    return i.kind == StateKind::kMeasured ? "measured_js" : "setpoint_js";
  }
  std::string_view operator()(const CartesianItem& i) const {
    if (i.local) return i.kind == StateKind::kMeasured ? "local/measured_cp" : "local/setpoint_cp";
    return i.kind == StateKind::kMeasured ? "measured_cp" : "setpoint_cp";
  }
  std::string_view operator()(const JawItem& i) const {
    return i.kind == StateKind::kMeasured ? "jaw/measured_js" : "jaw/setpoint_js";
  }
  std::string_view operator()(const OperatingStateItem&) const { return "operating_state"; }
};

struct RobotItemEncoder {
  Result<json> operator()(const JointStateItem& i) const {
    const JointState& s = i.value;
    if (!s.position.all_finite() || !s.velocity.all_finite() || !s.effort.all_finite()) {
      return invalid(std::string(kind_prefix(i.kind)) + "_js has non-finite values");
    }
    json p;
    p["Name"] = json::array();
    for (const std::string_view n : kPsmJointNames) p["Name"].push_back(n);
    p["Position"] = to_json_array(s.position.to_array());
    p["Velocity"] = to_json_array(s.velocity.to_array());
    p["Effort"] = to_json_array(s.effort.to_array());
    p["Timestamp"] = seconds(s.stamp);
    p["Valid"] = s.valid;
    p["AutomaticTimestamp"] = true;
    return p;
  }
  Result<json> operator()(const CartesianItem& i) const {
    const Pose& X = i.value.X_RK;
    if (!X.matrix().allFinite()) {
      return invalid(std::string(kind_prefix(i.kind)) + "_cp has non-finite values");
    }
    json rotation = json::array();
    for (Eigen::Index r = 0; r < 3; ++r) {
      rotation.push_back({X.linear()(r, 0), X.linear()(r, 1), X.linear()(r, 2)});
    }
    json p;
    p["Position"] = {
        {"Rotation", rotation},
        {"Translation", {X.translation().x(), X.translation().y(), X.translation().z()}}};
    p["Timestamp"] = seconds(i.value.stamp);
    p["Valid"] = i.value.valid;
    p["AutomaticTimestamp"] = true;
    return p;
  }
  Result<json> operator()(const JawItem& i) const {
    const JawState& s = i.value;
    if (!std::isfinite(s.position_rad) || !std::isfinite(s.velocity_rad_s) ||
        !std::isfinite(s.effort_nm)) {
      return invalid("jaw/" + std::string(kind_prefix(i.kind)) + "_js has non-finite values");
    }
    json p;
    p["Name"] = {kJawName};
    p["Position"] = {s.position_rad};
    p["Velocity"] = {s.velocity_rad_s};
    p["Effort"] = {s.effort_nm};
    p["Timestamp"] = seconds(s.stamp);
    p["Valid"] = s.valid;
    p["AutomaticTimestamp"] = true;
    return p;
  }
  Result<json> operator()(const OperatingStateItem& i) const {
    json p;
    p["State"] = operating_state_name(i.value.state);
    p["IsHomed"] = i.value.is_homed;
    p["IsBusy"] = i.value.is_busy;
    p["SubState"] = i.value.sub_state;
    if (i.stamp) p["Timestamp"] = seconds(*i.stamp);
    p["Valid"] = true;
    return p;
  }
};

struct CommandName {
  std::string_view operator()(const ServoJp&) const { return "servo_jp"; }
  std::string_view operator()(const MoveJp&) const { return "move_jp"; }
  std::string_view operator()(const JawServoJp&) const { return "jaw/servo_jp"; }
  std::string_view operator()(const Hold&) const { return "hold"; }
  std::string_view operator()(const StateCommandItem&) const { return "state_command"; }
  std::string_view operator()(const SystemCommand& c) const { return system_command_name(c.kind); }

  static std::string_view system_command_name(SystemCommand::Kind k) {
    switch (k) {
      case SystemCommand::Kind::kPowerOn:
        return "power_on";
      case SystemCommand::Kind::kHome:
        return "home";
      case SystemCommand::Kind::kPowerOff:
        return "power_off";
    }
    return "power_off";
  }
};

struct CommandEncoder {
  Result<json> operator()(const ServoJp& c) const { return goal(c.goal, "servo_jp"); }
  Result<json> operator()(const MoveJp& c) const { return goal(c.goal, "move_jp"); }
  Result<json> operator()(const JawServoJp& c) const {
    if (!std::isfinite(c.goal_rad)) return invalid("jaw/servo_jp goal must be finite");
    return json{{"Goal", {c.goal_rad}}};
  }
  Result<json> operator()(const Hold&) const { return json(""); }
  Result<json> operator()(const StateCommandItem& c) const {
    return json(state_command_name(c.command));
  }
  Result<json> operator()(const SystemCommand&) const { return json(""); }

  static Result<json> goal(const JointPositions& q, std::string_view name) {
    if (!q.all_finite()) return invalid(std::string(name) + " goal must be finite");
    return json{{"Goal", to_json_array(q.to_array())}};
  }
};

Result<CommandItem> decode_goal_command(const json& payload, std::string_view name) {
  if (Status s = require_object(payload, name); !s) return s;
  const json* goal = member(payload, "Goal");
  if (name == "jaw/servo_jp") {
    std::array<double, 1> q{};
    if (Status s = read_numbers(goal, field(name, "Goal"), q); !s) return s;
    return CommandItem{JawServoJp{q[0]}};
  }
  std::array<double, kPsmJointCount> q{};
  if (Status s = read_numbers(goal, field(name, "Goal"), q); !s) return s;
  if (name == "servo_jp") return CommandItem{ServoJp{JointPositions::from_array(q)}};
  return CommandItem{MoveJp{JointPositions::from_array(q)}};
}

}  // namespace

std::string_view item_name(const RobotItem& item) { return std::visit(RobotItemName{}, item); }

Result<std::string> encode_robot_item(const RobotItem& item) {
  try {
    Result<json> payload = std::visit(RobotItemEncoder{}, item);
    if (!payload) return payload.status();
    json root;
    root[std::string(item_name(item))] = std::move(payload).value();
    return finish(root);
  } catch (const std::exception& e) {
    return Status{StatusCode::kInternal, std::string("encoding failed: ") + e.what()};
  }
}

Result<RobotItem> decode_robot_item(std::string_view datagram) noexcept {
  try {
    json root;
    if (Status s = parse_single_item(datagram, root); !s) return s;
    const std::string& name = root.begin().key();
    const json& payload = root.begin().value();
    if (name == "measured_js") return decode_joint_state(payload, name, StateKind::kMeasured);
    if (name == "setpoint_js") return decode_joint_state(payload, name, StateKind::kSetpoint);
    if (name == "local/measured_cp") {
      return decode_cartesian(payload, name, StateKind::kMeasured, true);
    }
    if (name == "local/setpoint_cp") {
      return decode_cartesian(payload, name, StateKind::kSetpoint, true);
    }
    if (name == "measured_cp") return decode_cartesian(payload, name, StateKind::kMeasured, false);
    if (name == "setpoint_cp") return decode_cartesian(payload, name, StateKind::kSetpoint, false);
    if (name == "jaw/measured_js") return decode_jaw(payload, name, StateKind::kMeasured);
    if (name == "jaw/setpoint_js") return decode_jaw(payload, name, StateKind::kSetpoint);
    if (name == "operating_state") return decode_operating_state(payload, name);
    return invalid("unknown item '" + printable(name) + "'");
  } catch (const std::exception& e) {
    return Status{StatusCode::kInvalidArgument, std::string("undecodable datagram: ") + e.what()};
  } catch (...) {
    return Status{StatusCode::kInternal, "undecodable datagram"};
  }
}

std::string_view command_name(const CommandItem& command) {
  return std::visit(CommandName{}, command);
}

Result<std::string> encode_command(const CommandItem& command) {
  try {
    Result<json> payload = std::visit(CommandEncoder{}, command);
    if (!payload) return payload.status();
    json root;
    root[std::string(command_name(command))] = std::move(payload).value();
    return finish(root);
  } catch (const std::exception& e) {
    return Status{StatusCode::kInternal, std::string("encoding failed: ") + e.what()};
  }
}

Result<CommandItem> decode_command(std::string_view datagram) noexcept {
  try {
    json root;
    if (Status s = parse_single_item(datagram, root); !s) return s;
    const std::string& name = root.begin().key();
    const json& payload = root.begin().value();
    if (name == "servo_jp" || name == "move_jp" || name == "jaw/servo_jp") {
      return decode_goal_command(payload, name);
    }
    // Void commands: sawSocketStreamer executes them whatever the payload.
    if (name == "hold") return CommandItem{Hold{}};
    if (name == "power_on") return CommandItem{SystemCommand{SystemCommand::Kind::kPowerOn}};
    if (name == "home") return CommandItem{SystemCommand{SystemCommand::Kind::kHome}};
    if (name == "power_off") return CommandItem{SystemCommand{SystemCommand::Kind::kPowerOff}};
    if (name == "state_command") {
      if (!payload.is_string()) return invalid("state_command payload must be a string");
      const std::string& text = payload.get_ref<const std::string&>();
      const Result<StateCommand> command = parse_state_command(text);
      if (!command) return invalid("unknown state_command '" + printable(text) + "'");
      return CommandItem{StateCommandItem{*command}};
    }
    return invalid("unknown command '" + printable(name) + "'");
  } catch (const std::exception& e) {
    return Status{StatusCode::kInvalidArgument, std::string("undecodable datagram: ") + e.what()};
  } catch (...) {
    return Status{StatusCode::kInternal, "undecodable datagram"};
  }
}

Result<std::string> decode_item_name(std::string_view datagram) noexcept {
  try {
    json root;
    if (Status s = parse_single_item(datagram, root); !s) return s;
    return root.begin().key();
  } catch (const std::exception& e) {
    return Status{StatusCode::kInvalidArgument, std::string("undecodable datagram: ") + e.what()};
  } catch (...) {
    return Status{StatusCode::kInternal, "undecodable datagram"};
  }
}

}  // namespace needlepick::crtk_json
