#include "app/system_config.h"

#ifndef NEEDLEPICK_CONFIG_DIR
#error "NEEDLEPICK_CONFIG_DIR must be defined by the build"
#endif

namespace needlepick::app {

std::filesystem::path default_system_config_path() {
  return std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "system.sim.json";
}

SystemConfig load_system_config(const std::filesystem::path& path) {
  const nlohmann::json doc = load_json_file(path);
  ConfigReader root(doc, path.string());
  root.check_header("system.schema.json", 1);
  SystemConfig cfg;
  cfg.source = path;
  const std::filesystem::path dir = path.parent_path();
  ConfigReader robot = root.object("robot");
  cfg.kinematics_file = dir / robot.string("kinematics", "robot/psm_lnd400006.json");
  if (!std::filesystem::exists(cfg.kinematics_file)) {
    robot.fail("kinematics", "file " + cfg.kinematics_file.string() + " does not exist");
  }
  robot.finish();
  ConfigReader robot_io = root.optional_object("robot_io");
  cfg.robot_io = parse_robot_io_config(robot_io, dir);
  robot_io.finish();
  ConfigReader server = root.optional_object("server");
  cfg.listen = server.string("listen", "127.0.0.1:8080");
  server.finish();
  root.finish();
  return cfg;
}

}  // namespace needlepick::app
