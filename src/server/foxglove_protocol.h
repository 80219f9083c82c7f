// The Foxglove WebSocket protocol (JSON encoding) as the server speaks it: the channels it
// advertises and the decoding of client messages. Pure functions: no sockets, no state, so they
// are unit-tested and fuzzed directly. The session (server.cc) applies what they decode.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace needlepick::server {

/// One advertised channel (JSON encoding; schema names after Foxglove's schemas where one fits).
struct FoxgloveChannel {
  int id;
  const char* topic;
  const char* schema_name;
  const char* schema;
};

/// Every channel the server advertises, in channel id order.
std::span<const FoxgloveChannel> foxglove_channels();

/// Channel ids the session treats specially.
inline constexpr int kFoxgloveImageChannel = 1;
inline constexpr int kFoxgloveAnnotationsChannel = 2;
inline constexpr int kFoxgloveLogChannel = 5;

/// A session holds at most this many subscriptions, and a subscribe message carries at most
/// this many: every subscription costs one message per telemetry tick (20 Hz), so an unbounded
/// number would let one client make the server copy payloads without end. Foxglove subscribes
/// once per channel.
inline constexpr std::size_t kMaxFoxgloveSubscriptions = 64;

/// `{"op":"subscribe","subscriptions":[{"id":u32,"channelId":u32},…]}`.
struct FoxgloveSubscribe {
  struct Subscription {
    std::uint32_t id = 0;
    int channel_id = 0;  // an advertised channel
  };
  std::vector<Subscription> subscriptions;
  /// Channel ids the message named that the server does not advertise (not subscribed).
  std::vector<std::uint32_t> unknown_channels;
};

/// `{"op":"unsubscribe","subscriptionIds":[u32,…]}`.
struct FoxgloveUnsubscribe {
  std::vector<std::uint32_t> subscription_ids;
};

/// A well-formed message whose op the server does not implement (advertise, getParameters, …).
struct FoxgloveUnsupported {
  std::string op;
};

/// A message that cannot be read; nothing of it is applied. `message` is printable ASCII.
struct FoxgloveMalformed {
  std::string message;
};

using FoxgloveClientMessage =
    std::variant<FoxgloveSubscribe, FoxgloveUnsubscribe, FoxgloveUnsupported, FoxgloveMalformed>;

/// Decodes one text message: JSON no deeper than `max_depth`, an object with a string "op";
/// subscribe and unsubscribe are checked completely (ids are integers in [0, 2³²−1], at most
/// kMaxFoxgloveSubscriptions of them) before anything is returned. Never throws.
FoxgloveClientMessage decode_foxglove_message(std::string_view text, int max_depth);

}  // namespace needlepick::server
