#include "robot_io/robot_io_config.h"

#include <system_error>

#ifndef NEEDLEPICK_CONFIG_DIR
#error "NEEDLEPICK_CONFIG_DIR must be defined by the build"
#endif

namespace needlepick {

std::filesystem::path default_firmware_sim_config_path() {
  return std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "firmware_sim.json";
}

RobotIoConfig parse_robot_io_config(ConfigReader& section, const std::filesystem::path& base_dir) {
  RobotIoConfig cfg;
  cfg.backend = section.choice("backend", {"sim", "dvrk"}, std::string("sim"));
  cfg.bringup_timeout = from_seconds(section.number("bringup_timeout_s", 10.0, 0.05, 600.0));

  ConfigReader sim = section.optional_object("sim");
  const std::string file = sim.string("config", "firmware_sim.json");
  cfg.sim.config_file = base_dir / file;
  cfg.sim.seed = static_cast<std::uint64_t>(sim.integer("seed", 1, 0, 2147483647));
  sim.finish();

  ConfigReader dvrk = section.optional_object("dvrk");
  cfg.dvrk.host = dvrk.string("host", "127.0.0.1");
  cfg.dvrk.port = dvrk.integer("port", 48051, 1, 65535);
  cfg.dvrk.local_port = dvrk.integer("local_port", 0, 0, 65535);
  cfg.dvrk.stale_after = from_seconds(dvrk.number("stale_after_s", 0.05, 0.001, 10.0));
  dvrk.finish();

  std::error_code ec;  // a name the file system refuses counts as missing, never throws
  if (cfg.backend == "sim" && !std::filesystem::exists(cfg.sim.config_file, ec)) {
    section.fail("sim", "firmware_sim config " + cfg.sim.config_file.string() + " does not exist");
  }
  return cfg;
}

}  // namespace needlepick
