#include "server/server.h"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <chrono>
#include <cmath>
#include <deque>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <sstream>
#include <variant>

#include "pipeline/rt_thread.h"
#include "server/foxglove_channels.h"
#include "server/foxglove_messages.h"
#include "server/foxglove_protocol.h"
#include "server/rpc.h"
#include "server/telemetry_json.h"

namespace needlepick::server {
namespace {

namespace net = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

const std::vector<std::string> kTopics = {"robot", "needle", "task", "timing", "camera", "scene"};
/// The camera topic is rate-limited to this regardless of the subscription. Unit: Hz.
constexpr double kCameraMaxHz = 5.0;
constexpr auto kTick = std::chrono::milliseconds(10);
constexpr auto kReplyTimeout = std::chrono::seconds(2);

std::string mime_type(const std::filesystem::path& p) {
  const std::string e = p.extension().string();
  if (e == ".html") return "text/html; charset=utf-8";
  if (e == ".js" || e == ".mjs") return "text/javascript; charset=utf-8";
  if (e == ".css") return "text/css; charset=utf-8";
  if (e == ".json" || e == ".map") return "application/json";
  if (e == ".svg") return "image/svg+xml";
  if (e == ".png") return "image/png";
  if (e == ".jpg" || e == ".jpeg") return "image/jpeg";
  if (e == ".ico") return "image/x-icon";
  if (e == ".wasm") return "application/wasm";
  return "application/octet-stream";
}

bool constant_time_equal(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char d = 0;
  for (std::size_t i = 0; i < a.size(); ++i) {
    d |= static_cast<unsigned char>(a[i] ^ b[i]);
  }
  return d == 0;
}

double wall_seconds() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::uint64_t wall_ns() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                        std::chrono::system_clock::now().time_since_epoch())
                                        .count());
}

}  // namespace

// Outside the anonymous namespace: Session (which the server's Impl names) holds them.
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
// WebSocket session (JSON-RPC or Foxglove).

class Session : public std::enable_shared_from_this<Session> {
 public:
  Session(std::shared_ptr<Server::Impl> server, tcp::socket socket, bool foxglove,
          std::string subprotocol)
      : server_(std::move(server)),
        ws_(std::move(socket)),
        foxglove_(foxglove),
        subprotocol_(std::move(subprotocol)) {
    id_ = server_->next_session_id++;
    limiter_.rate = server_->config.request_rate_per_s;
    limiter_.tokens = 2.0 * limiter_.rate;
  }

  void start(http::request<http::string_body> req) {
    websocket::stream_base::timeout t =
        websocket::stream_base::timeout::suggested(beast::role_type::server);
    t.handshake_timeout = std::chrono::milliseconds(
        static_cast<long long>(server_->config.handshake_timeout_s * 1000));
    t.idle_timeout =
        std::chrono::milliseconds(static_cast<long long>(server_->config.idle_timeout_s * 1000));
    t.keep_alive_pings = true;
    ws_.set_option(t);
    ws_.read_message_max(server_->config.max_message_bytes);
    const std::string sub = subprotocol_;
    ws_.set_option(websocket::stream_base::decorator([sub](websocket::response_type& res) {
      res.set(http::field::server, "needlepick");
      if (!sub.empty()) res.set(http::field::sec_websocket_protocol, sub);
    }));
    ws_.async_accept(req, [self = shared_from_this()](beast::error_code ec) {
      if (ec) return;
      self->server_->sessions[self->id_] = self;
      self->server_->stats.clients = self->server_->sessions.size();
      ++self->server_->stats.connections;
      if (self->foxglove_) self->foxglove_hello();
      self->read();
    });
  }

  std::uint64_t id() const { return id_; }
  bool foxglove() const { return foxglove_; }
  bool authenticated = false;

  /// Queues a text (or binary) message. Telemetry is dropped, oldest first, beyond the limit.
  void send(std::shared_ptr<const std::string> data, bool binary, bool telemetry) {
    if (closing_) return;
    const std::size_t limit = server_->config.client_queue_limit;
    if (telemetry) {
      std::size_t telemetry_count = 0;
      for (const Outgoing& o : queue_) telemetry_count += o.telemetry ? 1 : 0;
      if (telemetry_count >= limit) {
        // Drop the oldest queued telemetry (never the one being written).
        for (auto it = queue_.begin() + (writing_ ? 1 : 0); it != queue_.end(); ++it) {
          if (it->telemetry) {
            queue_.erase(it);
            ++server_->stats.telemetry_dropped;
            break;
          }
        }
        if (!full_since_) full_since_ = Clock::now();
      } else {
        full_since_.reset();
      }
      ++server_->stats.telemetry_sent;
    } else if (queue_.size() > 4 * limit) {
      close(websocket::close_code::policy_error);  // a client that never reads
      return;
    }
    queue_.push_back({std::move(data), binary, telemetry});
    if (!writing_) write_next();
  }
  void send_json(const nlohmann::json& j, bool telemetry = false) {
    send(std::make_shared<const std::string>(j.dump()), false, telemetry);
  }

