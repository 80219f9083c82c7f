#include "firmware_sim/streamer/udp_streamer.h"

#include <algorithm>
#include <array>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <utility>
#include <variant>

#include "robot_io/crtk_json.h"
#include "robot_io/udp_support.h"

namespace needlepick::sim_streamer {
namespace {

namespace asio = udp_support::asio;
using udp_support::udp;

using nlohmann::json;
using udp_support::fail;
using udp_support::is_would_block;

// What the emulated arm serves, with the cisst type each command has on a real PSM
// (sawIntuitiveResearchKit mtsIntuitiveResearchKitArm/PSM).
struct KnownCommand {
  std::string_view name;
  std::string_view type;
};
constexpr std::array<KnownCommand, 9> kArmReadCommands{{
    {"measured_js", "prmStateJoint"},
    {"setpoint_js", "prmStateJoint"},
    {"local/measured_cp", "prmPositionCartesianGet"},
    {"local/setpoint_cp", "prmPositionCartesianGet"},
    {"measured_cp", "prmPositionCartesianGet"},
    {"setpoint_cp", "prmPositionCartesianGet"},
    {"jaw/measured_js", "prmStateJoint"},
    {"jaw/setpoint_js", "prmStateJoint"},
    {"operating_state", "prmOperatingState"},
}};
constexpr std::array<KnownCommand, 5> kArmWriteCommands{{
    {"servo_jp", "prmPositionJointSet"},
    {"move_jp", "prmPositionJointSet"},
    {"jaw/servo_jp", "prmPositionJointSet"},
    {"jaw/move_jp", "prmPositionJointSet"},
    {"state_command", "mtsStdString"},
}};
constexpr std::array<std::string_view, 2> kArmVoidCommands{"hold", "free"};
constexpr std::array<std::string_view, 1> kArmWriteEvents{"operating_state"};
constexpr std::array<KnownCommand, 1> kSystemReadCommands{{{"calibration_mode", "mtsBool"}}};
constexpr std::array<std::string_view, 3> kSystemVoidCommands{"power_on", "home", "power_off"};

template <std::size_t N>
const KnownCommand* find(const std::array<KnownCommand, N>& list, std::string_view name) {
  for (const KnownCommand& k : list) {
    if (k.name == name) return &k;
  }
  return nullptr;
}

template <std::size_t N>
bool contains(const std::array<std::string_view, N>& list, std::string_view name) {
  for (const std::string_view k : list) {
    if (k == name) return true;
  }
  return false;
}

bool is_probability(double p) { return p >= 0.0 && p <= 1.0; }

bool same_report(const OperatingStateReport& a, const OperatingStateReport& b) {
  return a.state == b.state && a.is_homed == b.is_homed && a.is_busy == b.is_busy &&
         a.sub_state == b.sub_state;
}

// Hands one decoded command to the arm; the arm's own checks (state, limits) decide.
struct ApplyCommand {
  RobotIo& robot;
  Status operator()(const crtk_json::ServoJp& c) const { return robot.servo_jp(c.goal); }
  Status operator()(const crtk_json::MoveJp& c) const { return robot.move_jp(c.goal); }
  Status operator()(const crtk_json::JawServoJp& c) const { return robot.jaw_servo_jp(c.goal_rad); }
  Status operator()(const crtk_json::Hold&) const { return robot.hold(); }
  Status operator()(const crtk_json::StateCommandItem&) const { return Status::ok(); }
  Status operator()(const crtk_json::SystemCommand&) const { return Status::ok(); }
};

}  // namespace

Pose UdpStreamer::base_frame() {
  // A setup-joint pose: the PSM's RCM 0.3 m in front of and 0.2 m above the cart's base, turned
  // 30° about z. Any pose far from identity serves: it is there to be noticed.
  Pose X = Pose::Identity();
  X.linear() = Eigen::AngleAxisd(0.5235987755982988, Vector3::UnitZ()).toRotationMatrix();
  X.translation() = Vector3(0.3, 0.0, 0.2);
  return X;
}

struct UdpStreamer::Endpoint {
  explicit Endpoint(asio::io_context& io) : socket(io) {}
  bool system = false;
  StreamerConfig cfg;
  udp::socket socket;
  udp::endpoint destination;
  bool has_sent = false;
  udp::endpoint sender;
  std::array<char, 1024> buffer{};  // upstream's receive buffer
  // Reordering: datagrams delayed this period, and those of the previous period that go out
  // after this period's items.
  std::vector<std::string> delayed;
  std::vector<std::string> due;
  // Command reordering: one received datagram held back, and how many periods it waited.
  std::optional<std::string> held;
  int held_periods = 0;
};

struct UdpStreamer::Faults {
  std::mt19937_64 rng;
  std::uniform_real_distribution<double> uniform{0.0, 1.0};
  bool chance(double p) { return p > 0.0 && uniform(rng) < p; }
};

namespace {
asio::io_context& shared_io() {
  // Sockets are used synchronously (non-blocking); one context serves them all.
  static asio::io_context io;
  return io;
}
}  // namespace

UdpStreamer::UdpStreamer(RobotIo& robot, UdpStreamerConfig cfg)
    : robot_(robot), cfg_(std::move(cfg)), faults_(std::make_unique<Faults>()) {
  const StreamerFaults& f = cfg_.faults;
  if (!is_probability(f.drop_probability) || !is_probability(f.duplicate_probability) ||
      !is_probability(f.reorder_probability) || !is_probability(f.command_drop_probability) ||
      !is_probability(f.command_duplicate_probability) ||
      !is_probability(f.command_reorder_probability)) {
    throw std::invalid_argument("fault probabilities must be within [0, 1]");
  }
  if (cfg_.period <= Duration::zero()) throw std::invalid_argument("period must be positive");
  faults_->rng.seed(f.seed);
  // Upstream keeps its read functions in a std::map: they go out in name order.
  for (StreamerConfig* c : {&cfg_.arm, cfg_.system ? &*cfg_.system : nullptr}) {
    if (c == nullptr) continue;
    std::sort(c->read_commands.begin(), c->read_commands.end(),
              [](const auto& a, const auto& b) { return a.name < b.name; });
  }
  // Upstream exits on an unknown type; a command the arm does not provide fails to bind. Both
  // are configuration mistakes the emulation names at once.
  for (const auto& r : cfg_.arm.read_commands) {
    const KnownCommand* k = find(kArmReadCommands, r.name);
    if (k == nullptr) throw std::invalid_argument("arm streamer: no read command '" + r.name + "'");
    if (k->type != r.type) {
      throw std::invalid_argument("arm streamer: " + r.name + " is a " + std::string(k->type) +
                                  ", not a " + r.type);
    }
  }
  for (const auto& w : cfg_.arm.write_commands) {
    const KnownCommand* k = find(kArmWriteCommands, w.name);
    if (k == nullptr)
      throw std::invalid_argument("arm streamer: no write command '" + w.name + "'");
    if (k->type != w.type && !(w.name == "state_command" && w.type == "std::string")) {
      throw std::invalid_argument("arm streamer: " + w.name + " takes a " + std::string(k->type) +
                                  ", not a " + w.type);
    }
  }
  for (const auto& v : cfg_.arm.void_commands) {
    if (!contains(kArmVoidCommands, v)) {
      throw std::invalid_argument("arm streamer: no void command '" + v + "'");
    }
  }
  for (const auto& e : cfg_.arm.write_events) {
    if (!contains(kArmWriteEvents, e)) {
      throw std::invalid_argument("arm streamer: the emulation forwards no event '" + e + "'");
    }
  }
  if (cfg_.system) {
    for (const auto& r : cfg_.system->read_commands) {
      if (find(kSystemReadCommands, r.name) == nullptr) {
        throw std::invalid_argument("system streamer: no read command '" + r.name + "'");
      }
    }
    for (const auto& v : cfg_.system->void_commands) {
      if (!contains(kSystemVoidCommands, v)) {
        throw std::invalid_argument("system streamer: no void command '" + v + "'");
      }
    }
  }
}

UdpStreamer::~UdpStreamer() = default;

Status UdpStreamer::open() {
  const auto make = [](const StreamerConfig& c, bool system,
                       std::unique_ptr<Endpoint>& out) -> Status {
    auto e = std::make_unique<Endpoint>(shared_io());
    e->system = system;
    e->cfg = c;
    boost::system::error_code ec;
    const asio::ip::address address = asio::ip::make_address(c.ip, ec);
    if (ec) return fail(ec, "streamer destination ip '" + c.ip + "'");
    e->destination = udp::endpoint(address, static_cast<unsigned short>(c.port));
    // Never bound, as upstream: the first send picks an ephemeral port.
    e->socket.open(e->destination.protocol(), ec);
    if (ec) return fail(ec, "opening the streamer socket");
    e->socket.non_blocking(true, ec);
    if (ec) return fail(ec, "making the streamer socket non-blocking");
    out = std::move(e);
    return Status::ok();
  };
  if (Status s = make(cfg_.arm, false, arm_); !s) return s;
  if (cfg_.system) {
    if (Status s = make(*cfg_.system, true, system_); !s) return s;
  }
  return Status::ok();
}

std::uint16_t UdpStreamer::arm_port() const {
  if (!arm_ || !arm_->has_sent) return 0;
  boost::system::error_code ec;
  const udp::endpoint local = arm_->socket.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

std::uint16_t UdpStreamer::system_port() const {
  if (!system_ || !system_->has_sent) return 0;
  boost::system::error_code ec;
  const udp::endpoint local = system_->socket.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

void UdpStreamer::warn(std::string message) { last_warning_ = std::move(message); }

void UdpStreamer::send_raw(Endpoint& e, const std::string& datagram) {
  boost::system::error_code ec;
  e.socket.send_to(asio::buffer(datagram), e.destination, 0, ec);
  if (ec) {
    ++counters_.send_errors;
    return;
  }
  e.has_sent = true;
  ++counters_.datagrams_sent;
}

void UdpStreamer::emit(Endpoint& e, std::string datagram) {
  const StreamerFaults& f = cfg_.faults;
  if (faults_->chance(f.drop_probability)) {
    ++counters_.injected_drops;
    return;
  }
  if (faults_->chance(f.reorder_probability)) {
    ++counters_.injected_reorders;
    e.delayed.push_back(std::move(datagram));
    return;
  }
  send_raw(e, datagram);
  if (faults_->chance(f.duplicate_probability)) {
    ++counters_.injected_duplicates;
    send_raw(e, datagram);
  }
}

void UdpStreamer::forward_events(Endpoint& e, Timestamp now) {
  if (e.system) return;
  bool forwards = false;
  for (const std::string& name : e.cfg.write_events)
    forwards = forwards || name == "operating_state";
  const OperatingStateReport& op = robot_.state().operating_state;
  // An event fires on a change after the streamer connected, never for the state it found.
  const bool changed = last_event_state_ && !same_report(*last_event_state_, op);
  last_event_state_ = op;
  if (!forwards || !changed) return;
  Result<std::string> d = crtk_json::encode_robot_item(crtk_json::OperatingStateItem{op, now});
  op_stamp_ = now;
  if (!d) {
    ++counters_.encode_errors;
    return;
  }
  emit(e, *d + "\n");
}

void UdpStreamer::send_read_commands(Endpoint& e, Timestamp now) {
  using crtk_json::StateKind;
  const RobotState& live = robot_.state();
  // What a dVRK arm streams before and between power: it fills its joint states only while
  // powered with its encoders biased; until it was powered once they are empty (null), and
  // after a power-off they keep the last values with Valid false and a stamp that no longer
  // advances. Its setpoint_js and jaw states stay empty until the tool was engaged (here: the
  // first homing).
  const OperatingStateReport& op = live.operating_state;
  if (!last_op_ || !same_report(*last_op_, op)) {
    last_op_ = op;
    op_stamp_ = now;  // prmOperatingState is stamped when it changes
  }
  const bool powered = op.state == OperatingState::kEnabled ||
                       op.state == OperatingState::kPaused || op.state == OperatingState::kFault;
  if (powered) {
    powered_once_ = true;
    last_powered_ = live;
  }
  if (op.is_homed) tool_engaged_ = true;
  RobotState s = powered ? live : last_powered_;
  if (!powered) {
    s.measured_js.valid = false;
    s.setpoint_js.valid = false;
    s.jaw_measured_js.valid = false;
    s.jaw_setpoint_js.valid = false;
  }
  s.operating_state = op;
  const auto empty_joints = [](const std::string& name, Timestamp stamp) {
    return "{\"" + name +
           "\":{\"AutomaticTimestamp\":true,\"Effort\":null,\"Name\":null,\"Position\":null,"
           "\"Timestamp\":" +
           std::to_string(to_seconds(stamp)) + ",\"Valid\":false,\"Velocity\":null}}\n";
  };
  for (const StreamerConfig::Typed& r : e.cfg.read_commands) {
    if (e.system) {
      emit(e, "{\"" + r.name + "\":null}\n");  // mtsBool: cisst writes no JSON for it
      continue;
    }
    const std::string& n = r.name;
    const bool joint_state = n == "measured_js" || n == "setpoint_js" || n == "jaw/measured_js" ||
                             n == "jaw/setpoint_js";
    const bool needs_tool = n == "setpoint_js" || n == "jaw/measured_js" || n == "jaw/setpoint_js";
    if (joint_state && (!powered_once_ || (needs_tool && !tool_engaged_))) {
      emit(e, empty_joints(n, Timestamp{0}));
      continue;
    }
    std::optional<crtk_json::RobotItem> item;
    if (n == "measured_js") item = crtk_json::JointStateItem{StateKind::kMeasured, s.measured_js};
    if (n == "setpoint_js") item = crtk_json::JointStateItem{StateKind::kSetpoint, s.setpoint_js};
    if (n == "local/measured_cp") {
      item = crtk_json::CartesianItem{StateKind::kMeasured, true, s.measured_cp};
    }
    if (n == "local/setpoint_cp") {
      item = crtk_json::CartesianItem{StateKind::kSetpoint, true, s.setpoint_cp};
    }
    if (n == "measured_cp" || n == "setpoint_cp") {
      CartesianState c = n == "measured_cp" ? s.measured_cp : s.setpoint_cp;
      c.X_RK = base_frame() * c.X_RK;
      item = crtk_json::CartesianItem{
          n == "measured_cp" ? StateKind::kMeasured : StateKind::kSetpoint, false, c};
    }
    if (n == "jaw/measured_js") item = crtk_json::JawItem{StateKind::kMeasured, s.jaw_measured_js};
    if (n == "jaw/setpoint_js") item = crtk_json::JawItem{StateKind::kSetpoint, s.jaw_setpoint_js};
    if (n == "operating_state") item = crtk_json::OperatingStateItem{s.operating_state, op_stamp_};
    if (!item) continue;  // refused by the constructor
    Result<std::string> d = crtk_json::encode_robot_item(*item);
    if (!d) {
      ++counters_.encode_errors;
      warn(d.status().message());
      continue;
    }
    emit(e, *d + "\n");  // Json::FastWriter ends each datagram with a newline
  }
}

void UdpStreamer::execute_item(Endpoint& e, const std::string& name, const std::string& item_json,
                               Timestamp now) {
  const auto listed = [&](const std::vector<std::string>& names) {
    for (const std::string& n : names) {
      if (n == name) return true;
    }
    return false;
  };
  bool is_write = false;
  for (const auto& w : e.cfg.write_commands) is_write = is_write || w.name == name;
  const bool is_void = listed(e.cfg.void_commands);
  if (!is_write && !is_void) {
    ++counters_.datagrams_rejected;
    warn("void or write command \"" + name + "\" not found");  // upstream logs the same
    return;
  }
  if (e.system) {
    ++counters_.system_commands;
    Status s = Status::ok();
    if (name == "power_on") s = robot_.state_command(StateCommand::kEnable);
    if (name == "power_off") s = robot_.state_command(StateCommand::kDisable);
    if (name == "home") {
      // The dVRK system enables a DISABLED arm first, then homes it.
      if (robot_.state().operating_state.state == OperatingState::kDisabled) {
        s = robot_.state_command(StateCommand::kEnable);
        home_after_enable_ = true;
      } else {
        s = robot_.state_command(StateCommand::kHome);
      }
    }
    if (s) s = robot_.write(now);
    s ? ++counters_.commands_applied : ++counters_.commands_refused;
    if (!s) warn(name + ": " + s.message());
    return;
  }
  if (name == "free") {
    ++counters_.commands_refused;
    warn("free: not emulated (the simulated arm has no brakes-off mode)");
    return;
  }
  if (name == "state_command") {
    // A std::string payload: cisst has no JSON reader for it, so the arm gets "" and warns.
    ++counters_.state_commands_ignored;
    warn(
        "state_command: \"\" doesn't seem to be a valid state_command (strings cannot pass "
        "through the streamer)");
    return;
  }
  std::string text = item_json;
  if (name == "jaw/move_jp") text = "{\"jaw/servo_jp\"" + item_json.substr(item_json.find(':'));
  const Result<crtk_json::CommandItem> command = crtk_json::decode_command(text);
  if (!command) {
    ++counters_.datagrams_rejected;
    warn("failed to deserialize payload for command \"" + name +
         "\": " + command.status().message());
    return;
  }
  Status applied = std::visit(ApplyCommand{robot_}, *command);
  if (applied) applied = robot_.write(now);
  if (applied) {
    ++counters_.commands_applied;
    if (name == "servo_jp") ++counters_.servo_jp_executed;
  } else {
    ++counters_.commands_refused;
    warn(name + ": " + applied.message());
  }
}

void UdpStreamer::execute(Endpoint& e, std::string_view datagram, Timestamp now) {
  const json root = json::parse(datagram.begin(), datagram.end(), nullptr, false);
  if (root.is_discarded() || !root.is_object()) {
    ++counters_.datagrams_rejected;
    warn("failed to parse buffer");
    return;
  }
  // jsoncpp iterates object members in key order, and so does nlohmann::json.
  for (auto it = root.begin(); it != root.end(); ++it) {
    const json one = {{it.key(), it.value()}};
    execute_item(e, it.key(), one.dump(-1, ' ', false, json::error_handler_t::replace), now);
  }
}

void UdpStreamer::receive(Endpoint& e, Timestamp now) {
  if (!e.has_sent) return;  // an unbound socket has no port to receive on
  const StreamerFaults& f = cfg_.faults;
  const auto release_held = [&] {
    const std::string held = std::move(*e.held);
    e.held.reset();
    execute(e, held, now);
  };
  for (std::size_t i = 0; i < kMaxDatagramsPerPeriod; ++i) {
    boost::system::error_code ec;
    const std::size_t n = e.socket.receive_from(asio::buffer(e.buffer), e.sender, 0, ec);
    if (is_would_block(ec)) break;
    if (ec) {
      ++counters_.receive_errors;
      break;
    }
    ++counters_.datagrams_received;
    // osaSocket::Receive: later output goes to whoever sent last.
    e.destination = e.sender;
    if (n >= e.buffer.size()) {
      ++counters_.datagrams_rejected;
      warn("datagram of 1024 bytes or more: truncated");
      continue;
    }
    const std::string_view datagram(e.buffer.data(), n);
    if (faults_->chance(f.command_drop_probability)) {
      ++counters_.injected_command_drops;
      continue;
    }
    if (!e.held && faults_->chance(f.command_reorder_probability)) {
      ++counters_.injected_command_reorders;
      e.held = std::string(datagram);
      e.held_periods = 0;
      continue;
    }
    execute(e, datagram, now);
    if (faults_->chance(f.command_duplicate_probability)) {
      ++counters_.injected_command_duplicates;
      execute(e, datagram, now);
    }
    if (e.held) release_held();  // after a newer command: reordered
  }
  if (e.held && ++e.held_periods > 1) release_held();
}

void UdpStreamer::run_period(Timestamp now) {
  ++counters_.periods;
  for (Endpoint* e : {arm_.get(), system_.get()}) {
    if (e == nullptr) continue;
    e->due.swap(e->delayed);
    e->delayed.clear();
    forward_events(*e, now);
    send_read_commands(*e, now);
    for (const std::string& d : e->due) send_raw(*e, d);  // late by one period
    e->due.clear();
    receive(*e, now);
  }
}

Status UdpStreamer::step(Timestamp now) {
  Status result = Status::ok();
  if (!arm_) return Status{StatusCode::kUnavailable, "streamer is not open"};
  if (Status s = robot_.read(now); !s) {
    ++counters_.robot_errors;
    result = std::move(s);
  }
  if (home_after_enable_ && robot_.state().operating_state.state == OperatingState::kEnabled) {
    home_after_enable_ = false;
    (void)robot_.state_command(StateCommand::kHome);
  }
  if (!next_period_ || now >= *next_period_) {
    // Keep the period on its grid; after a long stall start afresh instead of bursting.
    next_period_ = (next_period_ && now - *next_period_ < cfg_.period) ? *next_period_ + cfg_.period
                                                                       : now + cfg_.period;
    run_period(now);
  }
  // Every millisecond: the arm's own servo loop and its watchdog are fed by the dVRK process.
  if (Status s = robot_.write(now); !s) {
    ++counters_.robot_errors;
    if (result) result = std::move(s);
  }
  return result;
}

}  // namespace needlepick::sim_streamer
