#include "robot_io/robot_io_config.h"

#include <stdexcept>
#include <system_error>

namespace needlepick {

HostPort parse_host_port(const std::string& text, const std::string& what) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string::npos || colon == 0 || colon + 1 == text.size()) {
    throw std::invalid_argument(what + " must be HOST:PORT, got '" + text + "'");
  }
  HostPort out;
  out.host = text.substr(0, colon);
  if (out.host.size() >= 2 && out.host.front() == '[' && out.host.back() == ']') {
    out.host = out.host.substr(1, out.host.size() - 2);  // [::1]:48051
  }
  const std::string port = text.substr(colon + 1);
  if (port.size() > 5 || port.find_first_not_of("0123456789") != std::string::npos) {
    throw std::invalid_argument(what + " port must be a number 0..65535, got '" + port + "'");
  }
  out.port = std::stoi(port);
  if (out.port > 65535) {
    throw std::invalid_argument(what + " port must be within 0..65535, got " + port);
  }
  return out;
}

std::filesystem::path default_firmware_sim_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "firmware_sim.json";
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
  const auto host_port = [&dvrk](const char* key, const std::string& fallback) {
    const std::string text = dvrk.string(key, fallback);
    if (text.empty()) return text;
    try {
      const HostPort hp = parse_host_port(text, key);
      if (hp.port == 0) dvrk.fail(key, "must name a port (1..65535), not 0");
    } catch (const std::invalid_argument& e) {
      dvrk.fail(key, e.what());
    }
    return text;
  };
  cfg.dvrk.arm_listen = host_port("arm_listen", "127.0.0.1:48051");
  cfg.dvrk.streamer_host = dvrk.string("streamer_host", "127.0.0.1");
  if (cfg.dvrk.streamer_host.empty()) dvrk.fail("streamer_host", "must not be empty");
  cfg.dvrk.system_listen = host_port("system_listen", "");
  if (!cfg.dvrk.system_listen.empty() && cfg.dvrk.system_listen == cfg.dvrk.arm_listen) {
    dvrk.fail("system_listen", "must differ from arm_listen (each streamer needs its own port)");
  }
  cfg.dvrk.stale_after = from_seconds(dvrk.number("stale_after_s", 0.05, 0.001, 10.0));
  cfg.dvrk.servo_rate_hz = dvrk.number("servo_rate_hz", 1000.0, 1.0, 1000.0);
  cfg.dvrk.items_grace = from_seconds(dvrk.number("items_grace_s", 1.0, 0.05, 60.0));
  dvrk.finish();

  std::error_code ec;  // a name the file system refuses counts as missing, never throws
  if (cfg.backend == "sim" && !std::filesystem::exists(cfg.sim.config_file, ec)) {
    section.fail("sim", "firmware_sim config " + cfg.sim.config_file.string() + " does not exist");
  }
  return cfg;
}

}  // namespace needlepick
