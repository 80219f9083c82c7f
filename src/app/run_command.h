// `needlepick run`: the real-time pipeline and the HTTP/WebSocket server (DESIGN B1–B3).
#pragma once

#include <filesystem>
#include <memory>
#include <vector>

#include "app/cli.h"
#include "app/system_config.h"
#include "pipeline/realtime_runner.h"

namespace needlepick::app {

std::vector<Subcommand> run_commands();

/// Builds the pipeline `needlepick run` runs from a system configuration: robot backend,
/// calibration (checked), vision and task configs, and the simulated endoscope. Throws
/// ConfigError naming the file and field.
std::unique_ptr<pipeline::RealtimeRunner> make_pipeline(const SystemConfig& cfg,
                                                        const std::filesystem::path& task_file,
                                                        const std::filesystem::path& vision_file,
                                                        pipeline::PipelineConfig config);

}  // namespace needlepick::app
