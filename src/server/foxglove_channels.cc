#include "server/foxglove_channels.h"

#include <utility>

#include "server/foxglove_messages.h"

namespace needlepick::server {

FoxgloveChannelBuilder::FoxgloveChannelBuilder(const TelemetryContext& context,
                                               std::vector<std::array<Vector3, 4>> boards_R,
                                               std::function<std::uint64_t(Timestamp)> ns_of)
    : context_(context), boards_R_(std::move(boards_R)), ns_of_(std::move(ns_of)) {}

void FoxgloveChannelBuilder::begin(const FoxgloveTick& tick) {
  tick_ = tick;
  built_.clear();
  const pipeline::PerceivedSnapshot& perceived = *tick_.perceived;
  shown_ns_ = ns_of_(perceived.frame.capture_stamp);
  now_ns_ = ns_of_(tick_.now);
  shown_pose_ = perceived.perception.valid &&
                perceived.perception.output.needle.state != NeedleTrackState::kLost;
  if (shown_pose_ != scene_tracked_) {
    scene_tracked_ = shown_pose_;
    ++scene_version_;  // the needle appears in or leaves the scene now, not at the next second
  }
}

std::optional<std::uint64_t> FoxgloveChannelBuilder::seq(int channel) const {
  switch (channel) {
    case kFoxgloveImageChannel:
    case kFoxgloveRightImageChannel:
    case kFoxgloveAnnotationsChannel:
    case kFoxgloveNeedlePoseChannel:
    case kFoxgloveNeedleChannel:
      return tick_.perceived->frame.seq;
    case kFoxgloveToolPoseChannel:
      return tick_.robot->seq;  // only sent while fresh, so a new sample comes with a new seq
    case kFoxgloveSceneChannel:
      // A new version when tracking starts or stops, and once a second for late joiners and
      // for seeking in a recording.
      return (scene_version_ << 32) | (now_ns_ / 1000000000ULL & 0xffffffffULL);
    default:
      return std::nullopt;  // /robot/joints included: its stale flag and counters change
                            // without a new sample
  }
}

const std::optional<FoxgloveMessage>& FoxgloveChannelBuilder::message(int channel) {
  if (auto it = built_.find(channel); it != built_.end()) return it->second;
  const pipeline::RobotSnapshot& robot = *tick_.robot;
  const pipeline::TaskSnapshot& task = *tick_.task;
  const pipeline::PerceivedSnapshot& perceived = *tick_.perceived;
  const pipeline::FrameSnapshot& shown = perceived.frame;
  const PerceptionOutput& shown_out = perceived.perception.output;
  std::optional<FoxgloveMessage> m;
  const auto make = [&](std::uint64_t ns, const nlohmann::json& j) {
    m = FoxgloveMessage{ns, j.dump()};
  };
  switch (channel) {
    case kFoxgloveImageChannel:
    case kFoxgloveRightImageChannel: {
      // Encoded once per frame, whichever subscriber's tick asks first.
      const bool left = channel == kFoxgloveImageChannel;
      std::optional<FoxgloveMessage>& cached = image_cache_[left ? 0 : 1];
      if (image_cache_seq_[left ? 0 : 1] != shown.seq || !cached) {
        image_cache_seq_[left ? 0 : 1] = shown.seq;
        cached.reset();
        if (auto j = foxglove_compressed_image(shown_ns_, left ? "E" : "F",
                                               left ? shown.left : shown.right)) {
          cached = FoxgloveMessage{shown_ns_, j->dump()};
        }
      }
      m = cached;
      break;
    }
    case kFoxgloveAnnotationsChannel: {
      if (shown.left.empty() || context_.rig == nullptr) break;
      ImageOverlay overlay;
      if (perceived.perception.valid) overlay.observation = &shown_out.observation;
      if (shown_pose_) {
        overlay.X_EN = &shown_out.needle.X_EN;
        overlay.needle = context_.needle;
      }
      // The tool band when the task looked for it in this very frame.
      if (task.tool_frame_stamp == shown.capture_stamp && task.tool_frame_stamp.count() != 0) {
        overlay.tool = &task.tool;
      }
      make(shown_ns_, foxglove_image_annotations(shown_ns_, *context_.rig, overlay));
      break;
    }
    case kFoxgloveLeftCalibrationChannel:
    case kFoxgloveRightCalibrationChannel: {
      if (context_.rig == nullptr) break;
      const bool left = channel == kFoxgloveLeftCalibrationChannel;
      if (auto j = foxglove_camera_calibration(now_ns_, left ? "E" : "F", *context_.rig,
                                               left ? Eye::kLeft : Eye::kRight)) {
        make(now_ns_, *j);
      }
      break;
    }
    case kFoxgloveTfChannel: {
      // The fixed transforms now; the arm's at its measurement, the needle's at its frame.
      nlohmann::json tfs = nlohmann::json::array();
      tfs.push_back(foxglove_transform(now_ns_, "R", "W", context_.X_RW));
      tfs.push_back(foxglove_transform(now_ns_, "R", "E", context_.X_RE));
      if (context_.rig != nullptr) {
        tfs.push_back(foxglove_transform(now_ns_, "E", "F", context_.rig->X_FE().inverse()));
      }
      if (context_.model != nullptr && robot.measured.all_finite()) {
        const std::uint64_t robot_ns = ns_of_(robot.stamp);
        tfs.push_back(
            foxglove_transform(robot_ns, "R", "K", context_.model->forward(robot.measured)));
        tfs.push_back(foxglove_transform(robot_ns, "R", "T",
                                         context_.model->forward_tool_tip(robot.measured)));
      }
      if (shown_pose_)
        tfs.push_back(foxglove_transform(shown_ns_, "E", "N", shown_out.needle.X_EN));
      make(now_ns_, {{"transforms", tfs}});
      break;
    }
    case kFoxgloveNeedlePoseChannel:
      if (shown_pose_) {
        make(shown_ns_,
             foxglove_pose_in_frame(shown_ns_, "R", context_.X_RE * shown_out.needle.X_EN));
      }
      break;
    case kFoxgloveSceneChannel:
      if (context_.needle == nullptr) break;
      make(now_ns_, foxglove_scene_update(now_ns_, boards_R_, *context_.needle, shown_pose_));
      break;
    case kFoxgloveGraspPlanChannel:
      if (task.telemetry.plan) {
        const std::uint64_t ns = ns_of_(task.stamp);
        make(ns, foxglove_pose_in_frame(ns, "R", task.telemetry.plan->X_RT_grasp));
      }
      break;
    case kFoxgloveToolPoseChannel:
      // The jaw tip from the measured joints, moved by the tool loop's correction when in use.
      if (context_.model != nullptr && !robot.stale && robot.measured.all_finite()) {
        Pose X_RT = context_.model->forward_tool_tip(robot.measured);
        if (task.telemetry.tool_correction_valid) {
          X_RT.translation() += task.telemetry.tool_correction_R;
        }
        const std::uint64_t ns = ns_of_(robot.stamp);
        make(ns, foxglove_pose_in_frame(ns, "R", X_RT));
      }
      break;
    case kFoxgloveRobotChannel:
      make(ns_of_(robot.stamp), robot_json(context_, robot));
      break;
    case kFoxgloveTaskChannel:
      make(ns_of_(task.stamp), task_json(task));
      break;
    case kFoxgloveNeedleChannel:
      if (perceived.perception.valid) make(shown_ns_, needle_json(context_, perceived.perception));
      break;
    case kFoxgloveTimingChannel:
      if (tick_.timing != nullptr) make(now_ns_, timing_json(*tick_.timing));
      break;
    default:
      break;
  }
  return built_[channel] = std::move(m);
}

std::vector<pipeline::RecordChannel> recorded_channels() {
  std::vector<pipeline::RecordChannel> out;
  for (const FoxgloveChannel& c : foxglove_channels()) {
    out.push_back({c.topic, c.schema_name, c.schema});
  }
  return out;
}

void offer_due_channels(FoxgloveChannelBuilder& builder, FoxglovePacer& pacer, Timestamp now,
                        const std::function<void(int, const FoxgloveMessage&)>& sink) {
  if (!pacer.tick(now)) return;
  for (const FoxgloveChannel& c : foxglove_channels()) {
    if (c.id == kFoxgloveLogChannel || !pacer.due(c.id)) continue;
    const std::optional<std::uint64_t> seq = builder.seq(c.id);
    if (seq && !pacer.fresh(static_cast<std::uint32_t>(c.id), *seq)) continue;
    const std::optional<FoxgloveMessage>& m = builder.message(c.id);
    if (m) sink(c.id, *m);
  }
}

}  // namespace needlepick::server
