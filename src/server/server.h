// The HTTP + WebSocket server on one port, on Boost.Beast, single-threaded:
// whoever calls run() is the io thread (needlepick run's main thread). It reads the pipeline only
// through the controller's port (pipeline::ControllerPort: latest values and queues), so it can
// never block the pipeline.
//
//   GET /                 the status page (web/index.html); static files of web/; /vendor/X
//                         serves web/node_modules/X (npm libraries, never committed)
//   GET /healthz          200 "ok"
//   GET /api/status       the `status` result
//   POST /api/rpc         one JSON-RPC 2.0 request; motion needs `Authorization: Bearer TOKEN`
//   GET /ws (upgrade)     JSON-RPC 2.0 + telemetry notifications
//   upgrade with subprotocol foxglove.sdk.v1 / foxglove.websocket.v1 (any path): the Foxglove
//                         WebSocket protocol, JSON encoding
//
// Safety of the endpoint: `Host` must name this server (DNS-rebinding), a browser `Origin` must
// be this server's (or allow-listed), motion needs the token, one controlling session at a time
// (others may abort), messages ≤ 64 KiB (WebSocket close 1009; HTTP 413), JSON depth ≤ 32,
// per-client bounded queues dropping the oldest telemetry and disconnecting clients that stay
// stalled, a per-client request rate limit, handshake and idle timeouts.
#pragma once

#include <cstdint>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/status.h"
#include "pipeline/controller_port.h"
#include "pipeline/mcap_recorder.h"

namespace needlepick::server {

struct ServerConfig {
  std::string host = "127.0.0.1";
  std::uint16_t port = 8080;  // 0: any free port (see Server::port())
  std::string token;
  std::filesystem::path web_root;
  std::size_t max_message_bytes = 64 * 1024;
  int max_json_depth = 32;
  /// Telemetry messages a client may have queued; beyond, the oldest telemetry is dropped.
  std::size_t client_queue_limit = 64;
  /// A client whose queue stays full this long is disconnected. Unit: s.
  double stalled_client_timeout_s = 5.0;
  /// Requests per second per client (burst twice that).
  double request_rate_per_s = 20.0;
  double handshake_timeout_s = 5.0;
  /// Idle WebSocket connections are pinged and closed after this long without answer. Unit: s.
  double idle_timeout_s = 30.0;
  int max_clients = 128;
  /// Extra accepted Origin values (exact, e.g. "https://app.foxglove.dev").
  std::vector<std::string> allowed_origins;
  /// camera.source of the system config, reported in `status`.
  std::string camera_source = "sim";
  /// The recording (`run --record`): fed every tick as a subscriber of every Foxglove channel
  /// would be, the channel of index i being the channel of id i + 1. Null: none. Owned by the
  /// caller; outlives the server.
  pipeline::McapRecorder* recorder = nullptr;
};

/// `{"path","messages","queued","dropped","bytes","by_topic":{topic: n},"error"}` of a
/// recording (the `recording` of `status`, and `run`'s last line).
nlohmann::json recording_json(const pipeline::McapRecorder& recorder);

struct ServerStats {
  std::uint64_t connections = 0;
  std::uint64_t requests = 0;
  std::uint64_t rejected = 0;  // bad Host/Origin, oversize, rate limited, malformed
  std::uint64_t telemetry_sent = 0;
  std::uint64_t telemetry_dropped = 0;
  std::uint64_t stalled_disconnects = 0;
  std::size_t clients = 0;
};

class Server {
 public:
  Server(ServerConfig config, pipeline::ControllerPort& runner);
  ~Server();
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  /// Binds and listens; errors name the address.
  Status listen();
  std::uint16_t port() const;
  /// Serves until stop() (or SIGINT/SIGTERM when `handle_signals`).
  void run(bool handle_signals);
  /// Thread-safe.
  void stop();
  ServerStats stats() const;

  struct Impl;

 private:
  std::shared_ptr<Impl> impl_;
};

}  // namespace needlepick::server
