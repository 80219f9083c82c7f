// Internal to the server library: what its files share — the server's state (Server::Impl),
// the WebSocket and HTTP sessions, Beast's names. Included only by src/server/*.cc.
//
//   server.cc            listener (accept), the Server API, small helpers
//   http_session.cc      plain HTTP: the page, /api/status, POST /api/rpc, upgrades; Host/Origin
//   ws_session.cc        WebSocket transport: the send queue, telemetry drops, stalled clients
//   rpc_session.cc       JSON-RPC 2.0 requests (WebSocket and HTTP) to controller commands
//   foxglove_session.cc  the Foxglove WebSocket protocol (serverInfo, advertise, subscriptions)
//   broadcaster.cc       the 10 ms tick: replies, events, telemetry and Foxglove channels out
#pragma once

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cstdint>
#include <deque>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "pipeline/rt_thread.h"
#include "server/foxglove_channels.h"
#include "server/foxglove_protocol.h"
#include "server/rpc.h"
#include "server/server.h"
#include "server/telemetry_json.h"

namespace needlepick::server {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

inline const std::vector<std::string> kTopics = {"robot",  "needle", "task",
                                                 "timing", "camera", "scene"};
/// The camera topic is rate-limited to this regardless of the subscription. Unit: Hz.
inline constexpr double kCameraMax_hz = 5.0;
inline constexpr auto kTick = std::chrono::milliseconds(10);
inline constexpr auto kReplyTimeout = std::chrono::seconds(2);

/// The MIME type of a served file, from its extension.
std::string mime_type(const std::filesystem::path& p);
/// Compares in time independent of where the strings differ (the token).
bool constant_time_equal(const std::string& a, const std::string& b);
/// The wall clock, as JSON-RPC telemetry stamps (s) and Foxglove stamps (ns) since the epoch.
double wall_seconds();
std::uint64_t wall_ns();

/// Token bucket.
struct RateLimiter {
  double rate = 20.0;
  double tokens = 40.0;
  Clock::time_point last = Clock::now();
  bool allow() {
    const Clock::time_point now = Clock::now();
    tokens =
        std::min(2.0 * rate, tokens + rate * std::chrono::duration<double>(now - last).count());
    last = now;
    if (tokens < 1.0) return false;
    tokens -= 1.0;
    return true;
  }
};

struct Outgoing {
  std::shared_ptr<const std::string> data;
  bool binary = false;
  bool telemetry = false;
};

class Session;
class HttpSession;

struct Server::Impl : std::enable_shared_from_this<Server::Impl> {
  Impl(ServerConfig c, pipeline::ControllerPort& r)
      : config(std::move(c)), runner(r), acceptor(io), timer(io), signals(io) {
    context.model = &runner.model();
    context.needle = &runner.needle_model();
    context.X_RE = runner.X_RE();
    context.X_RW = runner.X_RW();
    context.backend = std::string(runner.backend());
    context.camera_source = config.camera_source;
    context.rig = &runner.rig();
    fox_channels.emplace(context, runner.planes_R(), [this](Timestamp t) { return wall_ns_of(t); });
    if (config.recorder != nullptr) recorder_pacer.start(pipeline::monotonic_now());
  }

  /// A time of the pipeline's clock (CLOCK_MONOTONIC) in ns since the Unix epoch, as Foxglove
  /// stamps messages: through the offset between the two clocks taken at start (a wall-clock
  /// step later shifts nothing already published). The current time for a stamp never set.
  std::uint64_t wall_ns_of(Timestamp t) const {
    if (t.count() <= 0) return wall_ns();
    return static_cast<std::uint64_t>(t.count() + wall_minus_monotonic_ns);
  }
  const std::int64_t wall_minus_monotonic_ns =
      static_cast<std::int64_t>(wall_ns()) - pipeline::monotonic_now().count();

  ServerConfig config;
  pipeline::ControllerPort& runner;
  net::io_context io;
  tcp::acceptor acceptor;
  net::steady_timer timer;
  net::signal_set signals;
  TelemetryContext context;
  ServerStats stats;
  std::uint64_t next_session_id = 1;
  std::map<std::uint64_t, std::weak_ptr<Session>> sessions;
  std::uint64_t controller = 0;  // session id, 0: none
  struct Pending {
    std::weak_ptr<Session> session;  // empty: HTTP request
    nlohmann::json rpc_id;
    std::string method;
    Clock::time_point deadline;
    std::function<void(nlohmann::json)> http_reply;
    bool notification = false;  // carried out, never answered
  };
  std::uint64_t next_command_id = 1;
  std::map<std::uint64_t, Pending> pending;
  // Latest snapshots (read once per tick: the runner's latest values have this single reader).
  pipeline::RobotSnapshot robot;
  pipeline::PerceptionSnapshot perception;
  pipeline::TaskSnapshot task;
  pipeline::FrameSnapshot frame;
  pipeline::PerceivedSnapshot perceived;
  pipeline::CameraSnapshot camera_stats;
  pipeline::FrameChecksSnapshot frame_checks;
  std::uint64_t last_camera_seq = ~0ULL;
  Clock::time_point last_camera_build{};
  std::shared_ptr<const std::string> camera_text;

