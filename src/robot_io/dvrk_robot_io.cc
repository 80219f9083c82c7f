#include "robot_io/dvrk_robot_io.h"

#include <array>
#include <cmath>
#include <string>
#include <utility>
#include <variant>

#include "robot_io/udp_support.h"

namespace needlepick {
namespace {

namespace asio = udp_support::asio;
using udp_support::udp;

using udp_support::fail;
using udp_support::is_would_block;

}  // namespace

struct DvrkRobotIo::Socket {
  asio::io_context io;
  udp::socket socket{io};
  udp::endpoint robot;
  udp::endpoint sender;
  // Larger than any legal datagram, so that an oversized one arrives (truncated) with more than
  // kMaxDatagramBytes and is rejected rather than parsed in part.
  std::array<char, 2048> buffer{};
};

DvrkRobotIo::DvrkRobotIo(DvrkRobotIoConfig cfg) : cfg_(std::move(cfg)) {}

DvrkRobotIo::~DvrkRobotIo() {
  // Leave a real arm holding still rather than tracking our last setpoint.
  if (active_) (void)deactivate();
}

Status DvrkRobotIo::configure() {
  if (socket_) return Status::ok();
  if (cfg_.port < 1 || cfg_.port > 65535) {
    return Status{StatusCode::kInvalidArgument, "dvrk.port must be within 1..65535"};
  }
  if (cfg_.local_port < 0 || cfg_.local_port > 65535) {
    return Status{StatusCode::kInvalidArgument, "dvrk.local_port must be within 0..65535"};
  }
  if (cfg_.stale_after <= Duration::zero()) {
    return Status{StatusCode::kInvalidArgument, "dvrk.stale_after must be positive"};
  }
  auto s = std::make_unique<Socket>();
  boost::system::error_code ec;
  asio::ip::address address = asio::ip::make_address(cfg_.host, ec);
  if (ec) {
    udp::resolver resolver(s->io);
    const auto results = resolver.resolve(cfg_.host, std::to_string(cfg_.port), ec);
    if (ec) return fail(ec, "resolving dvrk host '" + cfg_.host + "'");
    if (results.empty()) return Status{StatusCode::kUnavailable, "no address for " + cfg_.host};
    address = results.begin()->endpoint().address();
  }
  s->robot = udp::endpoint(address, static_cast<unsigned short>(cfg_.port));

  s->socket.open(s->robot.protocol(), ec);
  if (ec) return fail(ec, "opening UDP socket");
  // Stay on loopback when the robot is local, so tests and the simulator never listen outside.
  asio::ip::address local;
  if (address.is_v4()) {
    local = address.is_loopback() ? asio::ip::address(asio::ip::address_v4::loopback())
                                  : asio::ip::address(asio::ip::address_v4::any());
  } else {
    local = address.is_loopback() ? asio::ip::address(asio::ip::address_v6::loopback())
                                  : asio::ip::address(asio::ip::address_v6::any());
  }
  s->socket.bind(udp::endpoint(local, static_cast<unsigned short>(cfg_.local_port)), ec);
  if (ec) return fail(ec, "binding UDP port " + std::to_string(cfg_.local_port));
  s->socket.non_blocking(true, ec);
  if (ec) return fail(ec, "making the UDP socket non-blocking");
  // Room for a few hundred datagrams if the caller is late; failure only costs margin.
  s->socket.set_option(asio::socket_base::receive_buffer_size(1 << 18), ec);
  socket_ = std::move(s);
  return Status::ok();
}

Status DvrkRobotIo::activate() {
  if (!socket_) return Status{StatusCode::kUnavailable, "dvrk backend is not configured"};
  state_ = RobotState{};
  newest_measured_js_.reset();
  newest_setpoint_js_.reset();
  newest_measured_cp_.reset();
  newest_setpoint_cp_.reset();
  newest_jaw_measured_.reset();
  newest_jaw_setpoint_.reset();
  newest_operating_state_.reset();
  received_any_ = false;
  queued_state_count_ = 0;
  pending_motion_.reset();
  pending_jaw_rad_.reset();
  last_send_.reset();
  // sawSocketStreamer streams to whoever sent last: tell it where we are.
  if (Status s = send(crtk_json::Hold{}); !s) return s;
  ++protocol_.registrations;
  active_ = true;
  return Status::ok();
}

Status DvrkRobotIo::deactivate() {
  if (!active_) return Status::ok();
  active_ = false;
  queued_state_count_ = 0;
  pending_motion_.reset();
  pending_jaw_rad_.reset();
  return send(crtk_json::Hold{});
}

std::uint16_t DvrkRobotIo::local_port() const {
  if (!socket_) return 0;
  boost::system::error_code ec;
  const udp::endpoint local = socket_->socket.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

bool DvrkRobotIo::is_newer(std::optional<Timestamp>& newest, Timestamp stamp) {
  if (newest && stamp == *newest) {
    ++counters_.duplicates;
    return false;
  }
  if (newest && stamp < *newest) {
    ++counters_.out_of_order;
    return false;
  }
  newest = stamp;
  return true;
}

bool DvrkRobotIo::apply(const crtk_json::RobotItem& item) {
  using crtk_json::StateKind;
  if (const auto* js = std::get_if<crtk_json::JointStateItem>(&item)) {
    const bool measured = js->kind == StateKind::kMeasured;
    if (!is_newer(measured ? newest_measured_js_ : newest_setpoint_js_, js->value.stamp)) {
      return false;
    }
    (measured ? state_.measured_js : state_.setpoint_js) = js->value;
    return true;
  }
  if (const auto* cp = std::get_if<crtk_json::CartesianItem>(&item)) {
    const bool measured = cp->kind == StateKind::kMeasured;
    if (!is_newer(measured ? newest_measured_cp_ : newest_setpoint_cp_, cp->value.stamp)) {
      return false;
    }
    (measured ? state_.measured_cp : state_.setpoint_cp) = cp->value;
    return true;
  }
  if (const auto* jaw = std::get_if<crtk_json::JawItem>(&item)) {
    const bool measured = jaw->kind == StateKind::kMeasured;
    if (!is_newer(measured ? newest_jaw_measured_ : newest_jaw_setpoint_, jaw->value.stamp)) {
      return false;
    }
    (measured ? state_.jaw_measured_js : state_.jaw_setpoint_js) = jaw->value;
    return true;
  }
  const auto& op = std::get<crtk_json::OperatingStateItem>(item);
  // An event without a timestamp cannot be ordered; the dVRK sends it on change only.
  if (op.stamp && !is_newer(newest_operating_state_, *op.stamp)) return false;
  state_.operating_state = op.value;
  state_.operating_state_received = true;
  return true;
}

Status DvrkRobotIo::read(Timestamp now) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  ++counters_.reads;
  Socket& s = *socket_;
  Status result = Status::ok();
  bool reset_ordering = received_any_ && now - state_.last_update > kOrderingResetSilence;
  bool fresh = false;
  for (std::size_t i = 0; i < kMaxDatagramsPerRead; ++i) {
    boost::system::error_code ec;
    const std::size_t n = s.socket.receive_from(asio::buffer(s.buffer), s.sender, 0, ec);
    if (is_would_block(ec)) break;
    if (ec) {
      ++protocol_.socket_errors;
      result = fail(ec, "receiving from the dvrk");
      break;
    }
    if (s.sender != s.robot) {
      ++protocol_.foreign;
      ++counters_.messages_rejected;
      last_rejection_ = "datagram from " + s.sender.address().to_string() + ":" +
                        std::to_string(s.sender.port()) + ", not the robot";
      continue;
    }
    ++counters_.messages_received;
    const Result<crtk_json::RobotItem> item =
        crtk_json::decode_robot_item(std::string_view(s.buffer.data(), n));
    if (!item) {
      ++counters_.messages_rejected;
      last_rejection_ = item.status().message();
      continue;
    }
    if (reset_ordering) {
      newest_measured_js_.reset();
      newest_setpoint_js_.reset();
      newest_measured_cp_.reset();
      newest_setpoint_cp_.reset();
      newest_jaw_measured_.reset();
      newest_jaw_setpoint_.reset();
      newest_operating_state_.reset();
      reset_ordering = false;
    }
    if (apply(*item)) fresh = true;
  }
  if (fresh) {
    received_any_ = true;
    state_.last_update = now;
    ++state_.seq;
  }
  const bool stale = !received_any_ || now - state_.last_update > cfg_.stale_after;
  if (stale && !state_.stale && received_any_) ++counters_.stale_transitions;
  state_.stale = stale;
  if (!result) return result;
  if (stale) {
    return Status{StatusCode::kStale, received_any_ ? "no state from the dvrk for longer than "
                                                      "stale_after"
                                                    : "no state received from the dvrk yet"};
  }
  return Status::ok();
}

Status DvrkRobotIo::send(const crtk_json::CommandItem& command) {
  const Result<std::string> datagram = crtk_json::encode_command(command);
  if (!datagram) return datagram.status();
  boost::system::error_code ec;
  socket_->socket.send_to(asio::buffer(*datagram), socket_->robot, 0, ec);
  if (ec) {
    // A full send buffer loses the datagram just as the network would.
    ++protocol_.socket_errors;
    return fail(ec, std::string("sending ") + std::string(crtk_json::command_name(command)));
  }
  ++counters_.commands_sent;
  return Status::ok();
}

Status DvrkRobotIo::write(Timestamp now) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  ++counters_.writes;
  if (!last_send_) last_send_ = now;  // activate() has just registered
  Status result = Status::ok();
  bool sent = false;
  const auto send_one = [&](const crtk_json::CommandItem& command) {
    Status s = send(command);
    if (!s && result) result = std::move(s);
    sent = true;
  };
  for (std::size_t i = 0; i < queued_state_count_; ++i) {
    send_one(crtk_json::StateCommandItem{queued_state_commands_[i]});
  }
  queued_state_count_ = 0;
  if (pending_motion_) send_one(*pending_motion_);
  pending_motion_.reset();
  if (pending_jaw_rad_) send_one(crtk_json::JawServoJp{*pending_jaw_rad_});
  pending_jaw_rad_.reset();
  if (!sent && state_.stale && now - *last_send_ >= kRegisterInterval) {
    send_one(crtk_json::Hold{});
    ++protocol_.registrations;
  }
  if (sent) last_send_ = now;
  return result;
}

