#include "app/system_config.h"

#include <system_error>

namespace needlepick::app {

std::filesystem::path default_system_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "system.sim.json";
}

CameraConfig parse_camera_config(ConfigReader& section, const std::filesystem::path& dir) {
  CameraConfig c;
  c.source =
      section.choice("source", {"sim", "video", "images", "device", "gstreamer", "mcap"}, "sim");
  const bool real = c.source != "sim";
  const bool recording = c.source == "mcap";
  if (recording) {
    for (const char* key : {"left", "right"}) {
      if (section.has(key)) section.fail(key, "the mcap source reads both eyes from \"file\"");
    }
    if (section.has("frame_rate_hz")) {
      section.fail("frame_rate_hz",
                   "the mcap source plays at the recording's own spacing or at full speed "
                   "(\"speed\")");
    }
    c.file = section.string("file");
    if (c.file.empty()) section.fail("file", "must not be empty");
    if (c.file.is_relative()) c.file = dir / c.file;
    std::error_code ec;
    if (!std::filesystem::is_regular_file(c.file, ec)) {
      section.fail("file", "file " + c.file.string() + " does not exist");
    }
    c.speed = section.choice("speed", {"recorded", "full"}, c.speed);
  } else {
    for (const char* key : {"file", "speed"}) {
      if (section.has(key)) section.fail(key, "is for source \"mcap\" only");
    }
  }
  c.layout = section.choice("layout", {"two_streams", "side_by_side"}, c.layout);
  if (c.layout == "side_by_side" && c.source != "video" && c.source != "device") {
    section.fail("layout", "side_by_side is for the video and device sources only");
  }
  const bool one_stream = c.layout == "side_by_side";
  for (const char* key : {"left", "right"}) {
    const bool needed = real && !recording && !(one_stream && std::string_view(key) == "right");
    if (!needed) {
      if (section.has(key) && !recording) {
        section.fail(key, c.source == "sim" ? "the sim camera takes no files"
                                            : "a side_by_side stream has no separate right eye");
      }
      continue;
    }
    std::string value = section.string(key);
    if (value.empty()) section.fail(key, "must not be empty");
    // Files and globs relative to the system file; devices and pipelines as written.
    if ((c.source == "video" || c.source == "images") &&
        std::filesystem::path(value).is_relative()) {
      value = (dir / value).string();
    }
    (std::string_view(key) == "left" ? c.left : c.right) = value;
  }
  c.frame_rate_hz = section.number("frame_rate_hz", 0.0, 0.0, 1000.0);
  if (c.source == "images" && c.frame_rate_hz == 0.0) c.frame_rate_hz = 25.0;
  c.max_skew_s = section.number("max_skew_s", c.max_skew_s, 0.0, 1.0);
  c.with_sim_robot = section.boolean("with_sim_robot", false);
  if (!real && section.has("with_sim_robot")) {
    section.fail("with_sim_robot",
                 "is for a real camera (source video, images, device, gstreamer or "
                 "mcap) in front of the sim robot");
  }
  ConfigReader sim = section.optional_object("sim");
  if (real && section.has("sim")) section.fail("sim", "is for source \"sim\" only");
  if (sim.has("renderer")) c.sim_renderer = dir / sim.string("renderer");
  if (sim.has("scene")) c.sim_scene = dir / sim.string("scene");
  std::error_code ec;
  for (const auto& [key, file] :
       {std::pair{"renderer", c.sim_renderer}, std::pair{"scene", c.sim_scene}}) {
    if (!file.empty() && !std::filesystem::exists(file, ec)) {
      sim.fail(key, "file " + file.string() + " does not exist");
    }
  }
  sim.finish();
  return c;
}

std::string origin_problem(const std::string& origin) {
  // A serialised origin (RFC 6454 §6.2), as a browser sends it in `Origin`: the server compares
  // exactly, so anything else would never match (or would match more than meant).
  const std::size_t sep = origin.find("://");
  if (sep == std::string::npos) return "is not an origin: expected scheme://host[:port]";
  const std::string scheme = origin.substr(0, sep);
  if (scheme != "http" && scheme != "https") return "must start with http:// or https://";
  const std::string rest = origin.substr(sep + 3);
  if (rest.empty()) return "has no host";
  if (rest.find('/') != std::string::npos) {
    return "must not have a path or a trailing '/' (browsers send none)";
  }
  if (rest.find('*') != std::string::npos) return "must be exact: no wildcards";
  for (const char c : rest) {
    const bool ok = (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '-' ||
                    c == ':' || c == '[' || c == ']';
    if (!ok) {
      return (c >= 'A' && c <= 'Z') ? "must be in lower case (browsers send it so)"
                                    : std::string("has a character no origin has: '") + c + "'";
    }
  }
  const std::size_t colon = rest.rfind(':');
  const std::size_t bracket = rest.rfind(']');
  if (colon != std::string::npos && (bracket == std::string::npos || colon > bracket)) {
    const std::string port = rest.substr(colon + 1);
    if (colon == 0) return "has no host";
    if (port.empty() || port.size() > 5 ||
        port.find_first_not_of("0123456789") != std::string::npos || std::stoi(port) < 1 ||
        std::stoi(port) > 65535) {
      return "has a port that is not 1..65535";
    }
  }
  return "";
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
  ConfigReader camera = root.optional_object("camera");
  cfg.camera = parse_camera_config(camera, dir);
  camera.finish();
  ConfigReader server = root.optional_object("server");
  cfg.listen = server.string("listen", "127.0.0.1:8080");
  cfg.allowed_origins = server.strings("allowed_origins", {});
  for (std::size_t i = 0; i < cfg.allowed_origins.size(); ++i) {
    if (const std::string problem = origin_problem(cfg.allowed_origins[i]); !problem.empty()) {
      throw ConfigError(server.file(),
                        server.pointer_of("allowed_origins") + "/" + std::to_string(i),
                        "'" + cfg.allowed_origins[i] + "' " + problem);
    }
  }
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
