// Fuzz target: the JSON-RPC request decoder (server/rpc.h), fed from WebSocket text frames and
// from the body of POST /api/rpc. Checks what decode_request promises besides not crashing: a
// request has a method and an object of params and a legal id; an error carries a code of the
// contract and an id the server may echo; both serialise into a response (a response that
// dump() refuses would escape the server's handler); limits only ever refuse more.
#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "fuzz_check.h"
#include "server/rpc.h"

namespace {

using needlepick::fuzz::serialises;

using namespace needlepick;
using namespace needlepick::server;

// The server's limits (ServerConfig), and tighter ones that the input can reach.
constexpr int kDepth = 32;
constexpr std::size_t kBytes = 64 * 1024;
constexpr int kTightDepth = 3;
constexpr std::size_t kTightBytes = 200;

bool legal_id(const nlohmann::json& id) { return id.is_number() || id.is_string() || id.is_null(); }

bool contract_code(int code) {
  return code == kParseError || code == kInvalidRequest || code == kInvalidParams;
}

void check(const std::variant<RpcRequest, RpcError>& decoded, std::string_view text,
           std::size_t max_bytes) {
  if (const auto* request = std::get_if<RpcRequest>(&decoded)) {
    NEEDLEPICK_FUZZ_CHECK(text.size() <= max_bytes);
    NEEDLEPICK_FUZZ_CHECK(request->params.is_object());
    NEEDLEPICK_FUZZ_CHECK(!request->id || legal_id(*request->id));
    NEEDLEPICK_FUZZ_CHECK(serialises(rpc_result(request->id.value_or(nullptr), request->params)));
    NEEDLEPICK_FUZZ_CHECK(serialises(rpc_error(request->id.value_or(nullptr), kMethodNotFound,
                                               "no method \"" + request->method + "\"")));
    return;
  }
  const RpcError& error = std::get<RpcError>(decoded);
  NEEDLEPICK_FUZZ_CHECK(contract_code(error.code));
  NEEDLEPICK_FUZZ_CHECK(!error.message.empty());
  NEEDLEPICK_FUZZ_CHECK(legal_id(error.id));
  NEEDLEPICK_FUZZ_CHECK(serialises(rpc_error(error.id, error.code, error.message)));
  if (text.size() > max_bytes) NEEDLEPICK_FUZZ_CHECK(error.code == kInvalidRequest);
}

int depth_of(const nlohmann::json& j) {
  if (!j.is_structured()) return 0;
  int deepest = 0;
  for (const nlohmann::json& child : j) deepest = std::max(deepest, depth_of(child));
  return deepest + 1;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);

  const auto decoded = decode_request(text, kDepth, kBytes);
  check(decoded, text, kBytes);
  const auto tight = decode_request(text, kTightDepth, kTightBytes);
  check(tight, text, kTightBytes);
  // What passes the tight limits passes the server's, and decodes the same.
  if (const auto* t = std::get_if<RpcRequest>(&tight)) {
    const auto* r = std::get_if<RpcRequest>(&decoded);
    NEEDLEPICK_FUZZ_CHECK(r != nullptr);
    NEEDLEPICK_FUZZ_CHECK(r->method == t->method && r->params == t->params && r->id == t->id);
  }

  std::string why;
  const std::optional<nlohmann::json> doc = parse_limited(text, kTightDepth, why);
  if (doc) {
    NEEDLEPICK_FUZZ_CHECK(depth_of(*doc) <= kTightDepth);
    NEEDLEPICK_FUZZ_CHECK(*doc == nlohmann::json::parse(text));
  } else {
    NEEDLEPICK_FUZZ_CHECK(!why.empty());
    for (const char c : why) NEEDLEPICK_FUZZ_CHECK(c >= 0x20 && c < 0x7f);
  }

  // The Status → code mapping answers every code the pipeline may refuse with.
  if (size > 0) {
    const auto code = static_cast<StatusCode>(data[0] % 10);
    const int rpc = rpc_code_for(Status(code, "refused"));
    NEEDLEPICK_FUZZ_CHECK(rpc == kInvalidParams || rpc == kNotAllowed || rpc == kRefusedForSafety);
  }
  return 0;
}
