#include "firmware_sim/udp_streamer.h"

#include <array>
#include <random>
#include <string_view>
#include <utility>
#include <variant>
#include <vector>

#include "robot_io/crtk_json.h"

#include "robot_io/udp_support.h"

namespace needlepick {
namespace {

namespace asio = udp_support::asio;
using udp_support::udp;

using udp_support::fail;
using udp_support::is_would_block;

// Hands one decoded command to the arm; the arm's own checks (state, limits) decide.
struct ApplyCommand {
  RobotIo& robot;
  Status operator()(const crtk_json::ServoJp& c) const { return robot.servo_jp(c.goal); }
  Status operator()(const crtk_json::MoveJp& c) const { return robot.move_jp(c.goal); }
  Status operator()(const crtk_json::JawServoJp& c) const { return robot.jaw_servo_jp(c.goal_rad); }
  Status operator()(const crtk_json::Hold&) const { return robot.hold(); }
  Status operator()(const crtk_json::StateCommandItem& c) const {
    return robot.state_command(c.command);
  }
};

bool same_operating_state(const OperatingStateReport& a, const OperatingStateReport& b) {
  return a.state == b.state && a.is_homed == b.is_homed && a.is_busy == b.is_busy &&
         a.sub_state == b.sub_state;
}

bool is_probability(double p) { return p >= 0.0 && p <= 1.0; }

}  // namespace

struct UdpStreamer::Impl {
  asio::io_context io;
  udp::socket socket{io};
  udp::endpoint sender;
  std::optional<udp::endpoint> destination;
  // Larger than any legal datagram, so an oversized one arrives (truncated) too long and is
  // rejected instead of being parsed in part.
  std::array<char, 2048> buffer{};
  std::mt19937_64 rng;
  std::uniform_real_distribution<double> uniform{0.0, 1.0};
  // Reordering: datagrams delayed in this period, and those of the previous period that go out
  // after this period's items.
  std::vector<std::string> delayed;
  std::vector<std::string> due;
  // Command reordering: one received command held back, from its sender, and how many steps
  // it has waited.
  std::optional<std::string> held_command;
  udp::endpoint held_sender;
  int held_steps = 0;

