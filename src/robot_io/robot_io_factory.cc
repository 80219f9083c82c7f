#include "robot_io/robot_io_factory.h"

#include <algorithm>
#include <map>

#include "core/config.h"
#include "robot_io/dvrk_robot_io.h"

namespace needlepick {
namespace {

std::map<std::string, RobotIoMaker, std::less<>>& registered_backends() {
  static std::map<std::string, RobotIoMaker, std::less<>> backends;
  return backends;
}

}  // namespace

void register_robot_io_backend(const std::string& name, RobotIoMaker maker) {
  registered_backends()[name] = std::move(maker);
}

std::vector<std::string> robot_io_backends() {
  std::map<std::string, RobotIoMaker, std::less<>>& backends = registered_backends();
  std::vector<std::string> names;
  if (backends.find("dvrk") == backends.end()) names.push_back("dvrk");
  for (const auto& [name, maker] : backends) names.push_back(name);
  std::sort(names.begin(), names.end());
  return names;
}

std::unique_ptr<RobotIo> make_robot_io(const RobotIoConfig& cfg,
                                       const std::filesystem::path& config_dir) {
  const std::map<std::string, RobotIoMaker, std::less<>>& backends = registered_backends();
  if (const auto it = backends.find(cfg.backend); it != backends.end()) {
    return it->second(cfg, config_dir);
  }
  if (cfg.backend == "dvrk") return make_dvrk_robot_io(cfg.dvrk);
  std::string known;
  for (const std::string& name : robot_io_backends()) known += (known.empty() ? "" : ", ") + name;
  throw ConfigError("robot_io", "/robot_io/backend",
                    "unknown backend '" + cfg.backend + "' (known in this program: " + known + ")");
}

}  // namespace needlepick
