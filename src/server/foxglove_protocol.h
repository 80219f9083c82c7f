// The Foxglove WebSocket protocol (JSON encoding) as the server speaks it: the channels it
// advertises and the decoding of client messages. Pure functions: no sockets, no state, so they
// are unit-tested and fuzzed directly. The session (server.cc) applies what they decode.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <map>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "core/time.h"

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

/// Channel ids, in the order advertised (ids are never reused for another topic).
inline constexpr int kFoxgloveImageChannel = 1;              // /camera/left/image
inline constexpr int kFoxgloveAnnotationsChannel = 2;        // /camera/left/annotations
inline constexpr int kFoxgloveTfChannel = 3;                 // /tf
inline constexpr int kFoxgloveNeedlePoseChannel = 4;         // /needle/pose
inline constexpr int kFoxgloveLogChannel = 5;                // /log
inline constexpr int kFoxgloveRobotChannel = 6;              // /robot/joints
inline constexpr int kFoxgloveTaskChannel = 7;               // /task/state
inline constexpr int kFoxgloveNeedleChannel = 8;             // /needle
inline constexpr int kFoxgloveTimingChannel = 9;             // /timing
inline constexpr int kFoxgloveRightImageChannel = 10;        // /camera/right/image
inline constexpr int kFoxgloveLeftCalibrationChannel = 11;   // /camera/left/calibration
inline constexpr int kFoxgloveRightCalibrationChannel = 12;  // /camera/right/calibration
inline constexpr int kFoxgloveSceneChannel = 13;             // /scene
inline constexpr int kFoxgloveGraspPlanChannel = 14;         // /grasp/plan
inline constexpr int kFoxgloveToolPoseChannel = 15;          // /tool/pose
/// The camera channels, paced at the camera rate (5 Hz) rather than the telemetry rate.
constexpr bool foxglove_camera_channel(int id) {
  return id == kFoxgloveImageChannel || id == kFoxgloveAnnotationsChannel ||
         id == kFoxgloveRightImageChannel;
}

/// When a Foxglove subscriber (a WebSocket session, or the recording) is sent what: every
/// channel at 20 Hz, the camera channels at 5 Hz, the calibrations once a second;
/// a message that carries a sequence number (a frame's, a robot sample's) once per
/// subscription. Pacing starts at the first start(): everything is due at once then.
/// Times are the caller's clock (the pipeline's monotonic clock live, the simulated one in a
/// lock-step evaluation).
class FoxglovePacer {
 public:
  static constexpr double kPeriod_s = 0.05, kCameraPeriod_s = 0.2, kSlowPeriod_s = 1.0;

  void start(Timestamp now);
  bool started() const { return started_; }
  /// Advances the timers to `now`; false when nothing is due (not started, or too early).
  bool tick(Timestamp now);
  /// After a tick() that returned true: whether `channel` is due in it.
  bool due(int channel) const;
  /// True the first time subscription `key` is offered sequence number `seq` (records it).
  bool fresh(std::uint32_t key, std::uint64_t seq);
  void forget(std::uint32_t key) { sent_seq_.erase(key); }

 private:
  bool started_ = false;
  Timestamp next_{0}, next_camera_{0}, next_slow_{0};
  bool camera_due_ = false, slow_due_ = false;
  std::map<std::uint32_t, std::uint64_t> sent_seq_;
};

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