  bool chance(double p) { return p > 0.0 && uniform(rng) < p; }
};

UdpStreamer::UdpStreamer(RobotIo& robot, UdpStreamerConfig cfg)
    : robot_(robot), cfg_(std::move(cfg)), impl_(std::make_unique<Impl>()) {
  impl_->rng.seed(cfg_.seed);
}

UdpStreamer::~UdpStreamer() = default;

Status UdpStreamer::open() {
  if (cfg_.port < 0 || cfg_.port > 65535) {
    return Status{StatusCode::kInvalidArgument, "port must be within 0..65535"};
  }
  if (cfg_.stream_period <= Duration::zero()) {
    return Status{StatusCode::kInvalidArgument, "stream period must be positive"};
  }
  if (!is_probability(cfg_.drop_probability) || !is_probability(cfg_.duplicate_probability) ||
      !is_probability(cfg_.reorder_probability) || !is_probability(cfg_.command_drop_probability) ||
      !is_probability(cfg_.command_duplicate_probability) ||
      !is_probability(cfg_.command_reorder_probability)) {
    return Status{StatusCode::kInvalidArgument, "fault probabilities must be within [0, 1]"};
  }
  boost::system::error_code ec;
  asio::ip::address address = asio::ip::make_address(cfg_.host, ec);
  if (ec) {
    udp::resolver resolver(impl_->io);
    const auto results = resolver.resolve(cfg_.host, std::to_string(cfg_.port), ec);
    if (ec) return fail(ec, "resolving '" + cfg_.host + "'");
    if (results.empty()) return Status{StatusCode::kUnavailable, "no address for " + cfg_.host};
    address = results.begin()->endpoint().address();
  }
  const udp::endpoint local(address, static_cast<unsigned short>(cfg_.port));
  impl_->socket.open(local.protocol(), ec);
  if (ec) return fail(ec, "opening UDP socket");
  impl_->socket.bind(local, ec);
  if (ec) return fail(ec, "binding " + cfg_.host + ":" + std::to_string(cfg_.port));
  impl_->socket.non_blocking(true, ec);
  if (ec) return fail(ec, "making the UDP socket non-blocking");
  // A 1 kHz client sends a datagram per millisecond; leave room for scheduling hiccups.
  impl_->socket.set_option(asio::socket_base::receive_buffer_size(1 << 18), ec);
  return Status::ok();
}

std::uint16_t UdpStreamer::local_port() const {
  boost::system::error_code ec;
  const udp::endpoint local = impl_->socket.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

bool UdpStreamer::has_destination() const { return impl_->destination.has_value(); }

void UdpStreamer::receive_commands(Timestamp now) {
  Impl& s = *impl_;
  if (!s.socket.is_open()) return;
  const auto release_held = [&] {
    const udp::endpoint sender = s.sender;
    s.sender = s.held_sender;
    const std::string held = std::move(*s.held_command);
    s.held_command.reset();
    handle_command(held, now);
    s.sender = sender;
  };
  for (std::size_t i = 0; i < kMaxDatagramsPerStep; ++i) {
    boost::system::error_code ec;
    const std::size_t n = s.socket.receive_from(asio::buffer(s.buffer), s.sender, 0, ec);
    if (is_would_block(ec)) break;
    if (ec) {
      ++counters_.receive_errors;
      break;
    }
    ++counters_.datagrams_received;
    const std::string_view datagram(s.buffer.data(), n);
    if (s.chance(cfg_.command_drop_probability)) {
      ++counters_.injected_command_drops;
      continue;
    }
    if (!s.held_command && s.chance(cfg_.command_reorder_probability)) {
      ++counters_.injected_command_reorders;
      s.held_command = std::string(datagram);
      s.held_sender = s.sender;
      s.held_steps = 0;
      continue;
    }
    handle_command(datagram, now);
    if (s.chance(cfg_.command_duplicate_probability)) {
      ++counters_.injected_command_duplicates;
      handle_command(datagram, now);
    }
    if (s.held_command) release_held();  // after a newer command: reordered
  }
  // A held command with nothing after it goes one step late rather than never.
  if (s.held_command && ++s.held_steps > 1) release_held();
}

void UdpStreamer::handle_command(std::string_view datagram, Timestamp now) {
  Impl& s = *impl_;
  const Result<crtk_json::CommandItem> command = crtk_json::decode_command(datagram);
  if (!command) {
    ++counters_.datagrams_rejected;
    last_rejection_ = command.status().message();
    return;
  }
  s.destination = s.sender;
  // Deliver each command as it arrives, in order, as sawSocketStreamer calls the component's
  // write function per datagram; a RobotIo latches one command per slot until write().
  Status applied = std::visit(ApplyCommand{robot_}, *command);
  if (applied) applied = robot_.write(now);
  if (applied) {
    ++counters_.commands_applied;
  } else {
    ++counters_.commands_refused;
    last_rejection_ = applied.message();
  }
}

void UdpStreamer::send_raw(const std::string& datagram) {
  boost::system::error_code ec;
  impl_->socket.send_to(asio::buffer(datagram), *impl_->destination, 0, ec);
  if (ec) {
    ++counters_.send_errors;
  } else {
    ++counters_.datagrams_sent;
  }
}

void UdpStreamer::emit(std::string datagram) {
  Impl& s = *impl_;
  if (s.chance(cfg_.drop_probability)) {
    ++counters_.injected_drops;
    return;
  }
  if (s.chance(cfg_.reorder_probability)) {
    ++counters_.injected_reorders;
    s.delayed.push_back(std::move(datagram));
    return;
  }
  send_raw(datagram);
  if (s.chance(cfg_.duplicate_probability)) {
    ++counters_.injected_duplicates;
    send_raw(datagram);
  }
}

void UdpStreamer::stream_state(Timestamp now, bool full) {
  using crtk_json::StateKind;
  const RobotState& state = robot_.state();
  const auto encode_and_emit = [this](const crtk_json::RobotItem& item) {
    Result<std::string> datagram = crtk_json::encode_robot_item(item);
    if (!datagram) {
      ++counters_.encode_errors;
      last_rejection_ = datagram.status().message();
      return;
    }
    emit(std::move(datagram).value());
  };
  Impl& s = *impl_;
  if (full) {
    s.due.swap(s.delayed);
    s.delayed.clear();
    encode_and_emit(crtk_json::JointStateItem{StateKind::kMeasured, state.measured_js});
    encode_and_emit(crtk_json::JointStateItem{StateKind::kSetpoint, state.setpoint_js});
    encode_and_emit(crtk_json::CartesianItem{StateKind::kMeasured, state.measured_cp});
    encode_and_emit(crtk_json::CartesianItem{StateKind::kSetpoint, state.setpoint_cp});
    encode_and_emit(crtk_json::JawItem{StateKind::kMeasured, state.jaw_measured_js});
    encode_and_emit(crtk_json::JawItem{StateKind::kSetpoint, state.jaw_setpoint_js});
  }
  const bool changed = !last_sent_operating_state_ ||
                       !same_operating_state(*last_sent_operating_state_, state.operating_state);
  if (full || changed) {
    encode_and_emit(crtk_json::OperatingStateItem{state.operating_state, now});
    last_sent_operating_state_ = state.operating_state;
  }
  if (full) {
    // Late by one period: they arrive after newer items of their own kind.
    for (const std::string& d : s.due) send_raw(d);
    s.due.clear();
  }
}

Status UdpStreamer::step(Timestamp now) {
  Status result = Status::ok();
  if (Status s = robot_.read(now); !s) {
    ++counters_.robot_errors;
    result = std::move(s);
  }
  receive_commands(now);
  // Also with no command: every write is the arm's sign of life from its PC (watchdog).
  if (Status s = robot_.write(now); !s) {
    ++counters_.robot_errors;
    if (result) result = std::move(s);
  }
  if (impl_->destination) {
    const bool full = !next_stream_ || now >= *next_stream_;
    if (full) {
      // Keep the period on its grid; after a long stall start afresh instead of bursting.
      next_stream_ = (next_stream_ && now - *next_stream_ < cfg_.stream_period)
                         ? *next_stream_ + cfg_.stream_period
                         : now + cfg_.stream_period;
    }
    stream_state(now, full);
  }
  return result;
}

}  // namespace needlepick
