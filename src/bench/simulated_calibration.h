// `needlepick calibrate simulate`: the whole pre-operative calibration of the paper
// run against firmware_sim, where the truth is known: stereo calibration on rendered
// 3 mm chessboard views, X_EW from a rendered 10 mm workspace board, X_RW from the simulated arm
// touching board corners (the configured arm with its systematic error; tip-placement noise),
// and the paper's plane-scan check. Lives in bench/ because it needs firmware_sim; calibration/
// does not.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <vector>

namespace needlepick::bench {

struct SimulatedCalibrationOptions {
  /// Seeds the board poses, the renderer noise, the arm's encoder noise and the placement
  /// noise. Default 1.
  std::uint64_t seed = 1;
  /// Where the images and the calibration files go (created when missing).
  std::filesystem::path out_dir;
  /// Stereo chessboard views rendered (3 mm squares, 9x6 inner corners). Default 15.
  int stereo_views = 15;
  /// Board corners the tool tip touches for X_RW (spread over the three boards). Default 10.
  int touch_corners = 10;
  /// Plane-scan samples over the three boards together. Default 500.
  int scan_points = 500;
  /// Standard deviation, per axis, of where the operator puts the tip on a corner. Unit: m.
  /// Default 0.00017 (about 0.3 mm in 3D).
  double tip_placement_noise_m = 0.00017;
  /// Standard deviation of the tip's distance from a board while sweeping it (contact keeps it
  /// small). Unit: m. Default 0.0001.
  double scan_contact_noise_m = 0.0001;
  /// Config files; empty means the source tree's defaults (config/cameras/sim_endoscope.yaml,
  /// config/sim/scene.json, config/sim/renderer.json, config/firmware_sim.json).
  std::filesystem::path camera_calibration;
  std::filesystem::path scene_config;
  std::filesystem::path renderer_config;
  std::filesystem::path firmware_sim_config;
};

/// Runs the procedure, writes DIR/stereo/*.png, DIR/workspace/{left,right}.png, DIR/stereo.yaml,
/// DIR/X_EW.yaml and DIR/X_RW.yaml, and returns the report: every figure beside the paper's
/// (see `needlepick calibrate simulate`). Throws std::runtime_error when a stage fails (e.g.
/// too few boards detected, the arm faults).
nlohmann::json run_simulated_calibration(const SimulatedCalibrationOptions& options);

/// Least-squares plane through `points` (normal by SVD of the centred points) and the mean
/// absolute distance of the points to it: the paper's D_mean. Unit: m.
double mean_distance_to_fitted_plane(const std::vector<Eigen::Vector3d>& points);

}  // namespace needlepick::bench
