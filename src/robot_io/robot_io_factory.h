// Picks the RobotIo backend named by config ("sim" or "dvrk"), so control code never asks
// which robot it drives.
#pragma once

#include <filesystem>
#include <memory>

#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick {

/// Builds (but does not configure or activate) the backend of `cfg`; `config_dir`, the shipped
/// configuration, holds the files the sim backend's own configuration leaves out. Throws
/// ConfigError when the backend's own configuration (e.g. the firmware_sim file) is invalid.
std::unique_ptr<RobotIo> make_robot_io(const RobotIoConfig& cfg,
                                       const std::filesystem::path& config_dir);

}  // namespace needlepick
