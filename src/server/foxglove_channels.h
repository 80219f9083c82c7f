// What each Foxglove channel shows at one moment of the controller, built from its snapshots:
// the messages a WebSocket subscriber gets and a recording holds, whether the moment comes from
// the real-time pipeline or from a lock-step trial. Each channel's message is built only when
// asked and at most once per tick (an image is JPEG-encoded once per frame, across ticks); a
// channel with nothing valid to show now (no frame yet, the needle not tracked) has none.
#pragma once

#include <array>
#include <cstdint>
#include <functional>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/frames.h"
#include "core/time.h"
#include "pipeline/controller_port.h"
#include "pipeline/mcap_recorder.h"
#include "server/foxglove_protocol.h"
#include "server/telemetry_json.h"

namespace needlepick::server {

/// One message: its stamp (ns since the Unix epoch: the capture time of the frame it shows,
/// the robot's measurement time, or the tick's time) and its JSON.
struct FoxgloveMessage {
  std::uint64_t ns = 0;
  std::string payload;
};

/// What one tick shows. The snapshots must outlive the tick's message() calls.
struct FoxgloveTick {
  const pipeline::RobotSnapshot* robot = nullptr;
  const pipeline::PerceivedSnapshot* perceived = nullptr;
  const pipeline::TaskSnapshot* task = nullptr;
  /// /timing's content; null: that channel has nothing (a lock-step trial has no threads).
  const pipeline::PipelineTiming* timing = nullptr;
  /// The tick's time on the pipeline's clock.
  Timestamp now{0};
};

class FoxgloveChannelBuilder {
 public:
  /// `ns_of` maps a time of the pipeline's clock to ns since the Unix epoch. `context` is
  /// copied; the model, needle and rig it points to must outlive the builder.
  FoxgloveChannelBuilder(const TelemetryContext& context,
                         std::vector<std::array<Vector3, 4>> boards_R,
                         std::function<std::uint64_t(Timestamp)> ns_of);

  /// Starts a tick: what message() builds from now on shows `tick`.
  void begin(const FoxgloveTick& tick);

  /// The sequence number of what `channel` shows now when a subscriber must get it only once
  /// (a frame, a robot sample, a scene version); nothing for channels sent at every tick.
  /// Cheap: asked before anything is built or encoded.
  std::optional<std::uint64_t> seq(int channel) const;

  /// `channel`'s message in this tick, or nothing. Not for /log, which carries events.
  const std::optional<FoxgloveMessage>& message(int channel);

  std::uint64_t ns_of(Timestamp t) const { return ns_of_(t); }

 private:
  TelemetryContext context_;
  std::vector<std::array<Vector3, 4>> boards_R_;
  std::function<std::uint64_t(Timestamp)> ns_of_;
  FoxgloveTick tick_;
  std::uint64_t now_ns_ = 0, shown_ns_ = 0;
  bool shown_pose_ = false;
  std::map<int, std::optional<FoxgloveMessage>> built_;
  /// The last encoded image of each eye and the frame it shows.
  std::array<std::optional<FoxgloveMessage>, 2> image_cache_;
  std::array<std::uint64_t, 2> image_cache_seq_{~0ULL, ~0ULL};
  /// The scene's version: a new one when the needle's tracking starts or stops.
  std::uint64_t scene_version_ = 0;
  bool scene_tracked_ = false;
};

/// Every channel as a recording declares it (in channel id order: index = id − 1).
std::vector<pipeline::RecordChannel> recorded_channels();

/// Offers a recording the channels due now, paced and deduplicated by `pacer` as for a session
/// subscribed to every channel but /log (which the caller records with its events):
/// `sink(channel_id, message)` for each.
void offer_due_channels(FoxgloveChannelBuilder& builder, FoxglovePacer& pacer, Timestamp now,
                        const std::function<void(int, const FoxgloveMessage&)>& sink);

}  // namespace needlepick::server
