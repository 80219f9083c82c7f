#include "server/server_internal.h"

#include <algorithm>
#include <set>
#include <variant>

namespace needlepick::server {

void Session::on_text(const std::string& text, bool is_text) {
  ++server_->stats.requests;
  if (!is_text) {
    send_json(rpc_error(nullptr, kInvalidRequest, "binary frames are not JSON-RPC"));
    return;
  }
  if (!limiter.allow()) {
    ++server_->stats.rejected;
    send_json(rpc_error(
        nullptr, kRateLimited,
        "rate limited: more than " + std::to_string(limiter.rate) + " requests per second"));
    return;
  }
  const std::optional<nlohmann::json> response =
      server_->handle_rpc(shared_from_this(), false, text, nullptr);
  if (response && !response->is_discarded()) send_json(*response);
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

}  // namespace needlepick::server
