// Which RobotIo backend to use and its settings: the "robot_io" section of config/system.*.json.
#pragma once

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>

#include "core/config.h"
#include "core/time.h"

namespace needlepick {

/// Settings of the `dvrk` backend: a client of the dVRK's sawSocketStreamer components over UDP
/// (docs/dvrk.md). A streamer's "ip"/"port" is its *destination*: it sends every state datagram
/// there from an ephemeral port and takes commands on that same socket, so this client binds the
/// addresses below and answers to the source of the latest valid state datagram.
struct DvrkRobotIoConfig {
  /// Where the arm's streamer sends (its "ip"/"port"), bound by this client.
  /// Default 127.0.0.1:48051 (upstream's PSM1 example).
  std::string arm_listen = "127.0.0.1:48051";
  /// The host the streamers run on: datagrams from any other host are counted and dropped.
  /// Default 127.0.0.1.
  std::string streamer_host = "127.0.0.1";
  /// Where the system streamer (the dVRK system's `Main` interface: power_on, home, power_off)
  /// sends, bound by this client; empty when there is none (the operator powers and homes the
  /// arm in the dVRK console). Default empty.
  std::string system_listen;
  /// The robot counts as silent/stale when no state datagram arrived for this long.
  /// Default 50 ms (five periods of the streamer's default 10 ms).
  Duration stale_after = std::chrono::milliseconds(50);
  /// Rate at which servo_jp / jaw/servo_jp go out. The streamer executes every command that
  /// arrived once per period, in order, so faster than 1/period only the last of each burst
  /// counts — but then a lost datagram costs nothing, while at 1/period it doubles the arm's
  /// next setpoint step (docs/dvrk.md, "Rate"). Default 1000 Hz (every control tick).
  double servo_rate_hz = 1000.0;
  /// After the first state datagram, how long to wait for every item needlepick needs before
  /// reporting the missing ones. Default 1 s (a hundred periods).
  Duration items_grace = std::chrono::seconds(1);
};

/// "HOST:PORT" (HOST an IPv4/IPv6 literal, "[::1]" allowed, or a name; PORT 0..65535) split in
/// two; throws std::invalid_argument naming `what` when malformed.
struct HostPort {
  std::string host;
  int port = 0;
};
HostPort parse_host_port(const std::string& text, const std::string& what);

/// Settings of the `sim` backend (firmware_sim linked in process).
struct SimRobotIoConfig {
  /// firmware_sim configuration file (arm dynamics, noise, kinematic error). Empty (the
  /// default): firmware_sim.json of the configuration directory sim_backend::make_sim_robot_io is
  /// given.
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

/// The shipped simulated dVRK: firmware_sim.json of the configuration directory `config_dir`.
std::filesystem::path default_firmware_sim_config_path(const std::filesystem::path& config_dir);

}  // namespace needlepick