  /// Disconnects a client whose queue stayed full for too long.
  bool stalled() const {
    return full_since_ && std::chrono::duration<double>(Clock::now() - *full_since_).count() >
                              server_->config.stalled_client_timeout_s;
  }
  void close(websocket::close_code code) {
    if (closing_) return;
    closing_ = true;
    if (writing_) {
      // A write is stuck behind a client that does not read: a close frame would queue behind
      // it, so drop the connection at once (the pending operations then fail and release it).
      beast::error_code ec;
      beast::get_lowest_layer(ws_).socket().shutdown(tcp::socket::shutdown_both, ec);
      beast::get_lowest_layer(ws_).socket().close(ec);
      return;
    }
    ws_.async_close(code, [self = shared_from_this()](beast::error_code) {});
  }

  // Subscriptions (JSON-RPC): topic → period and next due time.
  struct Subscription {
    double period_s = 0.05;
    Clock::time_point next{};
  };
  std::map<std::string, Subscription> subscriptions;
  // Foxglove: subscription id → channel id.
  std::map<std::uint32_t, int> fox_subscriptions;
  FoxglovePacer fox_pacer;
  RateLimiter limiter_;

  bool due(const std::string& topic, Clock::time_point now) {
    auto it = subscriptions.find(topic);
    if (it == subscriptions.end()) return false;
    if (now < it->second.next) return false;
    double period = it->second.period_s;
    if (topic == "camera") period = std::max(period, 1.0 / kCameraMaxHz);
    it->second.next =
        now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(period));
    return true;
  }

 private:
  void read() {
    ws_.async_read(buffer_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        if (ec == websocket::error::message_too_big) ++self->server_->stats.rejected;
        self->server_->release(self->id_);
        return;
      }
      std::string text = beast::buffers_to_string(self->buffer_.data());
      self->buffer_.consume(self->buffer_.size());
      if (self->foxglove_) {
        self->on_foxglove(text, self->ws_.got_text());
      } else {
        self->on_text(text, self->ws_.got_text());
      }
      self->read();
    });
  }

  void write_next() {
    if (queue_.empty() || closing_) {
      writing_ = false;
      return;
    }
    writing_ = true;
    const Outgoing& o = queue_.front();
    ws_.binary(o.binary);
    ws_.async_write(net::buffer(*o.data),
                    [self = shared_from_this()](beast::error_code ec, std::size_t) {
                      if (ec) {
                        self->server_->release(self->id_);
                        return;
                      }
                      self->queue_.pop_front();
                      self->write_next();
                    });
  }

  void on_text(const std::string& text, bool is_text) {
    ++server_->stats.requests;
    if (!is_text) {
      send_json(rpc_error(nullptr, kInvalidRequest, "binary frames are not JSON-RPC"));
      return;
    }
    if (!limiter_.allow()) {
      ++server_->stats.rejected;
      send_json(rpc_error(
          nullptr, kRateLimited,
          "rate limited: more than " + std::to_string(limiter_.rate) + " requests per second"));
      return;
    }
    const std::optional<nlohmann::json> response =
        server_->handle_rpc(shared_from_this(), false, text, nullptr);
    if (response && !response->is_discarded()) send_json(*response);
  }

  void foxglove_hello() {
    send_json({{"op", "serverInfo"},
               {"name", "needlepick"},
               {"capabilities", nlohmann::json::array()},
               {"supportedEncodings", {"json"}},
               {"metadata", {{"backend", server_->context.backend}}},
               {"sessionId", std::to_string(id_)}});
    nlohmann::json channels = nlohmann::json::array();
    for (const FoxgloveChannel& c : foxglove_channels()) {
      channels.push_back({{"id", c.id},
                          {"topic", c.topic},
                          {"encoding", "json"},
                          {"schemaName", c.schema_name},
                          {"schema", c.schema},
                          {"schemaEncoding", "jsonschema"}});
    }
    send_json({{"op", "advertise"}, {"channels", channels}});
  }

  void on_foxglove(const std::string& text, bool is_text) {
    ++server_->stats.requests;
    auto status = [&](int level, const std::string& message) {
      send_json({{"op", "status"}, {"level", level}, {"message", message}});
    };
    if (!is_text) {
      status(1, "binary client messages are not supported");
      return;
    }
    if (!limiter_.allow()) {
      ++server_->stats.rejected;
      status(1, "rate limited");
      return;
    }
    const FoxgloveClientMessage message =
        decode_foxglove_message(text, server_->config.max_json_depth);
    if (const auto* bad = std::get_if<FoxgloveMalformed>(&message)) {
      ++server_->stats.rejected;
      status(2, bad->message);
    } else if (const auto* subscribe = std::get_if<FoxgloveSubscribe>(&message)) {
      for (const std::uint32_t channel : subscribe->unknown_channels) {
        status(1, "unknown channel " + std::to_string(channel));
      }
      for (const FoxgloveSubscribe::Subscription& s : subscribe->subscriptions) {
        if (fox_subscriptions.size() >= kMaxFoxgloveSubscriptions &&
            !fox_subscriptions.contains(s.id)) {
          ++server_->stats.rejected;
          status(2, "more than " + std::to_string(kMaxFoxgloveSubscriptions) +
                        " subscriptions: unsubscribe first");
          break;
        }
        fox_subscriptions[s.id] = s.channel_id;
        fox_pacer.forget(s.id);
      }
      if (!subscribe->subscriptions.empty()) fox_pacer.start(pipeline::monotonic_now());
    } else if (const auto* unsubscribe = std::get_if<FoxgloveUnsubscribe>(&message)) {
      for (const std::uint32_t sid : unsubscribe->subscription_ids) {
        fox_subscriptions.erase(sid);
        fox_pacer.forget(sid);
      }
    } else {
      status(1, "unsupported op \"" + std::get<FoxgloveUnsupported>(message).op + "\"");
    }
  }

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

  void start() { read(); }

 private:
  void read() {
    parser_.emplace();
    parser_->body_limit(server_->config.max_message_bytes);
    parser_->header_limit(16 * 1024);
    stream_.expires_after(std::chrono::seconds(30));
    http::async_read(stream_, buffer_, *parser_,
                     [self = shared_from_this()](beast::error_code ec, std::size_t) {
                       if (ec == http::error::body_limit) {
                         ++self->server_->stats.rejected;
                         self->respond_text(http::status::payload_too_large,
                                            "request body larger than the limit\n", false);
                         return;
                       }
                       if (ec) return;
                       self->on_request(self->parser_->release());
                     });
  }

  void respond(http::response<http::string_body> res, bool keep_alive) {
    res.set(http::field::server, "needlepick");
    res.set("X-Content-Type-Options", "nosniff");
    res.set(http::field::cache_control, "no-store");
    res.keep_alive(keep_alive);
    res.prepare_payload();
    auto sp = std::make_shared<http::response<http::string_body>>(std::move(res));
    http::async_write(
        stream_, *sp,
        [self = shared_from_this(), sp, keep_alive](beast::error_code ec, std::size_t) {
          if (ec || !keep_alive) {
            beast::error_code ignored;
            self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
            return;
          }
          self->read();
        });
  }
  void respond_text(http::status status, const std::string& body, bool keep_alive,
                    const std::string& type = "text/plain; charset=utf-8") {
    http::response<http::string_body> res{status, 11};
    res.set(http::field::content_type, type);
    res.body() = body;
    respond(std::move(res), keep_alive);
  }

  void on_request(http::request<http::string_body> req) {
    ++server_->stats.requests;
    const std::string host(req[http::field::host]);
    const std::string origin(req[http::field::origin]);
    const bool keep = req.keep_alive();
    if (!server_->host_ok(host)) {
      ++server_->stats.rejected;
      respond_text(http::status::forbidden, "Host not allowed\n", false);
      return;
    }
    if (!origin.empty() && !server_->origin_ok(origin, host)) {
      ++server_->stats.rejected;
      respond_text(http::status::forbidden, "Origin not allowed\n", false);
      return;
    }
    const std::string target(req.target());
    const std::string path = target.substr(0, target.find('?'));
    if (websocket::is_upgrade(req)) {
      // Subprotocol: Foxglove when offered, otherwise JSON-RPC on /ws (or /).
      std::string offered(req[http::field::sec_websocket_protocol]);
      std::string chosen;
      for (const char* p : {"foxglove.sdk.v1", "foxglove.websocket.v1"}) {
        std::stringstream ss(offered);
        std::string item;
        while (std::getline(ss, item, ',')) {
          item.erase(0, item.find_first_not_of(' '));
          item.erase(item.find_last_not_of(' ') + 1);
          if (chosen.empty() && item == p) chosen = p;
        }
      }
      if (chosen.empty() && path != "/ws" && path != "/") {
        respond_text(http::status::not_found, "no WebSocket here (use /ws)\n", false);
        return;
      }
      if (static_cast<int>(server_->sessions.size()) >= server_->config.max_clients) {
        ++server_->stats.rejected;
        respond_text(http::status::service_unavailable, "too many clients\n", false);
        return;
      }
      stream_.expires_never();
      auto s =
          std::make_shared<Session>(server_, stream_.release_socket(), !chosen.empty(), chosen);
      s->start(std::move(req));
      return;
    }
    if (path == "/healthz") {
      respond_text(http::status::ok, "ok\n", keep);
      return;
    }
    if (path == "/api/status") {
      if (req.method() != http::verb::get) {
        respond_text(http::status::method_not_allowed, "GET only\n", keep);
        return;
      }
      respond_text(http::status::ok, server_->status().dump(), keep, "application/json");
      return;
    }
    if (path == "/api/rpc") {
      if (req.method() != http::verb::post) {
        respond_text(http::status::method_not_allowed, "POST a JSON-RPC request\n", keep);
        return;
      }
      const std::string auth(req[http::field::authorization]);
      const std::string bearer = "Bearer ";
      const bool authorized =
          auth.rfind(bearer, 0) == 0 &&
          constant_time_equal(auth.substr(bearer.size()), server_->config.token);
      auto self = shared_from_this();
      const auto send = [self, keep](const nlohmann::json& r) {
        if (r.is_discarded()) {
          self->respond_text(http::status::no_content, "", keep);
        } else {
          self->respond_text(http::status::ok, r.dump(), keep, "application/json");
        }
      };
      const std::optional<nlohmann::json> response =
          server_->handle_rpc(nullptr, authorized, req.body(), send);
      if (response) send(*response);
      return;
    }
    if (req.method() != http::verb::get && req.method() != http::verb::head) {
      respond_text(http::status::method_not_allowed, "GET only\n", keep);
      return;
    }
    serve_file(path, keep);
  }

  void serve_file(const std::string& path, bool keep) {
    // No "..", no backslashes, no NUL: the path stays inside web/ (or web/node_modules).
    if (path.find("..") != std::string::npos || path.find('\\') != std::string::npos ||
        path.find('\0') != std::string::npos || path.empty() || path[0] != '/') {
      respond_text(http::status::bad_request, "bad path\n", keep);
      return;
    }
    std::filesystem::path file;
    const std::string vendor = "/vendor/";
    if (path.rfind(vendor, 0) == 0) {
      file = server_->config.web_root / "node_modules" / path.substr(vendor.size());
    } else if (path == "/") {
      file = server_->config.web_root / "index.html";
    } else {
      if (path.rfind("/node_modules", 0) == 0) {
        respond_text(http::status::not_found, "not found\n", keep);
        return;
      }
      file = server_->config.web_root / path.substr(1);
    }
    std::error_code ec;
    if (!std::filesystem::is_regular_file(file, ec)) {
      respond_text(http::status::not_found, "not found: " + path + "\n", keep);
      return;
    }
    std::ifstream in(file, std::ios::binary);
    std::ostringstream body;
    body << in.rdbuf();
    respond_text(http::status::ok, body.str(), keep, mime_type(file));
  }

  std::shared_ptr<Server::Impl> server_;
  beast::tcp_stream stream_;
  beast::flat_buffer buffer_;
  std::optional<http::request_parser<http::string_body>> parser_;
};

