// Configuration of the simulated stereo endoscope: lighting, sensor and appearance of
// the renderer, and the synthetic StereoSource around it (frame rate, resolution, which camera
// model is the truth, fault injection). Loaded from config/sim/renderer.json
// ("$schema": "../schemas/renderer.schema.json", "version": 1).
//
// Radiometry in one line: a surface of albedo a, lit by the endoscope's light at distance d with
// normal n, reads  255 * a * shade(n) * min((d_ref / d)^2, 2.5) * light/100 * exposure_gain *
// vignette(pixel)  grey levels, before blur and noise.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>

#include "core/config.h"

namespace needlepick::firmware_sim {

/// Reflectance of a surface in BGR, each in [0, 1] (OpenCV channel order).
using AlbedoBgr = std::array<double, 3>;

struct LightingConfig {
  /// The endoscope light's setting, as on the light source's front panel (0-100). The paper ran
  /// it at a dim 30/100. Unit: percent. Default 30.
  double light_level_percent = 30.0;
  /// Camera gain from radiance to grey levels: at the default light, a white (albedo 1) surface
  /// facing the light at the reference distance reads 255 * 0.3 * 3.0 = 230. Default 3.0.
  double exposure_gain = 3.0;
  /// Distance at which the inverse-square falloff of the light is 1. Unit: m. Default 0.08 (the
  /// working distance).
  double reference_distance_m = 0.08;
  /// Radial darkening of the lens: the gain falls as 1 - vignetting * (r / r_corner)^2 from the
  /// principal point to the image corners. In [0, 1). Default 0.35.
  double vignetting = 0.35;
};

struct SensorConfig {
  /// Standard deviation of the additive Gaussian sensor noise, per channel. Unit: grey levels
  /// (0-255). Default 2.0.
  double noise_std = 2.0;
  /// Sigma of the Gaussian optical blur; 0 disables it. Unit: px. Default 0.5.
  double blur_sigma_px = 0.5;
};

struct AppearanceConfig {
  /// Green of the needle's marker bands (a saturated paint with a weak gloss). Default
  /// [0.12, 0.72, 0.14].
  AlbedoBgr marker_albedo{0.12, 0.72, 0.14};
  /// The distinctive band painted on the PSM instrument's wrist link (between the wrist-pitch
  /// point and the jaw hinge, centred on it), for observing the tool in the images: close to
  /// the jaws, so that it is in view whenever they are. Default blue [0.85, 0.35, 0.08] (hue
  /// about 220 deg, far from the marker green).
  AlbedoBgr tool_marker_albedo{0.85, 0.35, 0.08};
  /// Draw the tool band at all. Default true.
  bool tool_marker = true;
  /// Length of the tool band along the wrist link (shortened to the link if longer). Unit: m.
  /// Default 0.005.
  double tool_marker_length_m = 0.005;
  /// Radius of the instrument's wrist link (wrist-pitch point to the jaw hinge). Unit: m.
  /// Default 0.003.
  double wrist_radius_m = 0.003;
  /// Thickness of one jaw finger, in the opening direction, for the PSM instrument and the
  /// assistant's grasper. Unit: m. Default 0.0012.
  double jaw_thickness_m = 0.0012;
};

struct QualityConfig {
  /// Sub-samples per pixel side for the ray-cast static images (boards, calibration
  /// chessboards): 4 means 16 rays per pixel, which makes edges anti-aliased well enough for
  /// sub-pixel corner detection. In [1, 8]. Default 4.
  int supersampling = 4;
  /// Straight segments the needle arc is drawn with (plus the band edges). In [8, 1024].
  /// Default 64 (0.4 mm each for the 26 mm needle, about 2.5 px at 80 mm).
  int needle_segments = 64;
};

struct RendererConfig {
  LightingConfig lighting;
  SensorConfig sensor;
  AppearanceConfig appearance;
  QualityConfig quality;
};

/// Throws std::invalid_argument naming the field for an out-of-range value.
void validate(const RendererConfig& config);

/// The shipped simulated endoscope's renderer: sim/renderer.json of the configuration directory
/// `config_dir`.
std::filesystem::path default_renderer_config_path(const std::filesystem::path& config_dir);
/// The nominal simulated endoscope: cameras/sim_endoscope.yaml of `config_dir`.
std::filesystem::path default_camera_calibration_path(const std::filesystem::path& config_dir);

/// Faults of the simulated camera, for the reliability tests. Every decision is drawn from the
/// source's seed, per frame, so runs are reproducible.
struct CameraFaultConfig {
  /// Each frame is lost with this probability: `next()` returns kTimeout and delivers nothing.
  /// In [0, 1]. Default 0.
  double drop_probability = 0.0;
  /// Per frame, the probability that the camera freezes: the following `freeze_frames`
  /// deliveries repeat the last image (with fresh stamps, indices and sequence numbers, as a
  /// stuck capture card does). In [0, 1]. Defaults 0 and 5.
  double freeze_probability = 0.0;
  int freeze_frames = 5;
  /// Per frame, the probability that the right eye starts lagging `desync_lag_frames` behind
  /// the left for `desync_frames` frames. A reported desync (the default) carries the true
  /// indices, so the source refuses the pair as out of sync (kStale); a silent one delivers it
  /// with the left eye's index and stamp on both sides, as unsynchronised cameras would.
  /// In [0, 1]; lag >= 1. Defaults 0, 1, 10 and false.
  double desync_probability = 0.0;
  int desync_lag_frames = 1;
  int desync_frames = 10;
  bool desync_silent = false;
};

/// The synthetic StereoSource: the renderer plus the camera's timing and faults.
struct SyntheticSourceConfig {
  RendererConfig renderer;
  /// The TRUE camera model of the simulated endoscope (OpenCV FileStorage YAML, see
  /// vision/stereo_rig.h). Relative paths in a file are relative to that file; a file that
  /// names none gets the shipped one (default_camera_calibration_path of the loader's
  /// `config_dir`). Default empty: set it, or the file-loading SyntheticStereoSource refuses it.
  std::filesystem::path camera_calibration;
  /// Per-eye image size; 0x0 keeps the calibration's own size, anything else rescales the
  /// camera model to it (see `rig_for_resolution`). Unit: px. Default 0x0.
  int width_px = 0;
  int height_px = 0;
  /// Frame rate of the camera; frame k carries the source stamp k / rate. Unit: Hz. Default 25.
  double frame_rate_hz = 25.0;
  CameraFaultConfig faults;
};

/// Throws std::invalid_argument naming the field for an out-of-range value.
void validate(const SyntheticSourceConfig& config);

/// Reads a renderer section (every field optional, unknown fields are errors); finishes it.
/// Throws ConfigError naming the file and the field.
RendererConfig parse_renderer_config(ConfigReader& section);

/// Reads the whole source configuration; relative paths resolve against `base_dir`, and a
/// missing camera_calibration is default_camera_calibration_path(config_dir), `config_dir`
/// being the shipped configuration.
SyntheticSourceConfig parse_synthetic_source_config(ConfigReader& root,
                                                    const std::filesystem::path& base_dir,
                                                    const std::filesystem::path& config_dir);

/// Loads config/sim/renderer.json-style files (checks "$schema" ends in renderer.schema.json
/// and "version" is 1); relative paths resolve against the file's directory.
SyntheticSourceConfig load_synthetic_source_config(const std::filesystem::path& path,
                                                   const std::filesystem::path& config_dir);

}  // namespace needlepick::firmware_sim
