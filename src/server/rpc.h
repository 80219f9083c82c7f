// JSON-RPC 2.0 request decoding and responses. Pure functions: no sockets, no state,
// so they are unit-tested and fuzzed directly.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "core/status.h"

namespace needlepick::server {

/// The API's error codes (docs/api.md; −32004 is ours: rate limited).
enum RpcCode : int {
  kParseError = -32700,
  kInvalidRequest = -32600,
  kMethodNotFound = -32601,
  kInvalidParams = -32602,
  kUnauthorized = -32001,
  kNotAllowed = -32002,
  kRefusedForSafety = -32003,
  kRateLimited = -32004,
};

struct RpcRequest {
  /// The request id (number, string or null); absent for a notification.
  std::optional<nlohmann::json> id;
  std::string method;
  /// Always an object (absent params → {}).
  nlohmann::json params = nlohmann::json::object();
};

struct RpcError {
  int code = kInvalidRequest;
  std::string message;
  /// The id to answer with (null when it could not be read).
  nlohmann::json id = nullptr;
};

/// Parses `text` as JSON no deeper than `max_depth` (objects/arrays nested) and no longer than
/// `max_bytes`, then checks the JSON-RPC 2.0 envelope. Batches are refused (invalid request).
/// Error messages are valid UTF-8, so a response carrying one always serialises. Never throws.
std::variant<RpcRequest, RpcError> decode_request(std::string_view text, int max_depth,
                                                  std::size_t max_bytes);

/// Parses JSON with a depth limit; nullopt (and `why`, printable ASCII) when malformed or too
/// deep. Never throws.
std::optional<nlohmann::json> parse_limited(std::string_view text, int max_depth, std::string& why);

nlohmann::json rpc_result(const nlohmann::json& id, nlohmann::json result);
nlohmann::json rpc_error(const nlohmann::json& id, int code, const std::string& message);
nlohmann::json rpc_notification(const std::string& method, nlohmann::json params);

/// The JSON-RPC code for a Status refused by the pipeline.
int rpc_code_for(const Status& status);

}  // namespace needlepick::server
