// JSON views of the pipeline's snapshots: the `status` result and the telemetry topics of
// the API's telemetry topics (robot, needle, task, timing, camera, scene; docs/api.md). Pure
// functions of their inputs.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "pipeline/controller_port.h"

namespace needlepick::server {

struct TelemetryContext {
  const PsmModel* model = nullptr;
  const NeedleModel* needle = nullptr;
  Pose X_RE = Pose::Identity();
  Pose X_RW = Pose::Identity();
  std::string backend;
  /// camera.source of the system config ("sim", "video", …).
  std::string camera_source = "sim";
  /// The stereo calibration the pipeline uses (Foxglove's calibration channels, overlays).
  const StereoRig* rig = nullptr;
};

nlohmann::json status_json(const TelemetryContext& c, const pipeline::RobotSnapshot& robot,
                           const pipeline::PerceptionSnapshot& perception,
                           const pipeline::TaskSnapshot& task,
                           const pipeline::CameraSnapshot& camera = {},
                           const pipeline::FrameChecksSnapshot& checks = {});
/// The camera's counters and the frame checks' refusals (status "camera").
nlohmann::json camera_status_json(const TelemetryContext& c, const pipeline::CameraSnapshot& camera,
                                  const pipeline::FrameChecksSnapshot& checks);
nlohmann::json robot_json(const TelemetryContext& c, const pipeline::RobotSnapshot& robot);
nlohmann::json needle_json(const TelemetryContext& c, const pipeline::PerceptionSnapshot& p);
nlohmann::json task_json(const pipeline::TaskSnapshot& t);
nlohmann::json timing_json(const pipeline::PipelineTiming& t);
nlohmann::json scene_json(const TelemetryContext& c,
                          const std::vector<std::array<Vector3, 4>>& planes_R);
/// JPEG-encodes both eyes (quality ~70) with the overlay data; empty object without a frame.
nlohmann::json camera_json(const pipeline::FrameSnapshot& f, const pipeline::PerceptionSnapshot& p,
                           const pipeline::TaskSnapshot& t);

nlohmann::json vec_json(const Vector3& v);
/// Base64 (RFC 4648) of bytes.
std::string base64(const unsigned char* data, std::size_t size);

}  // namespace needlepick::server
