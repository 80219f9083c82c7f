#include "server/rpc.h"

#include <variant>

namespace needlepick::server {
namespace {

// nlohmann's parse errors quote the bytes last read, which may be invalid UTF-8: such a message
// would make dump() throw when it is sent back. Reduce it to printable ASCII, and cut it short
// (the quoted token can be as long as the request).
std::string printable_message(std::string_view text) {
  constexpr std::size_t kMaxLength = 200;
  std::string out;
  for (const char c : text.substr(0, kMaxLength)) out += (c >= 0x20 && c < 0x7f) ? c : '?';
  if (text.size() > kMaxLength) out += "...";
  return out;
}

}  // namespace

std::optional<nlohmann::json> parse_limited(std::string_view text, int max_depth,
                                            std::string& why) {
  int depth = 0;
  bool too_deep = false;
  // nlohmann's parser callback sees every nesting step; refusing deeper input there keeps
  // hostile documents from costing stack or memory.
  const nlohmann::json::parser_callback_t limit = [&](int d, nlohmann::json::parse_event_t event,
                                                      nlohmann::json&) {
    if (event == nlohmann::json::parse_event_t::object_start ||
        event == nlohmann::json::parse_event_t::array_start) {
      depth = d + 1;
      if (depth > max_depth) too_deep = true;
    }
    return !too_deep;
  };
  try {
    nlohmann::json j = nlohmann::json::parse(text.begin(), text.end(), limit, true, false);
    if (too_deep) {
      why = "JSON nested deeper than " + std::to_string(max_depth);
      return std::nullopt;
    }
    return j;
  } catch (const nlohmann::json::exception& e) {
    why = too_deep ? "JSON nested deeper than " + std::to_string(max_depth)
                   : printable_message(e.what());
    return std::nullopt;
  }
}

std::variant<RpcRequest, RpcError> decode_request(std::string_view text, int max_depth,
                                                  std::size_t max_bytes) {
  if (text.size() > max_bytes) {
    return RpcError{kInvalidRequest, "message larger than " + std::to_string(max_bytes) + " bytes",
                    nullptr};
  }
  std::string why;
  const std::optional<nlohmann::json> doc = parse_limited(text, max_depth, why);
  if (!doc) return RpcError{kParseError, "parse error: " + why, nullptr};
  const nlohmann::json& j = *doc;
  if (j.is_array()) return RpcError{kInvalidRequest, "batches are not supported", nullptr};
  if (!j.is_object()) return RpcError{kInvalidRequest, "request must be a JSON object", nullptr};
  nlohmann::json id = nullptr;
  const auto id_it = j.find("id");
  if (id_it != j.end()) {
    if (!(id_it->is_number() || id_it->is_string() || id_it->is_null())) {
      return RpcError{kInvalidRequest, "\"id\" must be a number, a string or null", nullptr};
    }
    id = *id_it;
  }
  const auto v = j.find("jsonrpc");
  if (v == j.end() || !v->is_string() || v->get<std::string>() != "2.0") {
    return RpcError{kInvalidRequest, "\"jsonrpc\" must be \"2.0\"", id};
  }
  const auto m = j.find("method");
  if (m == j.end() || !m->is_string()) {
    return RpcError{kInvalidRequest, "\"method\" must be a string", id};
  }
  RpcRequest r;
  if (id_it != j.end()) r.id = id;
  r.method = m->get<std::string>();
  const auto p = j.find("params");
  if (p != j.end()) {
    if (p->is_null()) {
      // treated as absent
    } else if (!p->is_object()) {
      return RpcError{kInvalidParams, "\"params\" must be an object", id};
    } else {
      r.params = *p;
    }
  }
  for (const auto& [key, value] : j.items()) {
    (void)value;
    if (key != "jsonrpc" && key != "id" && key != "method" && key != "params") {
      return RpcError{kInvalidRequest, "unknown member \"" + key + "\"", id};
    }
  }
  return r;
}

nlohmann::json rpc_result(const nlohmann::json& id, nlohmann::json result) {
  return {{"jsonrpc", "2.0"}, {"id", id}, {"result", std::move(result)}};
}

nlohmann::json rpc_error(const nlohmann::json& id, int code, const std::string& message) {
  return {{"jsonrpc", "2.0"}, {"id", id}, {"error", {{"code", code}, {"message", message}}}};
}

nlohmann::json rpc_notification(const std::string& method, nlohmann::json params) {
  return {{"jsonrpc", "2.0"}, {"method", method}, {"params", std::move(params)}};
}

int rpc_code_for(const Status& status) {
  switch (status.code()) {
    case StatusCode::kInvalidArgument:
      return kInvalidParams;
    case StatusCode::kFailedPrecondition:
      return kNotAllowed;
    case StatusCode::kUnsafe:
    case StatusCode::kUnreachable:
    case StatusCode::kStale:
    case StatusCode::kFault:
      return kRefusedForSafety;
    default:
      return kNotAllowed;
  }
}

}  // namespace needlepick::server
