// Picks the RobotIo backend named by config ("dvrk", or one registered by another module such
// as the simulation's "sim"), so control code never asks which robot it drives.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "robot_io/robot_io.h"
#include "robot_io/robot_io_config.h"

namespace needlepick {

/// Builds (but does not configure or activate) one backend from the "robot_io" section;
/// `config_dir` is the shipped configuration.
using RobotIoMaker = std::function<std::unique_ptr<RobotIo>(
    const RobotIoConfig& cfg, const std::filesystem::path& config_dir)>;

/// Adds the backend `name` to make_robot_io, replacing one of that name ("dvrk" is built in).
/// The simulated dVRK registers "sim" this way, so that robot_io never depends on the simulator.
/// Call it at start-up, before any thread calls make_robot_io.
void register_robot_io_backend(const std::string& name, RobotIoMaker maker);

/// The backends make_robot_io knows, sorted ("dvrk" and those registered).
std::vector<std::string> robot_io_backends();

/// Builds (but does not configure or activate) the backend of `cfg`; `config_dir`, the shipped
/// configuration, holds the files the backend's own configuration leaves out. Throws
/// ConfigError for a backend neither built in nor registered, and when the backend's own
/// configuration (e.g. the firmware_sim file) is invalid.
std::unique_ptr<RobotIo> make_robot_io(const RobotIoConfig& cfg,
                                       const std::filesystem::path& config_dir);

}  // namespace needlepick
