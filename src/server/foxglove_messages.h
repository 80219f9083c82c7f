// The Foxglove messages the server publishes, built from the pipeline's snapshots: pure
// functions from data to the JSON of foxglove/schemas (JSON encoding), and the binary frame that
// carries one to a subscriber. Every message is stamped by the caller with the time of what it
// shows (a frame's capture, a robot measurement), in ns since the Unix epoch.
#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/frames.h"
#include "vision/needle_model.h"
#include "vision/stereo_observation.h"
#include "vision/stereo_rig.h"
#include "vision/tool_marker_observer.h"

namespace needlepick::server {

/// `{"sec","nsec"}` of a time in ns since the epoch.
nlohmann::json foxglove_time(std::uint64_t ns);

/// A server "Message Data" frame of the Foxglove WebSocket protocol: opcode 0x01, the
/// subscription id (u32, little-endian), the log time (u64 ns, little-endian), the payload.
std::string foxglove_message_data(std::uint32_t subscription_id, std::uint64_t log_time_ns,
                                  std::string_view payload);

/// foxglove.LogLevel of an event level: "debug" 1, "info" 2, "warning" 3, "error" 4, "fatal" 5,
/// anything else 0 (UNKNOWN).
int foxglove_log_level(std::string_view level);

/// foxglove.Log from the server ("needlepick").
nlohmann::json foxglove_log(std::uint64_t ns, std::string_view level, const std::string& message);

/// foxglove.CompressedImage (JPEG) of an 8-bit BGR image; nothing for an empty image.
std::optional<nlohmann::json> foxglove_compressed_image(std::uint64_t ns, const char* frame_id,
                                                        const cv::Mat& bgr, int jpeg_quality = 70);

/// foxglove.CameraCalibration of one eye of the rig as it delivers its images: raw (distorted)
/// images, so K and D are the eye's, R is the identity and P = [K | 0] in the eye's own frame
/// (E for the left eye, F for the right; /tf places them). plumb_bob for OpenCV's 5 coefficients
/// (fewer are padded with zeros), rational_polynomial for 8; nothing for OpenCV's 12- and
/// 14-coefficient models (thin prism, tilt), which Foxglove cannot draw.
std::optional<nlohmann::json> foxglove_camera_calibration(std::uint64_t ns, const char* frame_id,
                                                          const StereoRig& rig, Eye eye);

/// What the left image's overlay shows, all in the left eye's pixels.
struct ImageOverlay {
  const StereoObservation* observation = nullptr;  // markers found (circles); null: none
  /// Needle pose in E and its model (the arc and the grasp point, projected); null: none.
  const Pose* X_EN = nullptr;
  const NeedleModel* needle = nullptr;
  /// The instrument's tool band as the task observed it in this frame (a circle and a label
  /// when found); null: none.
  const ToolMarkerObservation* tool = nullptr;
};

/// foxglove.ImageAnnotations for the left eye: a circle per marker found, the needle arc as a
/// line strip and its grasp point (projected with the rig when the pose is given and the arc is
/// in front of the eye), the tool band when given; every element stamped `ns`.
nlohmann::json foxglove_image_annotations(std::uint64_t ns, const StereoRig& rig,
                                          const ImageOverlay& overlay);

/// foxglove.SceneUpdate for the 3D panel: entity "workspace" in R (each board an outlined,
/// translucent quad from its four corners), and entity "needle" in N, locked to that frame (the
/// wire's centreline as a line strip of its diameter) while `needle_tracked`, else its deletion.
nlohmann::json foxglove_scene_update(std::uint64_t ns,
                                     const std::vector<std::array<Vector3, 4>>& boards_R,
                                     const NeedleModel& needle, bool needle_tracked);

/// foxglove.PoseInFrame.
nlohmann::json foxglove_pose_in_frame(std::uint64_t ns, const char* frame_id, const Pose& X);

/// One foxglove.FrameTransform: `child` in `parent` (X_parent_child).
nlohmann::json foxglove_transform(std::uint64_t ns, const char* parent, const char* child,
                                  const Pose& X_parent_child);

}  // namespace needlepick::server
