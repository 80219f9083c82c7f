#include "server/foxglove_protocol.h"

#include <limits>
#include <nlohmann/json.hpp>
#include <optional>

#include "server/rpc.h"

namespace needlepick::server {
namespace {

using nlohmann::json;

const FoxgloveChannel kChannels[] = {
    {kFoxgloveImageChannel, "/camera/left/image", "foxglove.CompressedImage",
     R"({"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer"},"nsec":{"type":"integer"}}},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}}})"},
    {kFoxgloveAnnotationsChannel, "/camera/left/annotations", "foxglove.ImageAnnotations",
     R"({"type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array"},"texts":{"type":"array"}}})"},
    {3, "/tf", "foxglove.FrameTransforms",
     R"({"type":"object","properties":{"transforms":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object"},"rotation":{"type":"object"}}}}}})"},
    {4, "/needle/pose", "foxglove.PoseInFrame",
     R"({"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}}}})"},
    {kFoxgloveLogChannel, "/log", "foxglove.Log",
     R"({"type":"object","properties":{"timestamp":{"type":"object"},"level":{"type":"integer"},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer"}}})"},
    {6, "/robot", "needlepick.RobotState", R"({"type":"object"})"},
    {7, "/task", "needlepick.Task", R"({"type":"object"})"},
    {8, "/needle", "needlepick.Needle", R"({"type":"object"})"},
    {9, "/timing", "needlepick.Timing", R"({"type":"object"})"},
};

bool advertised(std::uint32_t channel_id) {
  for (const FoxgloveChannel& c : kChannels) {
    if (static_cast<std::uint32_t>(c.id) == channel_id) return true;
  }
  return false;
}

// A Foxglove id (SubscriptionId, ChannelId): an integer in [0, 2³²−1]. Floats are refused,
// even integral ones: converting an arbitrary double to an integer is undefined beyond range.
std::optional<std::uint32_t> read_id(const json& value) {
  if (!value.is_number_unsigned()) return std::nullopt;  // negative integers are number_integer
  const auto v = value.get<std::uint64_t>();
  if (v > std::numeric_limits<std::uint32_t>::max()) return std::nullopt;
  return static_cast<std::uint32_t>(v);
}

FoxgloveMalformed malformed(const std::string& op, const std::string& problem) {
  return {"malformed " + op + ": " + problem};
}

FoxgloveClientMessage decode_subscribe(const json& message) {
  const auto list = message.find("subscriptions");
  if (list == message.end() || !list->is_array()) {
    return malformed("subscribe", "\"subscriptions\" must be an array");
  }
  if (list->size() > kMaxFoxgloveSubscriptions) {
    return malformed("subscribe", "more than " + std::to_string(kMaxFoxgloveSubscriptions) +
                                      " subscriptions in one message");
  }
  FoxgloveSubscribe out;
  for (std::size_t i = 0; i < list->size(); ++i) {
    const json& s = (*list)[i];
    const std::string where = "subscriptions[" + std::to_string(i) + "]";
    if (!s.is_object()) return malformed("subscribe", where + " must be an object");
    const auto id = s.find("id");
    const auto channel = s.find("channelId");
    const std::optional<std::uint32_t> sid = id == s.end() ? std::nullopt : read_id(*id);
    const std::optional<std::uint32_t> cid = channel == s.end() ? std::nullopt : read_id(*channel);
    if (!sid) return malformed("subscribe", where + ".id must be an integer in [0, 4294967295]");
    if (!cid) {
      return malformed("subscribe", where + ".channelId must be an integer in [0, 4294967295]");
    }
    if (advertised(*cid)) {
      out.subscriptions.push_back({*sid, static_cast<int>(*cid)});
    } else {
      out.unknown_channels.push_back(*cid);
    }
  }
  return out;
}

FoxgloveClientMessage decode_unsubscribe(const json& message) {
  const auto list = message.find("subscriptionIds");
  if (list == message.end() || !list->is_array()) {
    return malformed("unsubscribe", "\"subscriptionIds\" must be an array");
  }
  FoxgloveUnsubscribe out;
  out.subscription_ids.reserve(list->size());
  for (std::size_t i = 0; i < list->size(); ++i) {
    const std::optional<std::uint32_t> sid = read_id((*list)[i]);
    if (!sid) {
      return malformed("unsubscribe", "subscriptionIds[" + std::to_string(i) +
                                          "] must be an integer in [0, 4294967295]");
    }
    out.subscription_ids.push_back(*sid);
  }
  return out;
}

}  // namespace

std::span<const FoxgloveChannel> foxglove_channels() { return kChannels; }

FoxgloveClientMessage decode_foxglove_message(std::string_view text, int max_depth) {
  try {
    std::string why;
    const std::optional<json> j = parse_limited(text, max_depth, why);
    if (!j) return FoxgloveMalformed{"malformed message: " + why};
    const auto op = j->find("op");  // end() for anything but an object
    if (op == j->end() || !op->is_string()) {
      return FoxgloveMalformed{"malformed message: no \"op\""};
    }
    const std::string& name = op->get_ref<const std::string&>();
    if (name == "subscribe") return decode_subscribe(*j);
    if (name == "unsubscribe") return decode_unsubscribe(*j);
    return FoxgloveUnsupported{name};
  } catch (const std::exception& e) {
    // Only allocation can fail above; the session answers with a status rather than dying.
    return FoxgloveMalformed{std::string("malformed message: ") + e.what()};
  }
}

}  // namespace needlepick::server
