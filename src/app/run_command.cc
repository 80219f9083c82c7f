#include "app/run_command.h"

#include <cstdlib>
#include <iostream>

#include "app/robot_bringup.h"
#include "app/system_config.h"
#include "calibration/transform_file.h"
#include "kinematics/psm_model.h"
#include "robot_io/robot_io_factory.h"
#include "vision/stereo_rig.h"

namespace needlepick::app {
namespace {

nlohmann::json run(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"config", "listen", "token"});
  const std::filesystem::path config_path =
      args.optional("config").value_or(default_system_config_path().string());
  const SystemConfig cfg = load_system_config(config_path);
  const std::string listen = args.optional("listen").value_or(cfg.listen);
  if (listen.find(':') == std::string::npos) {
    throw usage_error("--listen must be HOST:PORT, got '" + listen + "'");
  }
  const PsmModel model(load_psm_kinematics(cfg.kinematics_file));
  // Calibration is checked before anything moves: a missing, corrupt or mismatched file stops
  // start-up naming the file and field (ConfigError).
  const StereoRig rig =
      StereoRig::load(cfg.stereo_file, cv::Size(cfg.image_width_px, cfg.image_height_px));
  const Pose X_EW = load_transform(cfg.X_EW_file, "X_EW");
  const Pose X_RW = load_transform(cfg.X_RW_file, "X_RW");

  std::cerr << "needlepick: the real-time pipeline and server are not built yet; running the "
               "kinematics demo instead\n";
  // Demo: the dVRK's usual start pose, its FK, and the closed-form IK round trip.
  const JointPositions home{0.0, 0.0, 0.12, 0.0, 0.0, 0.0};
  const Pose X_RK = model.forward(home);
  const Result<IkSolution> ik = model.inverse(X_RK, JointPositions{0.1, -0.1, 0.1, 0.2, 0.1, -0.1});
  nlohmann::json demo = {{"joints", home.to_array()},
                         {"measured_cp", to_row_major(X_RK)},
                         {"tool_tip", to_row_major(model.forward_tool_tip(home))}};
  if (ik) {
    demo["ik"] = {{"joints", ik->joints.to_array()},
                  {"position_error_m", ik->position_error_m},
                  {"rotation_error_rad", ik->rotation_error_rad},
                  {"method", ik_method_name(ik->method)}};
  } else {
    demo["ik"] = {{"error", ik.status().message()}};
  }
  // Bring the configured robot up (sim or dvrk backend, chosen by config only).
  std::unique_ptr<RobotIo> robot = make_robot_io(cfg.robot_io);
  std::cerr << "needlepick: bringing up the " << robot->backend() << " robot\n";
  const BringupReport bringup = bring_up(
      *robot, std::chrono::duration_cast<std::chrono::milliseconds>(cfg.robot_io.bringup_timeout));
  if (!bringup.status) {
    throw CliError(std::string(status_slug(bringup.status.code())),
                   "robot bring-up failed: " + bringup.status.message(), 1);
  }
  return {{"mode", "kinematics_demo"},
          {"calibration",
           {{"stereo", cfg.stereo_file.string()},
            {"baseline_m", rig.baseline_m()},
            {"X_EW", to_row_major(X_EW)},
            {"X_RW", to_row_major(X_RW)}}},
          {"robot_io",
           {{"backend", robot->backend()},
            {"enabled_after_s", bringup.enabled_after_s},
            {"homed_after_s", bringup.homed_after_s},
            {"state", bringup.state}}},
          {"config", config_path.string()},
          {"robot", model.config().name},
          {"listen", listen},
          {"message",
           "the real-time pipeline and the HTTP/WebSocket server arrive with the pipeline issue; "
           "this build validates the configuration, brings the robot up (enable, home) and "
           "shows the kinematics"},
          {"demo", demo}};
}

}  // namespace

std::vector<Subcommand> run_commands() {
  return {{"run", "needlepick run [--config FILE] [--listen HOST:PORT] [--token TOKEN]",
           "Start the controller (simulated robot by default).", run}};
}

}  // namespace needlepick::app
