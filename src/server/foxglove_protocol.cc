#include "server/foxglove_protocol.h"

#include <limits>
#include <nlohmann/json.hpp>
#include <optional>

#include "server/rpc.h"

namespace needlepick::server {
namespace {

using nlohmann::json;

constexpr const char* kImageSchema =
    R"({"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"data":{"type":"string","contentEncoding":"base64"},"format":{"type":"string"}}})";
constexpr const char* kPoseInFrameSchema =
    R"({"type":"object","properties":{"timestamp":{"type":"object"},"frame_id":{"type":"string"},"pose":{"type":"object","properties":{"position":{"type":"object"},"orientation":{"type":"object"}}}}})";
constexpr const char* kCalibrationSchema =
    R"({"type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"frame_id":{"type":"string"},"width":{"type":"integer","minimum":0},"height":{"type":"integer","minimum":0},"distortion_model":{"type":"string"},"D":{"type":"array","items":{"type":"number"}},"K":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"R":{"type":"array","items":{"type":"number"},"minItems":9,"maxItems":9},"P":{"type":"array","items":{"type":"number"},"minItems":12,"maxItems":12}}})";

const FoxgloveChannel kChannels[] =
    {
        {kFoxgloveImageChannel, "/camera/left/image", "foxglove.CompressedImage", kImageSchema},
        {kFoxgloveAnnotationsChannel, "/camera/left/annotations", "foxglove.ImageAnnotations",
         R"({"type":"object","properties":{"circles":{"type":"array"},"points":{"type":"array"},"texts":{"type":"array"}}})"},
        {kFoxgloveTfChannel, "/tf", "foxglove.FrameTransforms",
         R"({"type":"object","properties":{"transforms":{"type":"array","items":{"type":"object","properties":{"timestamp":{"type":"object"},"parent_frame_id":{"type":"string"},"child_frame_id":{"type":"string"},"translation":{"type":"object"},"rotation":{"type":"object"}}}}}})"},
        {kFoxgloveNeedlePoseChannel, "/needle/pose", "foxglove.PoseInFrame", kPoseInFrameSchema},
        {kFoxgloveLogChannel, "/log", "foxglove.Log",
         R"({"type":"object","properties":{"timestamp":{"type":"object"},"level":{"type":"integer","minimum":0,"maximum":5},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer"}}})"},
        {kFoxgloveRobotChannel, "/robot/joints", "needlepick.RobotState",
         R"({"type":"object","properties":{"operating_state":{"type":"object","properties":{"state":{"type":"string"},"is_homed":{"type":"boolean"},"is_busy":{"type":"boolean"},"sub_state":{"type":"string"}}},"measured_js":{"type":"object","properties":{"position":{"type":"array","items":{"type":["number","null"]}}}},"setpoint_js":{"type":"object","properties":{"position":{"type":"array","items":{"type":["number","null"]}}}},"jaw":{"type":"object","properties":{"position":{"type":["number","null"]},"setpoint":{"type":["number","null"]}}},"tool_tip_R_m":{"type":["array","null"]},"frames_R_m":{"type":"array"},"stale":{"type":"boolean"},"link":{"type":"object"},"io_errors":{"type":"object"},"link_problem":{"type":["string","null"]},"joint_control":{"type":"string"}}})"},
        {kFoxgloveTaskChannel, "/task/state", "needlepick.Task",
         R"({"type":"object","properties":{"state":{"type":"string"},"phase":{"type":"string"},"pbvs_error_m":{"type":"array"},"pbvs_error_norm_m":{"type":"number"},"target_R_m":{"type":"array"},"tip_R_m":{"type":"array"}}})"},
        {kFoxgloveNeedleChannel, "/needle",
         "needlepick.Needle", R"({"type":"object","properties":{"state":{"type":"string"},"tracked":{"type":"boolean"},"markers_px":{"type":"object"},"markers_R_m":{"type":"array"},"arc_R_m":{"type":"array"},"position_m":{"type":["array","null"]},"X_RN":{"type":["array","null"]},"frame":{"type":"string"},"markers_used":{"type":"integer"},"latency_ms":{"type":"number"},"seq":{"type":"integer"}}})"},
        {kFoxgloveTimingChannel, "/timing", "needlepick.Timing",
         R"({"type":"object","properties":{"threads":{"type":"object","additionalProperties":{"type":"object","properties":{"rate_hz":{"type":"number"},"period_ms":{"type":"object"},"compute_ms":{"type":"object"},"wakeup_late_max_ms":{"type":"number"},"overruns":{"type":"integer"},"iterations":{"type":"integer"}}}}}})"},
        {kFoxgloveRightImageChannel, "/camera/right/image", "foxglove.CompressedImage",
         kImageSchema},
        {kFoxgloveLeftCalibrationChannel, "/camera/left/calibration", "foxglove.CameraCalibration",
         kCalibrationSchema},
        {kFoxgloveRightCalibrationChannel, "/camera/right/calibration",
         "foxglove.CameraCalibration", kCalibrationSchema},
        {kFoxgloveSceneChannel, "/scene", "foxglove.SceneUpdate",
         R"({"type":"object","properties":{"deletions":{"type":"array"},"entities":{"type":"array"}}})"},
        {kFoxgloveGraspPlanChannel, "/grasp/plan", "foxglove.PoseInFrame", kPoseInFrameSchema},
        {kFoxgloveToolPoseChannel, "/tool/pose", "foxglove.PoseInFrame", kPoseInFrameSchema},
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

void FoxglovePacer::start(Timestamp now) {
  if (started_) return;
  started_ = true;
  next_ = next_camera_ = next_slow_ = now;
}

bool FoxglovePacer::tick(Timestamp now) {
  if (!started_ || now < next_) return false;
  const auto after = [&](double period_s) { return now + from_seconds(period_s); };
  next_ = after(kPeriod_s);
  camera_due_ = now >= next_camera_;
  if (camera_due_) next_camera_ = after(kCameraPeriod_s);
  slow_due_ = now >= next_slow_;
  if (slow_due_) next_slow_ = after(kSlowPeriod_s);
  return true;
}

bool FoxglovePacer::due(int channel) const {
  if (foxglove_camera_channel(channel)) return camera_due_;
  if (channel == kFoxgloveLeftCalibrationChannel || channel == kFoxgloveRightCalibrationChannel) {
    return slow_due_;
  }
  return true;
}

bool FoxglovePacer::fresh(std::uint32_t key, std::uint64_t seq) {
  const auto [it, inserted] = sent_seq_.try_emplace(key, seq);
  if (inserted) return true;
  if (it->second == seq) return false;
  it->second = seq;
  return true;
}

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
