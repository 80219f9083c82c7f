// `needlepick render`: the simulated endoscope's view of the simulated scene written as a stereo
// recording with its ground truth, so that the tracker (`track`) and the controller (`run` with
// `camera.source` "video") can be tried on files whose truth is known.
#pragma once

#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <opencv2/core/types.hpp>
#include <vector>

#include "app/cli.h"

namespace needlepick::app {

struct RenderOptions {
  /// Directory the files go to (created when missing; files of an earlier render are replaced).
  std::filesystem::path out_dir;
  /// Frame pairs to write, at the renderer file's frame rate. In [1, 100000]. Default 125 (5 s
  /// at 25 fps).
  int frames = 125;
  /// Seeds the assistant's motion, the tremor and the sensor noise. Default 1.
  std::uint64_t seed = 1;
  /// The assistant holds the needle at the scene's nominal pose, without tremor, for the whole
  /// recording (the ground truth is then one pose). Default false: the scene file's motion.
  bool still = false;
  /// Per-eye image size; 0x0 takes the renderer file's `resolution_px`, else the camera model's
  /// own size. Other sizes rescale the camera model (rig_for_resolution). From 160x120 up to
  /// 1920x1080. Unit: px. Default 0x0.
  cv::Size resolution{0, 0};
  /// JPEG quality of the MJPG frames, in [1, 100]. Default 95.
  int quality = 95;
  /// Scene (config/sim/scene.json) and renderer (config/sim/renderer.json, which names the TRUE
  /// camera model) files. Empty: the shipped ones.
  std::filesystem::path scene_config;
  std::filesystem::path renderer_config;
  /// The camera's realism effects off (sim_world::make_ideal: no compression in the
  /// renderer, glints, shot noise, colour cast, shadows or motion blur). Default false.
  bool ideal = false;
};

/// Writes `left.avi` and `right.avi` (MJPG through OpenCV's built-in writer, so no codec
/// library is needed), `truth.jsonl` (one line per frame pair) and `render.json` (what was
/// rendered and through which camera model) into options.out_dir; returns render.json's
/// content. Throws CliError ("usage" for bad options, "io" for files that cannot be written)
/// and ConfigError for unreadable configuration files.
nlohmann::json render_recording(const RenderOptions& options);

std::vector<Subcommand> render_commands();

}  // namespace needlepick::app
