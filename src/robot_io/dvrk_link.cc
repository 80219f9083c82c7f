#include "robot_io/dvrk_link.h"

#include <poll.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <algorithm>
#include <cstring>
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

// How long the I/O thread sleeps in poll() when nothing arrives: short enough that stop() is
// prompt, long enough to cost nothing.
constexpr int kPollTimeout_ms = 20;

Timestamp steady_now() {
  return std::chrono::duration_cast<Duration>(std::chrono::steady_clock::now().time_since_epoch());
}

// Index of each item kind in DvrkLink::newest_.
enum ItemIndex : std::size_t {
  kIdxMeasuredJs,
  kIdxSetpointJs,
  kIdxLocalMeasuredCp,
  kIdxLocalSetpointCp,
  kIdxMeasuredCp,
  kIdxSetpointCp,
  kIdxJawMeasured,
  kIdxJawSetpoint,
  kIdxOperatingState,
};

Result<asio::ip::address> resolve(asio::io_context& io, const std::string& host,
                                  const std::string& what) {
  boost::system::error_code ec;
  asio::ip::address address = asio::ip::make_address(host, ec);
  if (!ec) return address;
  udp::resolver resolver(io);
  const auto results = resolver.resolve(host, "0", ec);
  if (ec) return fail(ec, "resolving " + what + " '" + host + "'");
  if (results.empty())
    return Status{StatusCode::kUnavailable, "no address for " + what + " " + host};
  return results.begin()->endpoint().address();
}

bool same_report(const OperatingStateReport& a, const OperatingStateReport& b) {
  return a.state == b.state && a.is_homed == b.is_homed && a.is_busy == b.is_busy &&
         a.sub_state == b.sub_state;
}

crtk_json::CommandItem to_item(const LinkCommand& c) {
  using K = LinkCommand::Kind;
  using S = crtk_json::SystemCommand::Kind;
  switch (c.kind) {
    case K::kServoJp:
      return crtk_json::ServoJp{JointPositions::from_array(c.goal)};
    case K::kMoveJp:
      return crtk_json::MoveJp{JointPositions::from_array(c.goal)};
    case K::kJawServoJp:
      return crtk_json::JawServoJp{c.jaw_rad};
    case K::kHold:
      return crtk_json::Hold{};
    case K::kPowerOn:
      return crtk_json::SystemCommand{S::kPowerOn};
    case K::kHome:
      return crtk_json::SystemCommand{S::kHome};
    case K::kPowerOff:
      return crtk_json::SystemCommand{S::kPowerOff};
  }
  return crtk_json::Hold{};
}

bool is_system(LinkCommand::Kind k) {
  return k == LinkCommand::Kind::kPowerOn || k == LinkCommand::Kind::kHome ||
         k == LinkCommand::Kind::kPowerOff;
}

}  // namespace

struct DvrkLink::Sockets {
  asio::io_context io;
  udp::socket arm{io};
  udp::socket system{io};
  asio::ip::address streamer_host;
  std::optional<udp::endpoint> arm_destination;
  std::optional<udp::endpoint> system_destination;
  udp::endpoint sender;
  int wake_fd = -1;
  // Larger than any legal datagram, so that an oversized one arrives (truncated) with more than
  // kMaxDatagramBytes and is rejected rather than parsed in part.
  std::array<char, 2048> buffer{};

  ~Sockets() {
    if (wake_fd >= 0) ::close(wake_fd);
  }
};

DvrkLink::DvrkLink(DvrkRobotIoConfig cfg) : cfg_(std::move(cfg)) {}

DvrkLink::~DvrkLink() { stop(); }