// ---------------------------------------------------------------------------------------------

bool Server::Impl::host_ok(const std::string& host) const {
  const std::string port =
      std::to_string(acceptor.is_open() ? acceptor.local_endpoint().port() : config.port);
  if (config.host == "0.0.0.0" || config.host == "::") return !host.empty();
  for (const std::string& h :
       {config.host, std::string("127.0.0.1"), std::string("localhost"), std::string("[::1]")}) {
    if (host == h + ":" + port) return true;
    if (host == h && port == "80") return true;
  }
  return false;
}

bool Server::Impl::origin_ok(const std::string& origin, const std::string& host) const {
  if (origin == "http://" + host) return true;
  for (const std::string& o : config.allowed_origins) {
    if (origin == o) return true;
  }
  return false;
}

std::optional<nlohmann::json> Server::Impl::handle_rpc(
    const std::shared_ptr<Session>& session, bool http_authorized, std::string_view text,
    std::function<void(nlohmann::json)> http_reply) {
  const std::variant<RpcRequest, RpcError> decoded =
      decode_request(text, config.max_json_depth, config.max_message_bytes);
  if (const RpcError* e = std::get_if<RpcError>(&decoded)) {
    ++stats.rejected;
    return rpc_error(e->id, e->code, e->message);
  }
  const RpcRequest& req = std::get<RpcRequest>(decoded);
  // A notification (no id) is carried out but never answered (JSON-RPC 2.0 §4.1): the answer
  // becomes "discarded" (WebSocket: nothing sent; HTTP: 204).
  const bool notification = !req.id.has_value();
  std::function<void(nlohmann::json)> reply = std::move(http_reply);
  if (notification && reply) {
    reply = [r = std::move(reply)](nlohmann::json) {
      r(nlohmann::json(nlohmann::json::value_t::discarded));
    };
  }
  std::optional<nlohmann::json> response =
      handle_request(session, http_authorized, req, reply, notification);
  if (notification && response) return nlohmann::json(nlohmann::json::value_t::discarded);
  return response;
}

