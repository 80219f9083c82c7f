#include "app/system_config.h"

#include <system_error>

#ifndef NEEDLEPICK_CONFIG_DIR
#error "NEEDLEPICK_CONFIG_DIR must be defined by the build"
#endif

namespace needlepick::app {

std::filesystem::path default_system_config_path() {
  return std::filesystem::path(NEEDLEPICK_CONFIG_DIR) / "system.sim.json";
}

SystemConfig load_system_config(const std::filesystem::path& path) {
  return parse_system_config(load_json_file(path), path);
}

SystemConfig parse_system_config(const nlohmann::json& doc, const std::filesystem::path& path) {
  ConfigReader root(doc, path.string());
  root.check_header("system.schema.json", 1);
  SystemConfig cfg;
  cfg.source = path;
  const std::filesystem::path dir = path.parent_path();
  ConfigReader robot = root.object("robot");
  cfg.kinematics_file = dir / robot.string("kinematics", "robot/psm_lnd400006.json");
  // The error_code overloads: a name the file system refuses (too long, no permission) is a
  // missing file here, where exists(path) would throw filesystem_error.
  std::error_code ec;
  if (!std::filesystem::exists(cfg.kinematics_file, ec)) {
    robot.fail("kinematics", "file " + cfg.kinematics_file.string() + " does not exist");
  }
  robot.finish();
  ConfigReader robot_io = root.optional_object("robot_io");
  cfg.robot_io = parse_robot_io_config(robot_io, dir);
  robot_io.finish();
  ConfigReader calibration = root.object("calibration");
  auto calibration_file = [&](const char* key) {
    const std::filesystem::path file = dir / calibration.string(key);
    if (!std::filesystem::exists(file, ec)) {
      calibration.fail(key, "file " + file.string() + " does not exist");
    }
    return file;
  };
  cfg.stereo_file = calibration_file("stereo");
  cfg.X_EW_file = calibration_file("X_EW");
  cfg.X_RW_file = calibration_file("X_RW");
  const std::vector<double> size = calibration.numbers("image_size_px", 2);
  if (size[0] < 16 || size[1] < 16 || size[0] > 8192 || size[1] > 8192 ||
      size[0] != static_cast<int>(size[0]) || size[1] != static_cast<int>(size[1])) {
    calibration.fail("image_size_px", "must be two whole pixel counts in [16, 8192]");
  }
  cfg.image_width_px = static_cast<int>(size[0]);
  cfg.image_height_px = static_cast<int>(size[1]);
  calibration.finish();
  ConfigReader server = root.optional_object("server");
  cfg.listen = server.string("listen", "127.0.0.1:8080");
  server.finish();
  ConfigReader pipeline = root.optional_object("pipeline");
  cfg.control_fifo_priority =
      pipeline.integer("control_fifo_priority", cfg.control_fifo_priority, 0, 99);
  cfg.control_cpu = pipeline.integer("control_cpu", cfg.control_cpu, -1, 1023);
  cfg.lock_memory = pipeline.boolean("lock_memory", cfg.lock_memory);
  pipeline.finish();
  root.finish();
  return cfg;
}

}  // namespace needlepick::app