  void accept();
  void on_tick();
  bool host_ok(const std::string& host) const;
  bool origin_ok(const std::string& origin, const std::string& host) const;
  nlohmann::json status() {
    nlohmann::json j = status_json(context, robot, perception, task, camera_stats, frame_checks);
    if (config.recorder != nullptr) j["recording"] = recording_json(*config.recorder);
    return j;
  }
  FoxglovePacer recorder_pacer;
  bool recorder_failure_reported = false;
  /// The Foxglove channels' messages (shared by every Foxglove session and the recording).
  std::optional<FoxgloveChannelBuilder> fox_channels;  // made once `context` is filled in
  /// Handles one JSON-RPC request; returns the response now, or nothing when it will come
  /// later (a command queued for the task thread). `session` may be null (HTTP).
  std::optional<nlohmann::json> handle_rpc(const std::shared_ptr<Session>& session,
                                           bool http_authorized, std::string_view text,
                                           std::function<void(nlohmann::json)> http_reply);
  std::optional<nlohmann::json> handle_request(const std::shared_ptr<Session>& session,
                                               bool http_authorized, const RpcRequest& req,
                                               std::function<void(nlohmann::json)> http_reply,
                                               bool notification);
  void release(std::uint64_t id) {
    sessions.erase(id);
    if (controller == id) controller = 0;
    stats.clients = sessions.size();
  }
};

// ---------------------------------------------------------------------------------------------
// WebSocket session (JSON-RPC or Foxglove, chosen by the subprotocol at the upgrade).

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(std::shared_ptr<Server::Impl> server, tcp::socket socket, bool foxglove,
          std::string subprotocol)
      : server_(std::move(server)),
        ws_(std::move(socket)),
        foxglove_(foxglove),
        subprotocol_(std::move(subprotocol)) {
    id_ = server_->next_session_id++;
    limiter.rate = server_->config.request_rate_per_s;
    limiter.tokens = 2.0 * limiter.rate;
  }

  void start(http::request<http::string_body> req);

  std::uint64_t id() const { return id_; }
  bool foxglove() const { return foxglove_; }
  bool authenticated = false;

  /// Queues a text (or binary) message. Telemetry is dropped, oldest first, beyond the limit.
  void send(std::shared_ptr<const std::string> data, bool binary, bool telemetry);
  void send_json(const nlohmann::json& j, bool telemetry = false);

  /// Disconnects a client whose queue stayed full for too long.
  bool stalled() const;
  void close(websocket::close_code code);

  // Subscriptions (JSON-RPC): topic → period and next due time.
  struct Subscription {
    double period_s = 0.05;
    Clock::time_point next{};
  };
  std::map<std::string, Subscription> subscriptions;
  // Foxglove: subscription id → channel id.
  std::map<std::uint32_t, int> fox_subscriptions;
  FoxglovePacer fox_pacer;
  RateLimiter limiter;

  bool due(const std::string& topic, Clock::time_point now);

 private:
  void read();
  void write_next();
  /// A JSON-RPC message (rpc_session.cc).
  void on_text(const std::string& text, bool is_text);
  /// The Foxglove protocol (foxglove_session.cc): serverInfo and advertise, then the client's
  /// subscribe/unsubscribe.
  void foxglove_hello();
  void on_foxglove(const std::string& text, bool is_text);

  std::shared_ptr<Server::Impl> server_;
  websocket::stream<beast::tcp_stream> ws_;
  beast::flat_buffer buffer_;
  std::deque<Outgoing> queue_;
  bool writing_ = false;
  bool closing_ = false;
  std::optional<Clock::time_point> full_since_;
  std::uint64_t id_ = 0;
  bool foxglove_ = false;
  std::string subprotocol_;
};

// ---------------------------------------------------------------------------------------------
// Plain HTTP.

class HttpSession : public std::enable_shared_from_this<HttpSession> {
 public:
  HttpSession(std::shared_ptr<Server::Impl> server, tcp::socket socket)
      : server_(std::move(server)), stream_(std::move(socket)) {}

  void start();

 private:
  void read();
  void respond(http::response<http::string_body> res, bool keep_alive);
  void respond_text(http::status status, const std::string& body, bool keep_alive,
                    const std::string& type = "text/plain; charset=utf-8");

  void on_request(http::request<http::string_body> req);
  void serve_file(const std::string& path, bool keep);

  std::shared_ptr<Server::Impl> server_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

}  // namespace needlepick::server
