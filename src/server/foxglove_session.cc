#include "server/server_internal.h"

#include <variant>

#include "pipeline/rt_thread.h"

namespace needlepick::server {

void Session::foxglove_hello() {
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

void Session::on_foxglove(const std::string& text, bool is_text) {
  ++server_->stats.requests;
  auto status = [&](int level, const std::string& message) {
    send_json({{"op", "status"}, {"level", level}, {"message", message}});
  };
  if (!is_text) {
    status(1, "binary client messages are not supported");
    return;
  }
  if (!limiter.allow()) {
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

}  // namespace needlepick::server
