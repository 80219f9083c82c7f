// The top-level system configuration (config/system.*.json): which robot model, backends and
// calibration files one `needlepick run` uses. Relative paths are relative to the file itself.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "core/config.h"
#include "robot_io/robot_io_config.h"

namespace needlepick::app {

struct SystemConfig {
  std::filesystem::path source;  // the file this was read from
  /// PSM kinematics file. Default: robot/psm_lnd400006.json beside the system file.
  std::filesystem::path kinematics_file;
  /// Which robot backend and its settings ("robot_io"). Default: the simulated arm.
  RobotIoConfig robot_io;
  /// Calibration files ("calibration"): the stereo rig (OpenCV YAML), X_EW (workspace in the
  /// left camera) and X_RW (workspace in the robot base). Required: never a silent default.
  std::filesystem::path stereo_file;
  std::filesystem::path X_EW_file;
  std::filesystem::path X_RW_file;
  /// Image size the cameras deliver ("calibration/image_size_px"); the stereo file must match.
  /// Default 640x480.
  int image_width_px = 640;
  int image_height_px = 480;
  /// Address the API serves on. Default 127.0.0.1:8080.
  std::string listen = "127.0.0.1:8080";
  /// Real-time settings of the 1 kHz control thread ("pipeline"): SCHED_FIFO priority (0 keeps
  /// the default scheduler; default 80), CPU to pin it to (-1: none), mlockall. Refused settings
  /// fall back with a warning (unprivileged users, containers).
  int control_fifo_priority = 80;
  int control_cpu = -1;
  bool lock_memory = false;
};

SystemConfig load_system_config(const std::filesystem::path& path);
/// Same, from the parsed document of the file at `path` (relative paths resolve against its
/// directory, and the files named must exist). Throws ConfigError.
SystemConfig parse_system_config(const nlohmann::json& doc, const std::filesystem::path& path);
std::filesystem::path default_system_config_path();

}  // namespace needlepick::app