Status DvrkLink::open() {
  if (sockets_) return Status::ok();
  auto s = std::make_unique<Sockets>();
  const auto bind = [&s](udp::socket& socket, const std::string& host_port,
                         const std::string& what) -> Status {
    HostPort hp;
    try {
      hp = parse_host_port(host_port, what);
    } catch (const std::invalid_argument& e) {
      return Status{StatusCode::kInvalidArgument, e.what()};
    }
    const Result<asio::ip::address> address = resolve(s->io, hp.host, what);
    if (!address) return address.status();
    const udp::endpoint local(*address, static_cast<unsigned short>(hp.port));
    boost::system::error_code ec;
    socket.open(local.protocol(), ec);
    if (ec) return fail(ec, "opening the UDP socket for " + what);
    socket.bind(local, ec);
    if (ec) return fail(ec, "binding " + what + " " + host_port);
    socket.non_blocking(true, ec);
    if (ec) return fail(ec, "making the " + what + " socket non-blocking");
    // Room for a few hundred datagrams if the I/O thread is late; failure only costs margin.
    socket.set_option(asio::socket_base::receive_buffer_size(1 << 18), ec);
    return Status::ok();
  };
  if (cfg_.stale_after <= Duration::zero()) {
    return Status{StatusCode::kInvalidArgument, "dvrk.stale_after_s must be positive"};
  }
  if (!(cfg_.servo_rate_hz >= 1.0 && cfg_.servo_rate_hz <= 1000.0)) {
    return Status{StatusCode::kInvalidArgument, "dvrk.servo_rate_hz must be within 1..1000"};
  }
  const Result<asio::ip::address> host = resolve(s->io, cfg_.streamer_host, "dvrk.streamer_host");
  if (!host) return host.status();
  s->streamer_host = *host;
  if (Status st = bind(s->arm, cfg_.arm_listen, "dvrk.arm_listen"); !st) return st;
  if (!cfg_.system_listen.empty()) {
    if (Status st = bind(s->system, cfg_.system_listen, "dvrk.system_listen"); !st) return st;
  }
  s->wake_fd = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
  if (s->wake_fd < 0) {
    return Status{StatusCode::kUnavailable, std::string("eventfd: ") + std::strerror(errno)};
  }
  sockets_ = std::move(s);
  return Status::ok();
}

