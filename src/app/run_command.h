// `needlepick run`: the real-time pipeline and the HTTP/WebSocket server (DESIGN B1–B3).
#pragma once

#include <filesystem>
#include <memory>
#include <vector>

#include "app/cli.h"
#include "app/system_config.h"
#include "control/task_config.h"
#include "firmware_sim/render_config.h"
#include "firmware_sim/scene_config.h"
#include "pipeline/realtime_runner.h"
#include "vision/vision_config.h"

namespace needlepick::app {

std::vector<Subcommand> run_commands();

/// The files `run` loads besides the system configuration (and those it names); each defaults
/// to the shipped one (--task, --vision, --scene, --camera).
struct RunFiles {
  std::filesystem::path task = control::default_task_config_path();
  std::filesystem::path vision = default_vision_config_path();
  /// The simulated scene the endoscope films, and the endoscope (renderer) itself.
  std::filesystem::path scene = firmware_sim::default_scene_config_path();
  std::filesystem::path camera = firmware_sim::default_renderer_config_path();
};

/// Builds the pipeline `needlepick run` runs from a system configuration: robot backend,
/// calibration (checked), vision and task configs, and the simulated endoscope. Starts nothing.
/// Throws ConfigError naming the file and field.
std::unique_ptr<pipeline::RealtimeRunner> make_pipeline(const SystemConfig& cfg,
                                                        const RunFiles& files,
                                                        pipeline::PipelineConfig config);

}  // namespace needlepick::app
