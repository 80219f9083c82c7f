// Fuzz target: the Foxglove WebSocket client-message decoder (server/foxglove_protocol.h), fed
// from the text frames of any Foxglove client (no token needed). Checks the decoder's promises:
// subscriptions name advertised channels and stay within the limit, unknown channels are not
// advertised, errors are printable ASCII, every status the session would send serialises, and
// a decoded subscribe or unsubscribe, written back as JSON, decodes to the same message.
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <string_view>
#include <variant>

#include "fuzz_check.h"
#include "server/foxglove_protocol.h"

namespace {

using needlepick::fuzz::serialises;

using namespace needlepick::server;

constexpr int kDepth = 32;  // ServerConfig::max_json_depth

bool advertised(std::uint32_t channel) {
  for (const FoxgloveChannel& c : foxglove_channels()) {
    if (static_cast<std::uint32_t>(c.id) == channel) return true;
  }
  return false;
}

nlohmann::json status(int level, const std::string& message) {
  return {{"op", "status"}, {"level", level}, {"message", message}};
}

void check_subscribe(const FoxgloveSubscribe& s) {
  NEEDLEPICK_FUZZ_CHECK(s.subscriptions.size() + s.unknown_channels.size() <=
                        kMaxFoxgloveSubscriptions);
  nlohmann::json list = nlohmann::json::array();
  for (const FoxgloveSubscribe::Subscription& sub : s.subscriptions) {
    NEEDLEPICK_FUZZ_CHECK(sub.channel_id >= 0);
    NEEDLEPICK_FUZZ_CHECK(advertised(static_cast<std::uint32_t>(sub.channel_id)));
    list.push_back({{"id", sub.id}, {"channelId", sub.channel_id}});
  }
  for (const std::uint32_t channel : s.unknown_channels) {
    NEEDLEPICK_FUZZ_CHECK(!advertised(channel));
  }
  // Round trip (the known subscriptions only: the order of known and unknown is not kept).
  const FoxgloveClientMessage again = decode_foxglove_message(
      nlohmann::json{{"op", "subscribe"}, {"subscriptions", list}}.dump(), kDepth);
  const auto* back = std::get_if<FoxgloveSubscribe>(&again);
  NEEDLEPICK_FUZZ_CHECK(back != nullptr);
  NEEDLEPICK_FUZZ_CHECK(back->unknown_channels.empty());
  NEEDLEPICK_FUZZ_CHECK(back->subscriptions.size() == s.subscriptions.size());
  for (std::size_t i = 0; i < s.subscriptions.size(); ++i) {
    NEEDLEPICK_FUZZ_CHECK(back->subscriptions[i].id == s.subscriptions[i].id);
    NEEDLEPICK_FUZZ_CHECK(back->subscriptions[i].channel_id == s.subscriptions[i].channel_id);
  }
}

void check_unsubscribe(const FoxgloveUnsubscribe& u) {
  const FoxgloveClientMessage again = decode_foxglove_message(
      nlohmann::json{{"op", "unsubscribe"}, {"subscriptionIds", u.subscription_ids}}.dump(),
      kDepth);
  const auto* back = std::get_if<FoxgloveUnsubscribe>(&again);
  NEEDLEPICK_FUZZ_CHECK(back != nullptr);
  NEEDLEPICK_FUZZ_CHECK(back->subscription_ids == u.subscription_ids);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  const FoxgloveClientMessage message = decode_foxglove_message(text, kDepth);
  if (const auto* bad = std::get_if<FoxgloveMalformed>(&message)) {
    NEEDLEPICK_FUZZ_CHECK(!bad->message.empty());
    for (const char c : bad->message) NEEDLEPICK_FUZZ_CHECK(c >= 0x20 && c < 0x7f);
    NEEDLEPICK_FUZZ_CHECK(serialises(status(2, bad->message)));
  } else if (const auto* subscribe = std::get_if<FoxgloveSubscribe>(&message)) {
    check_subscribe(*subscribe);
  } else if (const auto* unsubscribe = std::get_if<FoxgloveUnsubscribe>(&message)) {
    check_unsubscribe(*unsubscribe);
  } else {
    const std::string& op = std::get<FoxgloveUnsupported>(message).op;
    NEEDLEPICK_FUZZ_CHECK(op != "subscribe" && op != "unsubscribe");
    NEEDLEPICK_FUZZ_CHECK(serialises(status(1, "unsupported op \"" + op + "\"")));
  }
  return 0;
}