std::optional<nlohmann::json> Server::Impl::handle_request(
    const std::shared_ptr<Session>& session, bool http_authorized, const RpcRequest& req,
    std::function<void(nlohmann::json)> http_reply, bool notification) {
  const nlohmann::json id = req.id.value_or(nullptr);
  const std::string& m = req.method;
  const bool authorized = session ? session->authenticated : http_authorized;

  if (m == "authenticate") {
    const auto t = req.params.find("token");
    if (t == req.params.end() || !t->is_string()) {
      return rpc_error(id, kInvalidParams, "authenticate needs {\"token\": string}");
    }
    if (!constant_time_equal(t->get<std::string>(), config.token)) {
      ++stats.rejected;
      return rpc_error(id, kUnauthorized, "wrong token");
    }
    if (!session) return rpc_result(id, {{"authenticated", true}, {"controller", controller == 0}});
    session->authenticated = true;
    if (controller == 0) controller = session->id();
    return rpc_result(id, {{"authenticated", true}, {"controller", controller == session->id()}});
  }
  if (m == "status") return rpc_result(id, status());
  if (m == "subscribe" || m == "unsubscribe") {
    if (!session) return rpc_error(id, kNotAllowed, m + " needs the WebSocket API (/ws)");
    const auto topics = req.params.find("topics");
    if (topics == req.params.end() || !topics->is_array() || topics->empty()) {
      return rpc_error(id, kInvalidParams, m + " needs {\"topics\": [names]} (or [\"*\"])");
    }
    std::set<std::string> names;
    for (const nlohmann::json& t : *topics) {
      if (!t.is_string()) return rpc_error(id, kInvalidParams, "topic names are strings");
      const std::string name = t;
      if (name == "*") {
        names.insert(kTopics.begin(), kTopics.end());
      } else if (std::find(kTopics.begin(), kTopics.end(), name) == kTopics.end()) {
        return rpc_error(id, kInvalidParams, "unknown topic \"" + name + "\"");
      } else {
        names.insert(name);
      }
    }
    if (m == "unsubscribe") {
      for (const std::string& n : names) session->subscriptions.erase(n);
      std::vector<std::string> remaining;
      for (const auto& [name, sub] : session->subscriptions) {
        (void)sub;
        remaining.push_back(name);
      }
      return rpc_result(id, {{"topics", remaining}});
    }
    double rate = 20.0;
    if (const auto r = req.params.find("rate_hz"); r != req.params.end()) {
      if (!r->is_number() || !(r->get<double>() >= 0.1 && r->get<double>() <= 100.0)) {
        return rpc_error(id, kInvalidParams, "rate_hz must be a number in [0.1, 100]");
      }
      rate = r->get<double>();
    }
    for (const std::string& n : names) session->subscriptions[n] = {1.0 / rate, Clock::now()};
    if (names.count("scene")) {
      session->send_json(
          rpc_notification("telemetry", {{"topic", "scene"},
                                         {"stamp", wall_seconds()},
                                         {"data", scene_json(context, runner.planes_R())}}));
      session->subscriptions.erase("scene");  // static: sent once
    }
    return rpc_result(
        id, {{"topics", std::vector<std::string>(names.begin(), names.end())}, {"rate_hz", rate}});
  }
  static const std::map<std::string, pipeline::CommandKind> kCommands = {
      {"start_grasp", pipeline::CommandKind::kStartGrasp},
      {"abort", pipeline::CommandKind::kAbort},
      {"home", pipeline::CommandKind::kHome},
      {"enable", pipeline::CommandKind::kEnable},
      {"disable", pipeline::CommandKind::kDisable},
      {"reset", pipeline::CommandKind::kReset}};
  const auto c = kCommands.find(m);
  if (c == kCommands.end()) return rpc_error(id, kMethodNotFound, "no method \"" + m + "\"");
  if (!req.params.empty()) {
    return rpc_error(id, kInvalidParams, m + " takes no parameters");
  }
  // abort only ever holds the arm: anyone connected may press the red button.
  if (!authorized && c->second != pipeline::CommandKind::kAbort) {
    ++stats.rejected;
    return rpc_error(id, kUnauthorized, m + " moves the robot: authenticate with the token first");
  }
  if (controller != 0 && (!session || controller != session->id()) &&
      c->second != pipeline::CommandKind::kAbort) {
    return rpc_error(id, kNotAllowed, "another session controls the robot (you may abort)");
  }
  if (session && authorized && controller == 0) controller = session->id();
  const std::uint64_t command_id = next_command_id++;
  if (!runner.post({command_id, c->second})) {
    return rpc_error(id, kNotAllowed, "command queue full; try again");
  }
  Pending p;
  if (session) p.session = session;
  p.rpc_id = id;
  p.method = m;
  p.deadline = Clock::now() + kReplyTimeout;
  p.http_reply = std::move(http_reply);
  p.notification = notification;
  pending[command_id] = std::move(p);
  return std::nullopt;
}

