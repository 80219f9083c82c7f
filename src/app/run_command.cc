#include "app/run_command.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <iostream>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>

#include "app/data_paths.h"
#include "app/system_config.h"
#include "calibration/transform_file.h"
#include "control/task_config.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/sim_camera.h"
#include "kinematics/psm_model.h"
#include "pipeline/realtime_runner.h"
#include "robot_io/robot_io_factory.h"
#include "server/foxglove_channels.h"
#include "server/server.h"

#include <boost/asio.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include "vision/stereo_rig.h"
#include "vision/vision_config.h"

namespace needlepick::app {
namespace {

std::string random_token() {
  std::random_device rd;
  std::ostringstream s;
  for (int i = 0; i < 4; ++i) {
    s << std::hex;
    s.width(8);
    s.fill('0');
    s << rd();
  }
  return s.str();
}

/// Writes the token to a file only the user can read; returns its path.
std::filesystem::path write_token_file(const std::string& token, std::uint16_t port) {
  const char* runtime = std::getenv("XDG_RUNTIME_DIR");
  const std::filesystem::path dir = runtime != nullptr && *runtime != '\0'
                                        ? std::filesystem::path(runtime)
                                        : std::filesystem::temp_directory_path();
  const std::filesystem::path path =
      dir / ("needlepick-token-" + std::to_string(getuid()) + "-" + std::to_string(port));
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (fd < 0) throw CliError("io", "cannot write the token file " + path.string(), 1);
  (void)::fchmod(fd, 0600);
  const std::string line = token + "\n";
  const ssize_t n = ::write(fd, line.data(), line.size());
  ::close(fd);
  if (n != static_cast<ssize_t>(line.size())) {
    throw CliError("io", "cannot write the token file " + path.string(), 1);
  }
  return path;
}

}  // namespace

std::unique_ptr<pipeline::RealtimeRunner> make_pipeline(const SystemConfig& cfg,
                                                        const RunFiles& files,
                                                        pipeline::PipelineConfig pc,
                                                        std::unique_ptr<StereoSource> given_camera,
                                                        const RobotIoWrapper& wrap_robot) {
  PsmModel model(load_psm_kinematics(cfg.kinematics_file));
  // Calibration is checked before anything moves: a missing, corrupt or mismatched file stops
  // start-up naming the file and field (ConfigError).
  StereoRig rig =
      StereoRig::load(cfg.stereo_file, cv::Size(cfg.image_width_px, cfg.image_height_px));
  const Pose X_EW = load_transform(cfg.X_EW_file, "X_EW");
  const Pose X_RW = load_transform(cfg.X_RW_file, "X_RW");
  const Pose X_RE = X_RW * X_EW.inverse();
  if (files.config_dir.empty()) {
    throw std::invalid_argument("make_pipeline: RunFiles::config_dir is empty");
  }
  VisionConfig vision = load_vision_config(
      files.vision.empty() ? default_vision_config_path(files.config_dir) : files.vision);
  control::TaskConfig task = control::load_task_config(
      files.task.empty() ? control::default_task_config_path(files.config_dir) : files.task);

  // The simulated arm and camera are backends like the real ones, chosen by config.
  sim_backend::register_sim_robot_io();
  sim_world::register_sim_camera();
  std::unique_ptr<RobotIo> robot = make_robot_io(cfg.robot_io, files.config_dir);
  const cv::Size image_size(cfg.image_width_px, cfg.image_height_px);
  std::unique_ptr<StereoSource> source = std::move(given_camera);
  const CameraConfig& cam = cfg.camera;
  // The simulated camera films the sim robot's world; any other camera films the real one.
  bool films_the_sim_world = false;
  std::string camera_label = "camera.source \"" + cam.source + "\"";
  if (source) {
    camera_label = "a camera given by the caller";  // tests, embedding: a real camera
  } else if (cam.source == "sim") {
    films_the_sim_world = true;
    // The simulated endoscope films the simulated scene. With the sim backend the instrument in
    // view follows the arm's true joints; with a real arm the measured ones (hardware in the
    // loop with a simulated camera).
    const std::filesystem::path camera_file =
        !files.camera.empty()       ? files.camera
        : !cam.sim_renderer.empty() ? cam.sim_renderer
                                    : sim_world::default_renderer_config_path(files.config_dir);
    const std::filesystem::path scene_file =
        !files.scene.empty()     ? files.scene
        : !cam.sim_scene.empty() ? cam.sim_scene
                                 : sim_world::default_scene_config_path(files.config_dir);
    StereoSourceConfig sc;
    sc.kind = "sim";
    sc.sim.renderer_file = camera_file;
    sc.sim.scene_file = scene_file;
    sc.sim.config_dir = files.config_dir;
    sc.sim.seed = cfg.robot_io.sim.seed;
    // The endoscope delivers the calibrated image size (calibration/image_size_px).
    sc.sim.width_px = cfg.image_width_px;
    sc.sim.height_px = cfg.image_height_px;
    sc.sim.size_origin = cfg.source.string() + ": field '/calibration/image_size_px'";
    std::unique_ptr<StereoSource> sim_camera = make_stereo_source(sc);
    auto* world = dynamic_cast<sim_world::SimCamera*>(sim_camera.get());
    if (world == nullptr)
      throw std::logic_error("make_pipeline: the \"sim\" camera is no SimCamera");
    pc.planes_R = world->planes_R();
    if (auto* sim = dynamic_cast<sim_backend::SimRobotIo*>(robot.get())) {
      const sim_arm::SimulatedPsm* arm = &sim->arm();
      pc.on_robot_state = [world, arm](const RobotState&) {
        world->feed_instrument(
            sim_world::instrument_state(arm->model(), arm->true_joints(), arm->true_jaw_rad()));
      };
    } else {
      pc.on_robot_state = [world, nominal = model](const RobotState& state) {
        if (!state.measured_js.valid || !state.measured_js.position.all_finite()) return;
        world->feed_instrument(sim_world::instrument_state(nominal, state.measured_js.position,
                                                           state.jaw_measured_js.position_rad));
      };
    }
    pc.on_task_reset = [world] { world->request_reset(); };
    source = std::move(sim_camera);
  } else {
    source = open_camera(cam, image_size);
  }
  if (!films_the_sim_world && cfg.robot_io.backend == "sim" && !cam.with_sim_robot) {
    pc.start_grasp_refusal =
        "camera and robot are not the same world: a real camera (" + camera_label +
        ") with the sim robot; set camera.with_sim_robot to true for a dry run";
  }
  pc.resync.tolerance_s = cam.max_skew_s;
  pc.auto_enable = true;
  if (wrap_robot) robot = wrap_robot(std::move(robot));
  return std::make_unique<pipeline::RealtimeRunner>(pc, std::move(robot), std::move(model),
                                                    std::move(rig), std::move(vision),
                                                    std::move(task), X_RE, X_RW, std::move(source));
}

std::unique_ptr<StereoSource> open_camera(const CameraConfig& cam, cv::Size image_size) {
  StereoSourceConfig sc;
  if (cam.source == "mcap") {
    sc.kind = "mcap";
    sc.mcap.file = cam.file;
    sc.mcap.speed = cam.speed;
    sc.mcap.max_skew_s = cam.max_skew_s;
    sc.mcap.width_px = image_size.width;
    sc.mcap.height_px = image_size.height;
  } else if (cam.source == "images") {
    sc.kind = "image_sequence";
    sc.image_sequence.left_glob = cam.left;
    sc.image_sequence.right_glob = cam.right;
    sc.image_sequence.frame_rate_hz = cam.frame_rate_hz;
    sc.image_sequence.width_px = image_size.width;
    sc.image_sequence.height_px = image_size.height;
  } else {
    sc.kind = "video";
    VideoSourceOptions& v = sc.video;
    v.layout = cam.layout;
    v.left = cam.left;
    v.right = cam.right;
    v.max_skew_s = cam.max_skew_s;
    v.frame_rate_hz = cam.frame_rate_hz;
    v.width_px = image_size.width;
    v.height_px = image_size.height;
    v.api = cam.source == "device" ? "v4l2" : cam.source == "gstreamer" ? "gstreamer" : "any";
  }
  try {
    return make_stereo_source(sc);
  } catch (const std::exception& e) {
    // Never a black image: a camera that cannot be opened, or whose images are not the
    // calibrated size, stops start-up naming the eye and the reason.
    throw CliError("camera", std::string(e.what()), 1);
  }
}

namespace {
/// $NEEDLEPICK_LISTEN, read by `run` and `health` alike when --listen is not given, so that a
/// container's HEALTHCHECK checks the address its controller was told to listen on.
std::optional<std::string> listen_from_env() {
  const char* env = std::getenv("NEEDLEPICK_LISTEN");
  if (env == nullptr || *env == '\0') return std::nullopt;
  return std::string(env);
}

nlohmann::json run(const std::vector<std::string>& raw) {
  const Arguments args(
      raw, {"config", "listen", "token", "task", "vision", "scene", "camera", "record"}, {"check"});
  const DataPaths& data = data_paths();
  const std::filesystem::path config_path =
      args.optional("config").value_or(default_system_config_path(data.config).string());
  const SystemConfig cfg = load_system_config(config_path);
  // Where the address came from, so that a bad one is named where the user wrote it.
  const std::optional<std::string> listen_arg = args.optional("listen");
  const std::optional<std::string> listen_env = listen_from_env();
  const std::string listen = listen_arg.value_or(listen_env.value_or(cfg.listen));
  const std::string listen_from = listen_arg   ? "--listen"
                                  : listen_env ? "NEEDLEPICK_LISTEN"
                                               : "server.listen of " + config_path.string();
  const std::size_t colon = listen.rfind(':');
  if (colon == std::string::npos || colon == 0) {
    throw usage_error(listen_from + " must be HOST:PORT, got '" + listen + "'");
  }
  server::ServerConfig server_config;
  server_config.host = listen.substr(0, colon);
  server_config.allowed_origins = cfg.allowed_origins;
  try {
    std::size_t used = 0;
    const int port = std::stoi(listen.substr(colon + 1), &used);
    if (used != listen.size() - colon - 1 || port < 0 || port > 65535) throw std::out_of_range("");
    server_config.port = static_cast<std::uint16_t>(port);
  } catch (const std::exception&) {
    throw usage_error(listen_from + " port must be 0..65535, got '" + listen.substr(colon + 1) +
                      "'");
  }

  // The status page is part of the installation: a data directory without it is refused here,
  // not answered with 404s.
  std::error_code page_error;
  if (!std::filesystem::is_regular_file(data.web / "index.html", page_error)) {
    throw CliError("data_dir", "the status page " + (data.web / "index.html").string() +
                                   " is missing (data directory " + data.root.string() + ", from " +
                                   data.found_from + ")");
  }

  RunFiles files;
  files.config_dir = data.config;
  if (auto f = args.optional("task")) files.task = *f;
  if (auto f = args.optional("vision")) files.vision = *f;
  if (auto f = args.optional("scene")) files.scene = *f;
  if (auto f = args.optional("camera")) files.camera = *f;

  if (args.has("check")) {
    // Load every file a run would load, through the same code, and start nothing.
    const std::unique_ptr<pipeline::RealtimeRunner> checked =
        make_pipeline(cfg, files, pipeline::PipelineConfig{});
    const Pose X_EW = load_transform(cfg.X_EW_file, "X_EW");
    return {{"ok", true},
            {"config", config_path.string()},
            {"robot", checked->model().config().name},
            {"backend", cfg.robot_io.backend},
            {"camera", cfg.camera.source},
            {"listen", listen},
            {"calibration",
             {{"stereo", cfg.stereo_file.string()},
              {"baseline_m", checked->rig().baseline_m()},
              {"X_EW", to_row_major(X_EW)},
              {"X_RW", to_row_major(checked->X_RW())}}}};
  }
  pipeline::PipelineConfig pc;
  pc.control_realtime.fifo_priority = cfg.control_fifo_priority;
  pc.control_realtime.cpu = cfg.control_cpu;
  pc.lock_memory = cfg.lock_memory;
  std::unique_ptr<pipeline::RealtimeRunner> runner_owner = make_pipeline(cfg, files, pc);
  pipeline::RealtimeRunner& runner = *runner_owner;
  const std::string backend(runner.backend());

  // Token: --token, $NEEDLEPICK_TOKEN, or a random one.
  std::string token = args.optional("token").value_or("");
  if (token.empty()) {
    const char* env = std::getenv("NEEDLEPICK_TOKEN");
    if (env != nullptr) token = env;
  }
  const bool generated = token.empty();
  if (generated) token = random_token();
  if (token.size() < 8) throw usage_error("--token must have at least 8 characters");
  server_config.token = token;
  server_config.web_root = data.web;
  server_config.camera_source = cfg.camera.source;
  // The recording opens before anything starts: a path that cannot be written ends the run.
  std::unique_ptr<pipeline::McapRecorder> recorder;
  if (const std::optional<std::string> path = args.optional("record")) {
    const std::vector<pipeline::RecordChannel> channels = server::recorded_channels();
    Result<std::unique_ptr<pipeline::McapRecorder>> opened =
        pipeline::McapRecorder::open(*path, channels);
    if (!opened) throw CliError("io", "--record: " + opened.status().message(), 1);
    recorder = std::move(opened).value();
    server_config.recorder = recorder.get();
  }
  server::Server server(server_config, runner);
  if (Status s = server.listen(); !s)
    throw CliError(std::string(status_slug(s.code())), s.message(), 1);

  std::vector<std::string> warnings;
  try {
    warnings = runner.start();
  } catch (const std::runtime_error& e) {
    throw CliError("robot", e.what(), 1);
  }
  // Bring-up: the control thread enables and homes the arm; wait for it before serving. A
  // dVRK without a system streamer is powered and homed by the operator in the dVRK console.
  const auto started = std::chrono::steady_clock::now();
  const auto deadline = started + cfg.robot_io.bringup_timeout;
  const bool operator_brings_up = cfg.robot_io.backend == "dvrk" &&
                                  !runner.robot_io().state_command_supported(StateCommand::kHome);
  if (operator_brings_up) {
    std::cerr << "needlepick: no system streamer (robot_io.dvrk.system_listen): power and home "
                 "the arm in the dVRK console; waiting up to "
              << std::chrono::duration<double>(cfg.robot_io.bringup_timeout).count() << " s\n";
  }
  bool fresh = false;
  auto next_report = started + std::chrono::seconds(5);
  std::string last_problem;
  while (std::chrono::steady_clock::now() < deadline) {
    const pipeline::RobotSnapshot& r = runner.robot();
    fresh = fresh || !r.stale;
    const std::string problem(r.link_problem.data());
    if (problem != last_problem && !problem.empty()) {
      std::cerr << "needlepick: robot link: " << problem << "\n";
    }
    last_problem = problem;
    // A streamer that lacks an item never starts sending it: say what to add, now.
    if (problem.rfind("the arm streamer does not send", 0) == 0) {
      runner.stop();
      throw CliError("robot_link", "robot bring-up failed: " + problem, 1);
    }
    if (!r.stale && problem.empty() && r.state == OperatingState::kEnabled && r.is_homed &&
        !r.is_busy) {
      break;
    }
    if (!r.stale && runner.bringup_found_fault()) break;
    if (std::chrono::steady_clock::now() >= next_report) {
      next_report += std::chrono::seconds(5);
      std::cerr << "needlepick: waiting for the arm: "
                << (r.stale ? std::string("no state") : std::string(operating_state_name(r.state)))
                << (r.is_homed ? ", homed" : ", not homed") << "\n";
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const pipeline::RobotSnapshot& r = runner.robot();
  // The arm was heard but the link is not usable (a tool or state that stayed wrong).
  if (fresh && r.link_problem[0] != '\0' && r.link_problem_is_config) {
    runner.stop();
    throw CliError("robot_link", "robot bring-up failed: " + std::string(r.link_problem.data()), 1);
  }
  // An arm found in FAULT (a tripped watchdog, a tracking error before this start) is reported,
  // not cleared: serve, so that the operator sees it, and let them enable and home it.
  const bool found_fault = !r.stale && runner.bringup_found_fault();
  if (found_fault) {
    warnings.push_back(
        "the " + backend + " arm was found " + std::string(operating_state_name(r.state)) + " (" +
        std::string(r.sub_state.data()) + "): left so; enable and home it to start a grasp");
  }
  if (!found_fault && (r.stale || r.state != OperatingState::kEnabled || !r.is_homed)) {
    runner.stop();
    const double timeout_s = std::chrono::duration<double>(cfg.robot_io.bringup_timeout).count();
    if (!fresh) {
      const std::string hint(r.link_problem.data());
      throw CliError("unavailable",
                     "robot bring-up failed: no state from the " + backend + " robot within " +
                         std::to_string(timeout_s) + " s" +
                         (hint.empty() ? std::string() : " (" + hint + ")"),
                     1);
    }
    throw CliError("unavailable",
                   "robot bring-up failed: the " + backend + " arm is " +
                       std::string(operating_state_name(r.state)) +
                       (r.is_homed ? "" : ", not homed") + " after " + std::to_string(timeout_s) +
                       " s (" + std::string(r.sub_state.data()) + ")" +
                       (operator_brings_up ? "; power and home it in the dVRK console, or "
                                             "configure the system streamer (docs/dvrk.md)"
                                           : ""),
                   1);
  }
  const std::filesystem::path token_file = write_token_file(token, server.port());
  const std::string url_host = server_config.host == "0.0.0.0" ? "127.0.0.1" : server_config.host;
  const std::string base = "http://" + url_host + ":" + std::to_string(server.port());
  nlohmann::json line = {
      {"url", base + "/#token=" + token},
      {"listen", server_config.host + ":" + std::to_string(server.port())},
      {"ws", "ws://" + url_host + ":" + std::to_string(server.port()) + "/ws"},
      {"token_file", token_file.string()},
      {"token_source", generated ? "generated" : "given"},
      {"backend", backend},
      {"camera", cfg.camera.source},
      {"bringup_retries", runner.bringup_retries()},
      {"bringup_s",
       std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count()},
      {"config", config_path.string()},
      {"warnings", warnings}};
  std::cout << line.dump() << std::endl;
  std::cerr << "needlepick: serving " << base << " (" << backend << " robot); Ctrl-C to stop\n";
  server.run(true);
  std::cerr << "needlepick: stopping: holding the robot\n";
  runner.stop();
  std::error_code ec;
  std::filesystem::remove(token_file, ec);
  if (recorder) {
    // Finish the file (summary, index, footer) and say what it holds; a recording that failed
    // on the way says why (the run itself went on).
    const Status closed = recorder->close();
    if (!closed) std::cerr << "needlepick: recording: " << closed.message() << "\n";
    std::cout << nlohmann::json{{"recording", server::recording_json(*recorder)}}.dump()
              << std::endl;
  }
  return nlohmann::json(nlohmann::json::value_t::discarded);
}

/// `needlepick health`: GET /healthz of a running controller (the container's HEALTHCHECK).
nlohmann::json health(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"listen", "timeout"});
  const std::string listen =
      args.optional("listen").value_or(listen_from_env().value_or("127.0.0.1:8080"));
  const std::size_t colon = listen.rfind(':');
  if (colon == std::string::npos) throw usage_error("--listen must be HOST:PORT");
  const long long timeout_ms = args.integer("timeout", 2000, 1, 60000);
  namespace beast = boost::beast;
  namespace http = beast::http;
  namespace net = boost::asio;
  try {
    net::io_context io;
    beast::tcp_stream stream(io);
    stream.expires_after(std::chrono::milliseconds(timeout_ms));
    const std::string host =
        listen.substr(0, colon) == "0.0.0.0" ? "127.0.0.1" : listen.substr(0, colon);
    const auto port = static_cast<unsigned short>(std::stoi(listen.substr(colon + 1)));
    stream.connect(net::ip::tcp::endpoint(net::ip::make_address(host), port));
    http::request<http::empty_body> req{http::verb::get, "/healthz", 11};
    req.set(http::field::host, host + ":" + std::to_string(port));
    http::write(stream, req);
    beast::flat_buffer buffer;
    http::response<http::string_body> res;
    http::read(stream, buffer, res);
    if (res.result() != http::status::ok) {
      throw CliError("unhealthy", "GET /healthz answered " + std::to_string(res.result_int()), 1);
    }
    return {{"ok", true}, {"listen", listen}};
  } catch (const CliError&) {
    throw;
  } catch (const boost::system::system_error& e) {
    throw CliError("unavailable",
                   "no controller answering on " + listen + ": " + e.code().message(), 1);
  } catch (const std::exception& e) {
    throw CliError("unavailable", "no controller answering on " + listen + ": " + e.what(), 1);
  }
}

}  // namespace

std::vector<Subcommand> run_commands() {
  return {{"run",
           "needlepick run [--config FILE] [--listen HOST:PORT] [--token TOKEN] [--task FILE] "
           "[--vision FILE] [--scene FILE] [--camera FILE] [--record FILE.mcap] [--check]",
           "Start the controller (simulated robot by default): the real-time pipeline and the "
           "HTTP/WebSocket API with the status page. Listens on --listen, else "
           "$NEEDLEPICK_LISTEN, else the system file's listen. Prints one JSON line with the URL "
           "(token in "
           "the fragment) once serving; SIGINT/SIGTERM hold the robot and exit 0. --check only "
           "loads every configuration and calibration file a run would (--scene and --camera: the "
           "simulated scene and endoscope) and exits. --record writes the Foxglove channels to an "
           "MCAP file (finished on exit; its contents in the last JSON line).",
           run},
          {"health", "needlepick health [--listen HOST:PORT] [--timeout MS]",
           "Checks that a controller answers GET /healthz (exit 0) — the container's "
           "HEALTHCHECK. Default $NEEDLEPICK_LISTEN, else 127.0.0.1:8080.",
           health}};
}

}  // namespace needlepick::app
