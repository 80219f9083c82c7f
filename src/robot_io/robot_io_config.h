// Which RobotIo backend to use and its settings: the "robot_io" section of config/system.*.json.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>

#include "core/config.h"
#include "core/time.h"

namespace needlepick {

/// Settings of the `dvrk` backend (a sawSocketStreamer client over UDP).
struct DvrkRobotIoConfig {
  /// The streamer's address. Defaults 127.0.0.1 and 48051 (dVRK's PSM1 example).
  std::string host = "127.0.0.1";
  int port = 48051;
  /// Local UDP port to bind; 0 picks any free port. Default 0.
  int local_port = 0;
  /// The robot counts as silent/stale when no state datagram arrived for this long.
  /// Default 50 ms.
  Duration stale_after = std::chrono::milliseconds(50);
};

/// Settings of the `sim` backend (firmware_sim linked in process).
struct SimRobotIoConfig {
  /// firmware_sim configuration file (arm dynamics, noise, kinematic error).
  /// Default: config/firmware_sim.json.
  std::filesystem::path config_file;
  /// Seed of every random process in the simulation. Default 1.
  std::uint64_t seed = 1;
};

struct RobotIoConfig {
  /// "sim" (default) or "dvrk".
  std::string backend = "sim";
  /// How long start-up waits for the arm to be enabled and homed. Default 10 s.
  Duration bringup_timeout = std::chrono::seconds(10);
  SimRobotIoConfig sim;
  DvrkRobotIoConfig dvrk;
};

/// Reads the "robot_io" object; relative paths are resolved against `base_dir`.
RobotIoConfig parse_robot_io_config(ConfigReader& section, const std::filesystem::path& base_dir);

/// config/firmware_sim.json of this source tree.
std::filesystem::path default_firmware_sim_config_path();

}  // namespace needlepick