nlohmann::json recording_json(const pipeline::McapRecorder& r) {
  const pipeline::RecorderStats st = r.stats();
  nlohmann::json by_topic = nlohmann::json::object();
  const auto channels = foxglove_channels();
  for (std::size_t i = 0; i < st.written_by_channel.size() && i < channels.size(); ++i) {
    by_topic[channels[i].topic] = st.written_by_channel[i];
  }
  return {{"path", r.path().string()},
          {"messages", st.written},
          {"queued", st.queued},
          {"dropped", st.dropped},
          {"bytes", st.bytes},
          {"by_topic", by_topic},
          {"error", st.error.empty() ? nlohmann::json(nullptr) : nlohmann::json(st.error)}};
}

void Server::Impl::accept() {
  acceptor.async_accept([self = shared_from_this()](beast::error_code ec, tcp::socket socket) {
    if (ec) {
      if (ec != net::error::operation_aborted) self->accept();
      return;
    }
    std::make_shared<HttpSession>(self, std::move(socket))->start();
    self->accept();
  });
}

void Server::Impl::on_tick() {
  const Clock::time_point now = Clock::now();
  const Timestamp pace_now = pipeline::monotonic_now();
  robot = runner.robot();
  perception = runner.perception();
  task = runner.task();
  camera_stats = runner.camera();
  frame_checks = runner.frame_checks();
  frame = runner.frame();
  perceived = runner.perceived();

  // Command replies.
  auto answer = [&](Pending& p, const nlohmann::json& response) {
    if (p.notification && !p.http_reply) return;
    if (p.http_reply) {
      p.http_reply(response);
    } else if (auto s = p.session.lock()) {
      s->send_json(response);
    }
  };
  while (std::optional<pipeline::CommandReply> r = runner.poll_reply()) {
    auto it = pending.find(r->id);
    if (it == pending.end()) continue;
    if (r->status.is_ok()) {
      answer(it->second,
             rpc_result(it->second.rpc_id, {{"accepted", true}, {"task_state", r->state_after}}));
    } else {
      answer(it->second,
             rpc_error(it->second.rpc_id, rpc_code_for(r->status), r->status.message()));
    }
    pending.erase(it);
  }
  for (auto it = pending.begin(); it != pending.end();) {
    if (now > it->second.deadline) {
      answer(it->second,
             rpc_error(it->second.rpc_id, kNotAllowed, "no reply from the task thread"));
      it = pending.erase(it);
    } else {
      ++it;
    }
  }

  // Collect live sessions; drop stalled ones.
  std::vector<std::shared_ptr<Session>> live;
  for (auto it = sessions.begin(); it != sessions.end();) {
    std::shared_ptr<Session> s = it->second.lock();
    if (!s) {
      if (controller == it->first) controller = 0;
      it = sessions.erase(it);
      continue;
    }
    if (s->stalled()) {
      ++stats.stalled_disconnects;
      s->close(websocket::close_code::policy_error);
      if (controller == it->first) controller = 0;
      it = sessions.erase(it);
      continue;
    }
    live.push_back(std::move(s));
    ++it;
  }
  stats.clients = sessions.size();

  // Events → every client.
  while (std::optional<pipeline::RuntimeEvent> e = runner.poll_event()) {
    // Same clock as the telemetry stamps (wall time), so clients can order them.
    nlohmann::json params = {{"type", e->type}, {"stamp", wall_seconds()}};
    if (e->type == "task_state") {
      params["from"] = e->from;
      params["to"] = e->to;
      params["reason"] = e->reason;
      if (!e->detail.empty()) params["detail"] = e->detail;
    } else if (e->type == "task_finished") {
      params["outcome"] = e->detail;
      params["state"] = e->to;
      params["reason"] = e->reason;
    } else {
      params["level"] = e->level;
      params["message"] = e->reason + (e->detail.empty() ? "" : ": " + e->detail);
    }
    const auto text = std::make_shared<const std::string>(rpc_notification("event", params).dump());
    const std::string message = e->type == "task_state"
                                    ? e->from + " -> " + e->to + " (" + e->reason + ")"
                                    : e->reason + (e->detail.empty() ? "" : ": " + e->detail);
    std::shared_ptr<const std::string> fox;  // the foxglove.Log, built for the first subscriber
    std::uint64_t fox_log_ns = 0;
    if (config.recorder != nullptr) {
      fox_log_ns = wall_ns_of(e->stamp);
      fox = std::make_shared<const std::string>(foxglove_log(fox_log_ns, e->level, message).dump());
      config.recorder->record(kFoxgloveLogChannel - 1, fox_log_ns, fox);
    }
    for (const auto& s : live) {
      if (!s->foxglove()) {
        s->send(text, false, false);
        continue;
      }
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel != kFoxgloveLogChannel) continue;
        if (!fox) {
          const std::uint64_t ns = wall_ns_of(e->stamp);
          fox_log_ns = ns;
          fox = std::make_shared<const std::string>(foxglove_log(ns, e->level, message).dump());
        }
        s->send(std::make_shared<const std::string>(foxglove_message_data(sid, fox_log_ns, *fox)),
                true, true);
      }
    }
  }

  // Telemetry (built lazily, once per topic per tick).
  const pipeline::PipelineTiming timing_now = runner.timing();
  std::map<std::string, std::shared_ptr<const std::string>> built;
  const double stamp = wall_seconds();
  auto topic_text = [&](const std::string& topic) {
    auto it = built.find(topic);
    if (it != built.end()) return it->second;
    nlohmann::json data;
    if (topic == "robot") data = robot_json(context, robot);
    if (topic == "needle") data = needle_json(context, perception);
    if (topic == "task") data = task_json(task);
    if (topic == "timing") data = timing_json(timing_now);
    if (topic == "camera") {
      if (frame.seq != last_camera_seq || !camera_text) {
        last_camera_seq = frame.seq;
        camera_text = std::make_shared<const std::string>(
            rpc_notification("telemetry", {{"topic", "camera"},
                                           {"stamp", stamp},
                                           {"data", camera_json(frame, perception, task)}})
                .dump());
      }
      built[topic] = camera_text;
      return camera_text;
    }
    auto text = std::make_shared<const std::string>(
        rpc_notification("telemetry", {{"topic", topic}, {"stamp", stamp}, {"data", data}}).dump());
    built[topic] = text;
    return text;
  };
  // Foxglove messages per channel, built lazily, once per tick.
  FoxgloveTick fox_tick;
  fox_tick.robot = &robot;
  fox_tick.perceived = &perceived;
  fox_tick.task = &task;
  fox_tick.timing = &timing_now;
  fox_tick.now = pace_now;
  fox_channels->begin(fox_tick);
  for (const auto& s : live) {
    if (s->foxglove()) {
      if (!s->fox_pacer.tick(pace_now)) continue;
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel == kFoxgloveLogChannel) continue;  // sent with the events
        if (!s->fox_pacer.due(channel)) continue;
        if (const auto seq = fox_channels->seq(channel); seq && !s->fox_pacer.fresh(sid, *seq))
          continue;
        const std::optional<FoxgloveMessage>& m = fox_channels->message(channel);
        if (!m) continue;
        s->send(std::make_shared<const std::string>(foxglove_message_data(sid, m->ns, m->payload)),
                true, true);
      }
      continue;
    }
    for (const std::string& topic : kTopics) {
      if (topic == "scene") continue;
      if (!s->due(topic, now)) continue;
      if (topic == "camera" && frame.left.empty()) continue;
      s->send(topic_text(topic), false, true);
    }
  }

  // The recording: every channel, paced as for a session subscribed to all of them.
  if (config.recorder != nullptr && !config.recorder->failed()) {
    offer_due_channels(*fox_channels, recorder_pacer, pace_now,
                       [&](int id, const FoxgloveMessage& m) {
                         config.recorder->record(static_cast<std::size_t>(id - 1), m.ns,
                                                 std::make_shared<const std::string>(m.payload));
                       });
  }
  if (config.recorder != nullptr && config.recorder->failed() && !recorder_failure_reported) {
    // Once: the recording has stopped (a full disk, a failed write); the task goes on.
    recorder_failure_reported = true;
    const std::string why = "recording stopped: " + config.recorder->stats().error;
    std::cerr << "needlepick: " << why << "\n";
    const auto text = std::make_shared<const std::string>(
        rpc_notification(
            "event",
            {{"type", "log"}, {"stamp", wall_seconds()}, {"level", "error"}, {"message", why}})
            .dump());
    const std::uint64_t ns = wall_ns_of(pipeline::monotonic_now());
    const std::string log = foxglove_log(ns, "error", why).dump();
    for (const auto& s : live) {
      if (!s->foxglove()) {
        s->send(text, false, false);
        continue;
      }
      for (const auto& [sid, channel] : s->fox_subscriptions) {
        if (channel == kFoxgloveLogChannel) {
          s->send(std::make_shared<const std::string>(foxglove_message_data(sid, ns, log)), true,
                  true);
        }
      }
    }
  }

  timer.expires_after(kTick);
  timer.async_wait([self = shared_from_this()](beast::error_code ec) {
    if (!ec) self->on_tick();
  });
}

