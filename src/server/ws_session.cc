#include "server/server_internal.h"

namespace needlepick::server {

void Session::start(http::request<http::string_body> req) {
  websocket::stream_base::timeout t =
      websocket::stream_base::timeout::suggested(beast::role_type::server);
  t.handshake_timeout =
      std::chrono::milliseconds(static_cast<long long>(server_->config.handshake_timeout_s * 1000));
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

void Session::send(std::shared_ptr<const std::string> data, bool binary, bool telemetry) {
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

void Session::send_json(const nlohmann::json& j, bool telemetry) {
  send(std::make_shared<const std::string>(j.dump()), false, telemetry);
}

bool Session::stalled() const {
  return full_since_ && std::chrono::duration<double>(Clock::now() - *full_since_).count() >
                            server_->config.stalled_client_timeout_s;
}

void Session::close(websocket::close_code code) {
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

bool Session::due(const std::string& topic, Clock::time_point now) {
  auto it = subscriptions.find(topic);
  if (it == subscriptions.end()) return false;
  if (now < it->second.next) return false;
  double period = it->second.period_s;
  if (topic == "camera") period = std::max(period, 1.0 / kCameraMax_hz);
  it->second.next =
      now + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(period));
  return true;
}

void Session::read() {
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

void Session::write_next() {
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

}  // namespace needlepick::server
