#include "server/server_internal.h"

namespace needlepick::server {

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