Server::Server(ServerConfig config, pipeline::ControllerPort& runner)
    : impl_(std::make_shared<Impl>(std::move(config), runner)) {}

Server::~Server() { stop(); }

Status Server::listen() {
  Impl& m = *impl_;
  beast::error_code ec;
  const net::ip::address address = net::ip::make_address(m.config.host, ec);
  if (ec)
    return Status(StatusCode::kInvalidArgument, "listen: bad address '" + m.config.host + "'");
  const tcp::endpoint endpoint(address, m.config.port);
  m.acceptor.open(endpoint.protocol(), ec);
  if (!ec) m.acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) m.acceptor.bind(endpoint, ec);
  if (!ec) m.acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) {
    return Status(
        StatusCode::kUnavailable,
        "listen on " + m.config.host + ":" + std::to_string(m.config.port) + ": " + ec.message());
  }
  return Status::ok();
}

std::uint16_t Server::port() const {
  return impl_->acceptor.is_open() ? impl_->acceptor.local_endpoint().port() : impl_->config.port;
}

void Server::run(bool handle_signals) {
  Impl& m = *impl_;
  if (handle_signals) {
    m.signals.add(SIGINT);
    m.signals.add(SIGTERM);
    m.signals.async_wait([this](beast::error_code ec, int) {
      if (!ec) stop();
    });
  }
  m.accept();
  m.on_tick();
  m.io.run();
}

void Server::stop() {
  auto m = impl_;
  net::post(m->io, [m] {
    beast::error_code ec;
    m->acceptor.close(ec);
    m->timer.cancel();
    m->signals.cancel(ec);
    m->io.stop();
  });
}

ServerStats Server::stats() const { return impl_->stats; }

}  // namespace needlepick::server
