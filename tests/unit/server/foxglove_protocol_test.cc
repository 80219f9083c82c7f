// Foxglove client-message decoding: subscribe and unsubscribe as Foxglove Studio sends them,
// unknown channels and ops, and malformed messages refused whole, with ids checked as u32.
#include "server/foxglove_protocol.h"

#include <catch2/catch.hpp>
#include <nlohmann/json.hpp>
#include <string>
#include <variant>

using namespace needlepick::server;

namespace {

constexpr int kDepth = 32;

template <typename T>
T decoded_as(const std::string& text) {
  const FoxgloveClientMessage m = decode_foxglove_message(text, kDepth);
  const auto* bad = std::get_if<FoxgloveMalformed>(&m);
  INFO(text << (bad ? " → " + bad->message : std::string()));
  REQUIRE(std::holds_alternative<T>(m));
  return std::get<T>(m);
}

std::string malformed(const std::string& text) {
  return decoded_as<FoxgloveMalformed>(text).message;
}

}  // namespace

TEST_CASE("foxglove: the advertised channels have distinct ids and JSON schemas",
          "[server][foxglove]") {
  const auto channels = foxglove_channels();
  REQUIRE(channels.size() == 15);
  for (std::size_t i = 0; i < channels.size(); ++i) {
    CHECK(channels[i].id == static_cast<int>(i) + 1);
    const auto schema = nlohmann::json::parse(channels[i].schema);  // throws unless JSON
    CHECK(schema["type"] == "object");
  }
  const auto topic = [&](int id) { return std::string(channels[id - 1].topic); };
  const auto schema_name = [&](int id) { return std::string(channels[id - 1].schema_name); };
  CHECK(topic(kFoxgloveImageChannel) == "/camera/left/image");
  CHECK(topic(kFoxgloveRightImageChannel) == "/camera/right/image");
  CHECK(topic(kFoxgloveLeftCalibrationChannel) == "/camera/left/calibration");
  CHECK(schema_name(kFoxgloveRightCalibrationChannel) == "foxglove.CameraCalibration");
  CHECK(topic(kFoxgloveRobotChannel) == "/robot/joints");
  CHECK(topic(kFoxgloveTaskChannel) == "/task/state");
  CHECK(schema_name(kFoxgloveSceneChannel) == "foxglove.SceneUpdate");
  CHECK(topic(kFoxgloveGraspPlanChannel) == "/grasp/plan");
  CHECK(topic(kFoxgloveToolPoseChannel) == "/tool/pose");
  CHECK(schema_name(kFoxgloveLogChannel) == "foxglove.Log");
  CHECK(foxglove_camera_channel(kFoxgloveRightImageChannel));
  CHECK_FALSE(foxglove_camera_channel(kFoxgloveLeftCalibrationChannel));
}

TEST_CASE("foxglove: subscribe and unsubscribe decode", "[server][foxglove]") {
  const auto s = decoded_as<FoxgloveSubscribe>(
      R"({"op":"subscribe","subscriptions":[{"id":1001,"channelId":3},{"id":4294967295,"channelId":1}]})");
  REQUIRE(s.subscriptions.size() == 2);
  CHECK(s.subscriptions[0].id == 1001);
  CHECK(s.subscriptions[0].channel_id == 3);
  CHECK(s.subscriptions[1].id == 4294967295u);
  CHECK(s.subscriptions[1].channel_id == kFoxgloveImageChannel);
  CHECK(s.unknown_channels.empty());

  const auto u =
      decoded_as<FoxgloveUnsubscribe>(R"({"op":"unsubscribe","subscriptionIds":[1001,0]})");
  CHECK(u.subscription_ids == std::vector<std::uint32_t>{1001, 0});
  CHECK(decoded_as<FoxgloveSubscribe>(R"({"op":"subscribe","subscriptions":[]})")
            .subscriptions.empty());
}

TEST_CASE("foxglove: unknown channels are reported, the others subscribed", "[server][foxglove]") {
  const auto s = decoded_as<FoxgloveSubscribe>(
      R"({"op":"subscribe","subscriptions":[{"id":5,"channelId":9999},{"id":6,"channelId":7},)"
      R"({"id":7,"channelId":0}]})");
  REQUIRE(s.subscriptions.size() == 1);
  CHECK(s.subscriptions[0].id == 6);
  CHECK(s.unknown_channels == std::vector<std::uint32_t>{9999, 0});
}

TEST_CASE("foxglove: other ops are unsupported, not malformed", "[server][foxglove]") {
  CHECK(decoded_as<FoxgloveUnsupported>(R"({"op":"getParameters","parameterNames":[]})").op ==
        "getParameters");
  CHECK(decoded_as<FoxgloveUnsupported>(R"({"op":""})").op.empty());
}

