#include "app/render_command.h"

#include <opencv2/videoio.hpp>

#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <memory>
#include <string>
#include <system_error>

#include "app/data_paths.h"
#include "core/config.h"
#include "core/frames.h"
#include "core/time.h"
#include "firmware_sim/backend/sim_robot_io.h"
#include "firmware_sim/world/render_config.h"
#include "firmware_sim/world/scene.h"
#include "firmware_sim/world/scene_config.h"
#include "firmware_sim/world/stereo_renderer.h"
#include "robot_io/robot_io_config.h"
#include "vision/stereo_rig.h"

namespace needlepick::app {
namespace {

nlohmann::json point_json(const Vector3& v) { return {v.x(), v.y(), v.z()}; }
nlohmann::json pixel_json(const cv::Point2d& p) { return {p.x, p.y}; }

std::filesystem::path file_or_shipped(const std::filesystem::path& p,
                                      const std::filesystem::path& fallback) {
  return p.empty() ? fallback : p;
}

cv::VideoWriter open_writer(const std::filesystem::path& path, double frame_rate_hz, cv::Size size,
                            int quality) {
  // OpenCV's own MJPEG encoder (CAP_OPENCV_MJPEG) is built into every OpenCV, so the recording
  // needs no FFmpeg or GStreamer; every backend that reads AVI reads it back.
  cv::VideoWriter writer(path.string(), cv::CAP_OPENCV_MJPEG,
                         cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), frame_rate_hz, size, true);
  if (!writer.isOpened()) {
    throw CliError("io", "render: cannot write the video file " + path.string(), 1);
  }
  writer.set(cv::VIDEOWRITER_PROP_QUALITY, quality);
  return writer;
}

/// One line of truth.jsonl: frame k of both files.
nlohmann::json truth_line(std::int64_t k, const sim_world::RenderTruth& truth, bool still) {
  nlohmann::json markers = nlohmann::json::array();
  for (const Vector3& p : truth.p_E_markers) markers.push_back(point_json(p));
  nlohmann::json eyes = nlohmann::json::object();
  for (const Eye eye : {Eye::kLeft, Eye::kRight}) {
    const sim_world::EyeTruth& e = truth.eye(eye);
    nlohmann::json centres = nlohmann::json::array();
    for (const cv::Point2d& p : e.marker_px) centres.push_back(pixel_json(p));
    eyes[eye == Eye::kLeft ? "left" : "right"] = {{"markers_px", centres},
                                                  {"marker_visibility", e.marker_visibility}};
  }
  return {{"frame", k},
          {"t_s", to_seconds(truth.stamp)},
          {"needle_still", still},
          {"X_EN", to_row_major(truth.X_EN)},
          {"markers_E_m", markers},
          {"eyes", eyes}};
}

}  // namespace