std::uint16_t DvrkLink::arm_port() const {
  if (!sockets_) return 0;
  boost::system::error_code ec;
  const udp::endpoint local = sockets_->arm.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

std::uint16_t DvrkLink::system_port() const {
  if (!sockets_ || !sockets_->system.is_open()) return 0;
  boost::system::error_code ec;
  const udp::endpoint local = sockets_->system.local_endpoint(ec);
  return ec ? std::uint16_t{0} : local.port();
}

void DvrkLink::start() {
  if (!sockets_ || thread_.joinable()) return;
  stop_ = false;
  state_.write(LinkState{});
  thread_ = std::thread([this] { run(); });
}

void DvrkLink::stop() {
  if (!thread_.joinable()) return;
  stop_ = true;
  const std::uint64_t one = 1;
  (void)!::write(sockets_->wake_fd, &one, sizeof one);
  thread_.join();
}

bool DvrkLink::post(const LinkCommand& command) {
  if (!commands_.try_push(command)) {
    queue_full_.fetch_add(1, std::memory_order_relaxed);
    return false;
  }
  // A system call, but no socket, encoding or allocation on the caller's thread.
  const std::uint64_t one = 1;
  (void)!::write(sockets_->wake_fd, &one, sizeof one);
  return true;
}

void DvrkLink::reject(LinkState& s, const std::string& why) {
  ++s.counters.messages_rejected;
  const std::size_t n = std::min(why.size(), s.last_rejection.size() - 1);
  std::memcpy(s.last_rejection.data(), why.data(), n);
  s.last_rejection[n] = '\0';
}

bool DvrkLink::is_newer(LinkState& s, std::size_t kind, Timestamp stamp) {
  std::optional<Timestamp>& newest = newest_[kind];
  if (newest && stamp == *newest) {
    ++s.counters.duplicates;
    return false;
  }
  if (newest && stamp < *newest) {
    ++s.counters.out_of_order;
    return false;
  }
  newest = stamp;
  return true;
}

void DvrkLink::mark_seen(LinkState& s, std::string_view name) {
  static constexpr std::array<std::pair<std::string_view, DvrkItem>, 9> kNames{{
      {"measured_js", DvrkItem::kMeasuredJs},
      {"setpoint_js", DvrkItem::kSetpointJs},
      {"local/measured_cp", DvrkItem::kLocalMeasuredCp},
      {"local/setpoint_cp", DvrkItem::kLocalSetpointCp},
      {"measured_cp", DvrkItem::kMeasuredCp},
      {"setpoint_cp", DvrkItem::kSetpointCp},
      {"jaw/measured_js", DvrkItem::kJawMeasuredJs},
      {"jaw/setpoint_js", DvrkItem::kJawSetpointJs},
      {"operating_state", DvrkItem::kOperatingState},
  }};
  for (const auto& [n, item] : kNames) {
    if (n == name) s.seen_items |= bit(item);
  }
}

bool DvrkLink::apply(LinkState& s, const crtk_json::RobotItem& item) {
  using crtk_json::StateKind;
  RobotState& r = s.robot;
  if (const auto* js = std::get_if<crtk_json::JointStateItem>(&item)) {
    const bool measured = js->kind == StateKind::kMeasured;
    s.seen_items |= bit(measured ? DvrkItem::kMeasuredJs : DvrkItem::kSetpointJs);
    if (!is_newer(s, measured ? kIdxMeasuredJs : kIdxSetpointJs, js->value.stamp)) return false;
    (measured ? r.measured_js : r.setpoint_js) = js->value;
    if (measured) {
      s.joint_count = js->joint_count;
      s.joint_names_known = js->names_known;
    }
    return true;
  }
  if (const auto* cp = std::get_if<crtk_json::CartesianItem>(&item)) {
    const bool measured = cp->kind == StateKind::kMeasured;
    if (!cp->local) {
      // Includes the base frame (setup joints): recorded as seen, never used as frame R.
      s.seen_items |= bit(measured ? DvrkItem::kMeasuredCp : DvrkItem::kSetpointCp);
      return is_newer(s, measured ? kIdxMeasuredCp : kIdxSetpointCp, cp->value.stamp);
    }
    s.seen_items |= bit(measured ? DvrkItem::kLocalMeasuredCp : DvrkItem::kLocalSetpointCp);
    if (!is_newer(s, measured ? kIdxLocalMeasuredCp : kIdxLocalSetpointCp, cp->value.stamp)) {
      return false;
    }
    (measured ? r.measured_cp : r.setpoint_cp) = cp->value;
    return true;
  }
  if (const auto* jaw = std::get_if<crtk_json::JawItem>(&item)) {
    const bool measured = jaw->kind == StateKind::kMeasured;
    s.seen_items |= bit(measured ? DvrkItem::kJawMeasuredJs : DvrkItem::kJawSetpointJs);
    if (!is_newer(s, measured ? kIdxJawMeasured : kIdxJawSetpoint, jaw->value.stamp)) return false;
    (measured ? r.jaw_measured_js : r.jaw_setpoint_js) = jaw->value;
    return true;
  }
  const auto& op = std::get<crtk_json::OperatingStateItem>(item);
  s.seen_items |= bit(DvrkItem::kOperatingState);
  ++s.protocol.operating_state_items;
  if (have_last_operating_state_ && same_report(last_operating_state_, op.value)) {
    ++s.protocol.operating_state_repeats;
  }
  last_operating_state_ = op.value;
  have_last_operating_state_ = true;
  // An event that carries no timestamp cannot be ordered; it comes on change only.
  if (op.stamp && !is_newer(s, kIdxOperatingState, *op.stamp)) return false;
  r.operating_state = op.value;
  r.operating_state_received = true;
  s.operating_state_undefined = op.value.state == OperatingState::kUndefined;
  return true;
}

void DvrkLink::receive_arm(LinkState& s, Timestamp now, bool& changed) {
  Sockets& k = *sockets_;
  bool reset_ordering = last_receive_ && now - *last_receive_ > kOrderingResetSilence;
  for (std::size_t i = 0; i < kMaxDatagramsPerBatch; ++i) {
    boost::system::error_code ec;
    const std::size_t n = k.arm.receive_from(asio::buffer(k.buffer), k.sender, 0, ec);
    if (is_would_block(ec)) break;
    if (ec) {
      ++s.protocol.socket_errors;
      changed = true;
      break;
    }
    changed = true;
    if (k.sender.address() != k.streamer_host) {
      ++s.protocol.foreign;
      reject(s, "datagram from " + k.sender.address().to_string() + ", not the streamer host " +
                    cfg_.streamer_host);
      continue;
    }
    ++s.counters.messages_received;
    const std::string_view datagram(k.buffer.data(), n);
    // An item that arrives is configured, whether or not its value decodes.
    if (const Result<std::string> name = crtk_json::decode_item_name(datagram)) {
      mark_seen(s, *name);
    }
    const Result<crtk_json::RobotItem> item = crtk_json::decode_robot_item(datagram);
    if (!item) {
      reject(s, item.status().message());
      continue;
    }
    // The streamer takes commands on the socket it sends from: answer there.
    k.arm_destination = k.sender;
    last_receive_ = now;
    ++s.heard_seq;
    if (reset_ordering) {
      for (auto& newest : newest_) newest.reset();
      reset_ordering = false;
    }
    if (apply(s, *item)) ++s.update_seq;
  }
}

void DvrkLink::receive_system(LinkState& s) {
  Sockets& k = *sockets_;
  if (!k.system.is_open()) return;
  for (std::size_t i = 0; i < kMaxDatagramsPerBatch; ++i) {
    boost::system::error_code ec;
    const std::size_t n = k.system.receive_from(asio::buffer(k.buffer), k.sender, 0, ec);
    if (is_would_block(ec)) break;
    if (ec) {
      ++s.protocol.socket_errors;
      break;
    }
    if (k.sender.address() != k.streamer_host) {
      ++s.protocol.foreign;
      reject(s, "system datagram from " + k.sender.address().to_string() +
                    ", not the streamer host " + cfg_.streamer_host);
      continue;
    }
    // Any well-formed item (its read command, e.g. calibration_mode) tells where it listens.
    const Result<std::string> name =
        crtk_json::decode_item_name(std::string_view(k.buffer.data(), n));
    if (!name) {
      reject(s, "system streamer: " + name.status().message());
      continue;
    }
    ++s.protocol.system_received;
    k.system_destination = k.sender;
    s.system_heard = true;
  }
}

void DvrkLink::send_commands(LinkState& s) {
  Sockets& k = *sockets_;
  while (const std::optional<LinkCommand> c = commands_.try_pop()) {
    const bool system = is_system(c->kind);
    const std::optional<udp::endpoint>& to = system ? k.system_destination : k.arm_destination;
    if (!to) {
      ++s.protocol.no_destination;
      continue;
    }
    const Result<std::string> datagram = crtk_json::encode_command(to_item(*c));
    if (!datagram) {
      reject(s, datagram.status().message());
      continue;
    }
    boost::system::error_code ec;
    (system ? k.system : k.arm).send_to(asio::buffer(*datagram), *to, 0, ec);
    if (ec) {
      // A full send buffer loses the datagram just as the network would.
      ++s.protocol.socket_errors;
      continue;
    }
    ++s.counters.commands_sent;
    if (system) ++s.protocol.system_commands_sent;
  }
}

void DvrkLink::run() {
  Sockets& k = *sockets_;
  LinkState s;
  newest_.fill(std::nullopt);
  last_receive_.reset();
  have_last_operating_state_ = false;
  std::array<pollfd, 3> fds{};
  fds[0] = {k.arm.native_handle(), POLLIN, 0};
  fds[1] = {k.wake_fd, POLLIN, 0};
  fds[2] = {k.system.is_open() ? k.system.native_handle() : -1, POLLIN, 0};
  while (!stop_.load(std::memory_order_relaxed)) {
    for (pollfd& f : fds) f.revents = 0;
    const int ready = ::poll(fds.data(), fds.size(), kPollTimeout_ms);
    if (ready < 0 && errno != EINTR) ++s.protocol.socket_errors;
    std::uint64_t wakes = 0;
    (void)!::read(k.wake_fd, &wakes, sizeof wakes);
    bool changed = false;
    receive_arm(s, steady_now(), changed);
    const std::uint64_t heard = s.protocol.system_received;
    receive_system(s);
    const std::uint64_t sent = s.counters.commands_sent + s.protocol.no_destination;
    send_commands(s);
    changed = changed || heard != s.protocol.system_received ||
              sent != s.counters.commands_sent + s.protocol.no_destination;
    if (changed) state_.write(s);
  }
  // Commands posted after the last round still go out (stop() follows a final hold).
  send_commands(s);
  state_.write(s);
}

}  // namespace needlepick
