// The top-level system configuration (config/system.*.json): which robot model, backends and
// calibration files one `needlepick run` uses. Relative paths are relative to the file itself.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "core/config.h"
#include "robot_io/robot_io_config.h"

namespace needlepick::app {

/// Where the stereo images come from ("camera"). Every real source stamps pairs on arrival,
/// and the frame check and the stereo re-pairing run on it as on the simulated one.
struct CameraConfig {
  /// "sim" (the simulated endoscope films the simulated scene), "video" (two files, or one
  /// side-by-side file), "images" (two globs, each eye's files sorted by name and paired by
  /// position), "device" (two V4L2 devices, or one side-by-side), "gstreamer" (one pipeline per
  /// eye ending in appsink), "mcap" (the images of a recording, `file`). Default "sim".
  std::string source = "sim";
  /// mcap: the recording (e.g. of `needlepick run --record`; relative paths resolve against the
  /// system file), whose /camera/left/image and /camera/right/image are played back.
  std::filesystem::path file;
  /// mcap: "recorded" (at the recording's frame spacing) or "full" (as fast as perception
  /// takes the pairs). Default "recorded".
  std::string speed = "recorded";
  /// Per eye: files (video; relative paths resolve against the system file), globs (images),
  /// device paths such as /dev/video0 (device) or pipelines (gstreamer). With
  /// layout "side_by_side" only `left`, which holds both eyes.
  std::string left;
  std::string right;
  /// "two_streams" or "side_by_side" (video, device). Default "two_streams".
  std::string layout = "two_streams";
  /// images: the rate the files are delivered at and their stamps; device: the rate requested
  /// and checked; video: overrides the file's own rate when > 0. Unit: Hz. Default 0 (images:
  /// 25; device: the driver's).
  double frame_rate_hz = 0.0;
  /// Largest difference between the eyes' stamps paired together (source and re-pairing).
  /// Unit: s. Default 0.02 (half a frame at 25 fps).
  double max_skew_s = 0.02;
  /// A real camera with the `sim` robot is a dry run: start_grasp is refused for safety unless
  /// this says the combination is intended. Default false.
  bool with_sim_robot = false;
  /// sim: the renderer (the simulated endoscope) and the scene files; empty: the shipped ones.
  std::filesystem::path sim_renderer;
  std::filesystem::path sim_scene;
};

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
  /// The stereo endoscope ("camera"). Default: the simulated one.
  CameraConfig camera;
  /// Address the API serves on. Default 127.0.0.1:8080.
  std::string listen = "127.0.0.1:8080";
  /// Browser origins allowed besides the server's own ("server/allowed_origins"), exactly as a
  /// browser sends them (e.g. "https://app.foxglove.dev"). Default: none.
  std::vector<std::string> allowed_origins;
  /// Real-time settings of the 1 kHz control thread ("pipeline"): SCHED_FIFO priority (0 keeps
  /// the default scheduler; default 80), CPU to pin it to (-1: none), mlockall. Refused settings
  /// fall back with a warning (unprivileged users, containers).
  int control_fifo_priority = 80;
  int control_cpu = -1;
  bool lock_memory = false;
};

SystemConfig load_system_config(const std::filesystem::path& path);
/// The "camera" section; relative files resolve against `dir`. Throws ConfigError naming the
/// field.
CameraConfig parse_camera_config(ConfigReader& section, const std::filesystem::path& dir);
/// What is wrong with `origin` as an entry of `server.allowed_origins` ("" when nothing is).
std::string origin_problem(const std::string& origin);
/// Same, from the parsed document of the file at `path` (relative paths resolve against its
/// directory, and the files named must exist). Throws ConfigError.
SystemConfig parse_system_config(const nlohmann::json& doc, const std::filesystem::path& path);
/// The shipped system (simulated robot and camera): system.sim.json of `config_dir`.
std::filesystem::path default_system_config_path(const std::filesystem::path& config_dir);

}  // namespace needlepick::app