Status DvrkRobotIo::check_motion_allowed(std::string_view what) const {
  const std::string name(what);
  if (!active_) return Status{StatusCode::kUnavailable, name + ": dvrk backend is not active"};
  if (state_.stale) return Status{StatusCode::kStale, name + ": the robot state is stale"};
  const OperatingStateReport& op = state_.operating_state;
  if (op.state == OperatingState::kFault) {
    return Status{StatusCode::kFault, name + ": the robot is in FAULT (" + op.sub_state + ")"};
  }
  if (op.state != OperatingState::kEnabled || !op.is_homed) {
    // kFault as the sim backend does, so that callers see the same code from either backend.
    return Status{StatusCode::kFault, name + ": the robot is not enabled and homed"};
  }
  return Status::ok();
}

Status DvrkRobotIo::state_command(StateCommand command) {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  if (queued_state_count_ == kMaxQueuedStateCommands) {
    return Status{StatusCode::kUnavailable, "too many state commands queued before write()"};
  }
  queued_state_commands_[queued_state_count_++] = command;
  return Status::ok();
}

Status DvrkRobotIo::servo_jp(const JointPositions& goal) {
  if (!goal.all_finite()) return Status{StatusCode::kInvalidArgument, "servo_jp: non-finite goal"};
  if (Status s = check_motion_allowed("servo_jp"); !s) return s;
  pending_motion_ = crtk_json::ServoJp{goal};
  return Status::ok();
}

Status DvrkRobotIo::move_jp(const JointPositions& goal) {
  if (!goal.all_finite()) return Status{StatusCode::kInvalidArgument, "move_jp: non-finite goal"};
  if (Status s = check_motion_allowed("move_jp"); !s) return s;
  pending_motion_ = crtk_json::MoveJp{goal};
  return Status::ok();
}

Status DvrkRobotIo::jaw_servo_jp(double goal_rad) {
  if (!std::isfinite(goal_rad)) {
    return Status{StatusCode::kInvalidArgument, "jaw/servo_jp: non-finite goal"};
  }
  if (Status s = check_motion_allowed("jaw/servo_jp"); !s) return s;
  pending_jaw_rad_ = goal_rad;
  return Status::ok();
}

Status DvrkRobotIo::hold() {
  if (!active_) return Status{StatusCode::kUnavailable, "dvrk backend is not active"};
  pending_motion_ = crtk_json::Hold{};
  return Status::ok();
}

std::unique_ptr<RobotIo> make_dvrk_robot_io(const DvrkRobotIoConfig& cfg) {
  return std::make_unique<DvrkRobotIo>(cfg);
}

}  // namespace needlepick
