#include "robot_io/robot_io_factory.h"

#include "core/config.h"
#include "robot_io/dvrk_robot_io.h"
#include "robot_io/sim_robot_io.h"

namespace needlepick {

std::unique_ptr<RobotIo> make_robot_io(const RobotIoConfig& cfg,
                                       const std::filesystem::path& config_dir) {
  if (cfg.backend == "sim") return make_sim_robot_io(cfg.sim, config_dir);
  if (cfg.backend == "dvrk") return make_dvrk_robot_io(cfg.dvrk);
  throw ConfigError("robot_io", "/robot_io/backend", "unknown backend '" + cfg.backend + "'");
}

}  // namespace needlepick