TEST_CASE("foxglove: malformed messages are refused whole", "[server][foxglove]") {
  CHECK(malformed("this is not json").rfind("malformed message: ", 0) == 0);
  CHECK(malformed(R"({"subscriptions":[]})") == "malformed message: no \"op\"");
  CHECK(malformed(R"({"op":3})") == "malformed message: no \"op\"");
  CHECK(malformed(R"(["op","subscribe"])") == "malformed message: no \"op\"");
  CHECK(malformed(std::string(100, '[') + std::string(100, ']')).find("deeper") !=
        std::string::npos);
  CHECK(malformed(R"({"op":"subscribe"})").rfind("malformed subscribe: ", 0) == 0);
  CHECK(malformed(R"({"op":"subscribe","subscriptions":{"id":1,"channelId":3}})")
            .find("must be an array") != std::string::npos);
  CHECK(malformed(R"({"op":"subscribe","subscriptions":[{"id":1,"channelId":3},7]})")
            .find("subscriptions[1] must be an object") != std::string::npos);
  CHECK(malformed(R"({"op":"subscribe","subscriptions":[{"channelId":3}]})")
            .find("subscriptions[0].id") != std::string::npos);
  CHECK(malformed(R"({"op":"subscribe","subscriptions":[{"id":1}]})")
            .find("subscriptions[0].channelId") != std::string::npos);
  CHECK(malformed(R"({"op":"unsubscribe"})").rfind("malformed unsubscribe: ", 0) == 0);
  CHECK(malformed(R"({"op":"unsubscribe","subscriptionIds":[1,"2"]})").find("subscriptionIds[1]") !=
        std::string::npos);
}

TEST_CASE("foxglove: ids must be integers in [0, 2^32-1]", "[server][foxglove]") {
  // The decoder this replaced read ids with get<std::uint32_t>() and get<int>(): -1 wrapped to
  // 4294967295, 1.5 became 1, and 1e20 or -1e300 (corpus regression_float_*) was a float to
  // integer conversion out of range, undefined behaviour.
  const std::string bad_ids[] = {"-1",         "1.5",   "1.0",  "1e20", "-1e300",
                                 "4294967296", "\"1\"", "null", "true", "18446744073709551615"};
  for (const std::string& id : bad_ids) {
    INFO(id);
    CHECK(malformed(R"({"op":"subscribe","subscriptions":[{"id":)" + id + R"(,"channelId":3}]})")
              .find(".id must be an integer") != std::string::npos);
    CHECK(malformed(R"({"op":"subscribe","subscriptions":[{"id":1,"channelId":)" + id + "}]}")
              .find(".channelId must be an integer") != std::string::npos);
    CHECK(malformed(R"({"op":"unsubscribe","subscriptionIds":[)" + id + "]}")
              .find("must be an integer") != std::string::npos);
  }
}

TEST_CASE("foxglove: one subscribe carries at most kMaxFoxgloveSubscriptions",
          "[server][foxglove]") {
  auto subscribe = [](std::size_t n) {
    std::string list;
    for (std::size_t i = 0; i < n; ++i) {
      // Appended piecewise: `const char* + std::string` trips GCC 12's -Wrestrict at -O3.
      if (i != 0) list += ',';
      list += R"({"id":)";
      list += std::to_string(i);
      list += R"(,"channelId":6})";
    }
    return R"({"op":"subscribe","subscriptions":[)" + list + "]}";
  };
  CHECK(decoded_as<FoxgloveSubscribe>(subscribe(kMaxFoxgloveSubscriptions)).subscriptions.size() ==
        kMaxFoxgloveSubscriptions);
  CHECK(malformed(subscribe(kMaxFoxgloveSubscriptions + 1)).find("more than") != std::string::npos);
}

TEST_CASE("foxglove: errors are printable ASCII", "[server][foxglove]") {
  const std::string message = malformed("{\"op\":\xff}");
  for (const char c : message) CHECK((c >= 0x20 && c < 0x7f));
}

TEST_CASE("foxglove: the pacer sends at 20 Hz, cameras at 5 Hz, calibrations at 1 Hz",
          "[server][foxglove]") {
  using namespace std::chrono_literals;
  FoxglovePacer pacer;
  const needlepick::Timestamp t0{0};
  CHECK_FALSE(pacer.tick(t0 + 1s));  // not started: nothing
  pacer.start(t0);
  REQUIRE(pacer.tick(t0));  // everything at once at the start
  CHECK(pacer.due(kFoxgloveTfChannel));
  CHECK(pacer.due(kFoxgloveImageChannel));
  CHECK(pacer.due(kFoxgloveLeftCalibrationChannel));
  CHECK_FALSE(pacer.tick(t0 + 10ms));  // too early
  REQUIRE(pacer.tick(t0 + 50ms));
  CHECK(pacer.due(kFoxgloveRobotChannel));
  CHECK_FALSE(pacer.due(kFoxgloveRightImageChannel));
  CHECK_FALSE(pacer.due(kFoxgloveLeftCalibrationChannel));
  CHECK(pacer.due(kFoxgloveSceneChannel));  // the scene is deduplicated by version instead
  REQUIRE(pacer.tick(t0 + 200ms));
  CHECK(pacer.due(kFoxgloveAnnotationsChannel));
  CHECK_FALSE(pacer.due(kFoxgloveRightCalibrationChannel));
  REQUIRE(pacer.tick(t0 + 1000ms));
  CHECK(pacer.due(kFoxgloveLeftCalibrationChannel));
  pacer.start(t0 + 1h);  // started already: unchanged
  CHECK(pacer.tick(t0 + 1050ms));
}

TEST_CASE("foxglove: the pacer offers each sequence number once per subscription",
          "[server][foxglove]") {
  FoxglovePacer pacer;
  CHECK(pacer.fresh(1, 10));
  CHECK_FALSE(pacer.fresh(1, 10));
  CHECK(pacer.fresh(2, 10));  // another subscription
  CHECK(pacer.fresh(1, 11));
  pacer.forget(1);
  CHECK(pacer.fresh(1, 11));  // subscribed again: sent again
}
