// `needlepick run`: the real-time pipeline and the HTTP/WebSocket server.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <vector>

#include "app/cli.h"
#include "app/system_config.h"
#include "control/task_config.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "pipeline/realtime_runner.h"
#include "vision/vision_config.h"

namespace needlepick::app {

std::vector<Subcommand> run_commands();

/// The files `run` loads besides the system configuration (and those it names): the shipped
/// ones of `config_dir` unless given (--task, --vision, --scene, --camera).
struct RunFiles {
  /// The shipped configuration (data_paths().config for `run`); also where the sim robot's
  /// configuration finds the files it leaves out. Required.
  std::filesystem::path config_dir;
  /// Empty: config_dir's task.json and vision/vision.json.
  std::filesystem::path task;
  std::filesystem::path vision;
  /// The simulated scene the `sim` camera films, and that camera (renderer) itself; empty: the
  /// system config's camera/sim files, else config_dir's.
  std::filesystem::path scene;
  std::filesystem::path camera;
};

/// Builds the pipeline `needlepick run` runs from a system configuration: robot backend,
/// calibration (checked), vision and task configs, and the configured camera — or `camera`
/// when given (treated as a real one). Starts nothing. Throws ConfigError naming the file and
/// field, CliError "camera" for a camera that cannot be opened.
/// Opens a real camera ("video", "images", "device", "gstreamer", "mcap") delivering
/// `image_size`.
/// Throws CliError "camera" naming the eye and the reason when it cannot be opened or its
/// images are another size.
std::unique_ptr<StereoSource> open_camera(const CameraConfig& camera, cv::Size image_size);

/// Wraps the robot backend before the runner gets it (tests inject RobotIo faults this way).
using RobotIoWrapper = std::function<std::unique_ptr<RobotIo>(std::unique_ptr<RobotIo>)>;

std::unique_ptr<pipeline::RealtimeRunner> make_pipeline(const SystemConfig& cfg,
                                                        const RunFiles& files,
                                                        pipeline::PipelineConfig config,
                                                        std::unique_ptr<StereoSource> camera = {},
                                                        const RobotIoWrapper& wrap_robot = {});

}  // namespace needlepick::app