nlohmann::json render_recording(const RenderOptions& options) {
  if (options.out_dir.empty()) throw usage_error("render: --out is required");
  if (options.frames < 1 || options.frames > 100000) {
    throw usage_error("--frames must be in [1, 100000], got " + std::to_string(options.frames));
  }
  if (options.quality < 1 || options.quality > 100) {
    throw usage_error("--quality must be in [1, 100], got " + std::to_string(options.quality));
  }
  const bool size_given = options.resolution.area() > 0;
  if (size_given && (options.resolution.width < 160 || options.resolution.height < 120 ||
                     options.resolution.width > 1920 || options.resolution.height > 1080)) {
    throw usage_error("--resolution must be from 160x120 up to 1920x1080, got " +
                      std::to_string(options.resolution.width) + "x" +
                      std::to_string(options.resolution.height));
  }

  const std::filesystem::path& config_dir = data_paths().config;
  const std::filesystem::path scene_path =
      file_or_shipped(options.scene_config, sim_world::default_scene_config_path(config_dir));
  const std::filesystem::path renderer_path =
      file_or_shipped(options.renderer_config, sim_world::default_renderer_config_path(config_dir));
  sim_world::SceneConfig scene_config = sim_world::load_scene_config(scene_path);
  if (options.still) {
    scene_config.assistant.script = sim_world::MotionScript::kHold;
    scene_config.assistant.tremor.enabled = false;
  }
  sim_world::SyntheticSourceConfig camera =
      sim_world::load_synthetic_source_config(renderer_path, config_dir);
  if (options.ideal) sim_world::make_ideal(camera.renderer);
  const StereoRig own_rig = StereoRig::load(camera.camera_calibration);
  const cv::Size size = size_given            ? options.resolution
                        : camera.width_px > 0 ? cv::Size(camera.width_px, camera.height_px)
                                              : own_rig.image_size();
  const StereoRig rig = sim_world::rig_for_resolution(own_rig, size);

  std::error_code ec;
  std::filesystem::create_directories(options.out_dir, ec);
  if (ec) {
    throw CliError("io", "render: cannot create " + options.out_dir.string() + ": " + ec.message(),
                   1);
  }
  const std::filesystem::path left_path = options.out_dir / "left.avi";
  const std::filesystem::path right_path = options.out_dir / "right.avi";
  const std::filesystem::path truth_path = options.out_dir / "truth.jsonl";
  const std::filesystem::path info_path = options.out_dir / "render.json";
  cv::VideoWriter left_writer = open_writer(left_path, camera.frame_rate_hz, size, options.quality);
  cv::VideoWriter right_writer =
      open_writer(right_path, camera.frame_rate_hz, size, options.quality);
  std::ofstream truth_out(truth_path);
  if (!truth_out) throw CliError("io", "render: cannot write " + truth_path.string(), 1);

  // The PSM instrument where the simulated arm starts (`run`'s sim robot after start-up): in
  // view above the needle, out of its way.
  SimRobotIoConfig arm_config;
  arm_config.config_file = default_firmware_sim_config_path(config_dir);
  const std::unique_ptr<sim_backend::SimRobotIo> arm =
      sim_backend::make_sim_robot_io(arm_config, config_dir);
  sim_world::Scene scene(scene_config, options.seed);
  scene.set_instrument(sim_world::instrument_state(arm->arm().model(), arm->arm().true_joints(),
                                                   arm->arm().true_jaw_rad()));
  // The renderer's noise from its own stream of the seed, as `bench tracking` does.
  sim_world::StereoRenderer renderer(scene_config, rig, camera.renderer,
                                     options.seed * 0x9e3779b97f4a7c15ULL + 1);

  const Duration period = from_seconds(1.0 / camera.frame_rate_hz);
  cv::Mat left, right;
  sim_world::RenderTruth truth;
  const std::int64_t progress_every = std::max(1, options.frames / 5);
  for (std::int64_t k = 0; k < options.frames; ++k) {
    const Timestamp stamp = period * k;
    scene.step(stamp);
    renderer.render(sim_world::render_state(scene), k, left, right, truth);
    left_writer.write(left);
    right_writer.write(right);
    truth_out << truth_line(k, truth, scene.needle_still()).dump() << '\n';
    if ((k + 1) % progress_every == 0 || k + 1 == options.frames) {
      std::cerr << "render: frame " << k + 1 << "/" << options.frames << "\n";
    }
  }
  left_writer.release();
  right_writer.release();
  truth_out.close();
  if (!truth_out) throw CliError("io", "render: cannot write " + truth_path.string(), 1);

  const nlohmann::json info = {
      {"frames", options.frames},
      {"frame_rate_hz", camera.frame_rate_hz},
      {"resolution", {size.width, size.height}},
      {"seed", options.seed},
      {"still", options.still},
      {"files",
       {{"left", left_path.string()},
        {"right", right_path.string()},
        {"truth", truth_path.string()},
        {"codec", "MJPG"},
        {"quality", options.quality}}},
      // The images are the true camera's; a controller uses its own calibration of it (for
      // the shipped simulated system, config/calibration/stereo.yaml, estimated from renders
      // of this camera at 640x480 by `calibrate simulate --seed 1`).
      {"camera",
       {{"model", camera.camera_calibration.string()},
        {"rescaled_from", {own_rig.image_size().width, own_rig.image_size().height}},
        {"fx_px", rig.K1()(0, 0)},
        {"baseline_m", rig.baseline_m()}}},
      {"truth_frame", "E: the left camera of camera.model; metres"},
      {"scene",
       {{"file", scene_path.string()},
        {"renderer", renderer_path.string()},
        {"camera", options.ideal ? "ideal" : "realistic"},
        {"X_WE", to_row_major(scene.X_WE())},
        {"X_RW", to_row_major(scene.X_RW())}}}};
  std::ofstream info_out(info_path);
  info_out << info.dump(2) << '\n';
  if (!info_out) throw CliError("io", "render: cannot write " + info_path.string(), 1);
  return info;
}

namespace {

nlohmann::json render_command(const std::vector<std::string>& raw) {
  const Arguments args(raw, {"out", "frames", "seed", "resolution", "quality", "scene", "renderer"},
                       {"still", "ideal"});
  RenderOptions options;
  options.out_dir = args.required("out");
  options.frames = static_cast<int>(args.integer("frames", options.frames, 1, 100000));
  options.seed =
      static_cast<std::uint64_t>(args.integer("seed", 1, 0, std::numeric_limits<long long>::max()));
  options.still = args.has("still");
  if (const auto r = args.optional("resolution")) {
    options.resolution = parse_resolution(*r, "--resolution");
  }
  options.quality = static_cast<int>(args.integer("quality", options.quality, 1, 100));
  if (const auto s = args.optional("scene")) options.scene_config = *s;
  if (const auto r = args.optional("renderer")) options.renderer_config = *r;
  options.ideal = args.has("ideal");
  return render_recording(options);
}

}  // namespace

std::vector<Subcommand> render_commands() {
  return {{"render",
           "needlepick render --out DIR [--frames N] [--seed S] [--still] [--resolution WxH] "
           "[--quality Q] [--scene FILE] [--renderer FILE] [--ideal]",
           "Renders the simulated scene through the simulated endoscope (the true camera model "
           "named by the renderer file) and writes a stereo recording with its ground truth: "
           "DIR/left.avi and DIR/right.avi (MJPG), DIR/truth.jsonl (per frame pair: the needle "
           "pose X_EN as a row-major 4x4 and the marker centres in the left camera frame E, in "
           "metres, and their pixels per eye) and DIR/render.json (what was rendered, through "
           "which camera model; also printed). --still: the assistant holds the needle at the "
           "nominal pose without tremor. Defaults: 125 frames (5 s at 25 fps), seed 1, the "
           "camera model's own size, JPEG quality 95, the shipped scene and renderer.",
           render_command}};
}

}  // namespace needlepick::app
