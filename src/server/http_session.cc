#include "server/server_internal.h"

#include <fstream>
#include <sstream>

namespace needlepick::server {

void HttpSession::start() { read(); }

void HttpSession::read() {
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

void HttpSession::respond(http::response<http::string_body> res, bool keep_alive) {
  res.set(http::field::server, "needlepick");
  res.set("X-Content-Type-Options", "nosniff");
  res.set(http::field::cache_control, "no-store");
  res.keep_alive(keep_alive);
  res.prepare_payload();
  auto sp = std::make_shared<http::response<http::string_body>>(std::move(res));
  http::async_write(stream_, *sp,
                    [self = shared_from_this(), sp, keep_alive](beast::error_code ec, std::size_t) {
                      if (ec || !keep_alive) {
                        beast::error_code ignored;
                        self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
                        return;
                      }
                      self->read();
                    });
}

void HttpSession::respond_text(http::status status, const std::string& body, bool keep_alive,
                               const std::string& type) {
  http::response<http::string_body> res{status, 11};
  res.set(http::field::content_type, type);
  res.body() = body;
  respond(std::move(res), keep_alive);
}

void HttpSession::on_request(http::request<http::string_body> req) {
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
    auto s = std::make_shared<Session>(server_, stream_.release_socket(), !chosen.empty(), chosen);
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
    const bool authorized = auth.rfind(bearer, 0) == 0 &&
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

void HttpSession::serve_file(const std::string& path, bool keep) {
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

}  // namespace needlepick::server
