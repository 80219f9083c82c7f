// The tracking benchmark (`needlepick bench tracking`): renders a seeded sequence of
// the assistant moving the needle, with scripted episodes in which the PSM instrument sweeps
// between the endoscope and the needle, and runs our Perception and OpenCV's CSRT and KCF
// trackers side by side on the same frames. Every frame is rendered once and handed to each
// method in turn; only each method's own work (tracking, triangulation, pose estimation) is
// timed. Errors are measured against the renderer's ground truth, in 3D.
//
// A benchmark reports figures, not verdicts (STYLE.md): the tracker's goals are compared in
// docs/tracking.md, not here.
//
// The parts: tracking_score.h (scoring against the truth), peer_tracker.h (the OpenCV peers),
// occlusion_script.h (the instrument's episodes); this file renders the sequence and runs them.
#pragma once

#include <cstdint>
#include <filesystem>
#include <iosfwd>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "bench/peer_tracker.h"

namespace needlepick::bench {

struct BenchTrackingOptions {
  /// Frame pairs to render (at 25 fps of simulated time). In [2, 100000]. Default 300.
  int frames = 300;
  /// Seeds the scene (assistant motion), the renderer's noise and the occlusion script.
  std::uint64_t seed = 1;
  /// Per-eye image size; the camera model is rescaled to it (rig_for_resolution). From 160x120
  /// up to 1920x1080. Unit: px. Default 640x480.
  cv::Size resolution{640, 480};
  /// Peers to run, a subset of kPeerNames without repeats, in this order. Default csrt, kcf.
  std::vector<std::string> peers{"csrt", "kcf"};
  /// Smallest side of the peers' initial boxes, at 640 px image width (scaled with the width);
  /// 0 picks the per-tracker default (CSRT 8, KCF 48; see docs/tracking.md). Unit: px.
  /// 0 or in [4, 200]. Default 0.
  double peer_box_px = 0.0;
  /// OpenCV worker threads (cv::setNumThreads) during the run, restored afterwards. The
  /// speed goals are for one core. In [1, 64]. Default 1.
  int threads = 1;
  /// Script tool-occlusion episodes (the instrument parked away otherwise). Default true.
  bool occlusion = true;
  /// The assistant's motion starts at once instead of after the scene file's initial hold.
  /// Default true.
  bool start_in_motion = true;
  /// Files: scene (config/sim/scene.json), true camera model shared by the renderer and every
  /// tracker (config/cameras/sim_endoscope.yaml), renderer settings (config/sim/renderer.json),
  /// perception settings (config/vision/vision.json) and PSM kinematics
  /// (config/robot/psm_lnd400006.json). Empty: the shipped default.
  std::filesystem::path scene_config;
  std::filesystem::path camera_calibration;
  std::filesystem::path renderer_config;
  std::filesystem::path vision_config;
  std::filesystem::path psm_kinematics;
  /// When set, one JSON line per scored frame describing ours is written here: truth (hidden
  /// markers, per-eye visibility), what was measured (per-marker error), the needle state and
  /// the error of each marker implied by the needle pose. For diagnosing failures.
  std::filesystem::path frames_out;
  /// Progress lines go here (e.g. &std::cerr); nullptr for none.
  std::ostream* progress = nullptr;
};

/// Throws std::invalid_argument naming the field ("frames", "resolution", "peers",
/// "peer-box-px", "threads") when an option is out of range.
void validate(const BenchTrackingOptions& options);

/// Runs the benchmark and returns the report: {"frames", "resolution", "ours", "peers", …}
/// (the fields docs/tracking.md describes). Throws
/// std::invalid_argument for bad options and ConfigError for unreadable configuration files.
nlohmann::json run_tracking_benchmark(const BenchTrackingOptions& options);

}  // namespace needlepick::bench
