// Configuration of the simulated stereo endoscope: lighting, sensor and appearance of
// the renderer, and the synthetic StereoSource around it (frame rate, resolution, which camera
// model is the truth, fault injection). Loaded from config/sim/renderer.json
// ("$schema": "../schemas/renderer.schema.json", "version": 1).
//
// Radiometry in one line: a surface of albedo a, lit by the endoscope's light at distance d with
// normal n, reads  255 * a * shade(n) * min((d_ref / d)^2, 2.5) * light/100 * exposure_gain *
// vignette(pixel) * white_balance(channel)  grey levels, before blur and noise; then read +
// shot noise, and a JPEG round trip (docs/simulator.md, "Camera", has every effect's source).
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>

#include "core/config.h"

namespace needlepick::sim_world {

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
  /// Correlated colour temperature of the endoscope's light: a xenon short-arc lamp, the light
  /// source of most surgical endoscopes, is specified at about 6000 K (e.g. Karl Storz Xenon
  /// 300, Olympus CLV-S40 data sheets). Unit: K. In [1500, 20000]. Default 6000.
  double light_colour_temperature_k = 6000.0;
  /// The colour temperature the camera is white-balanced for. When it differs from the light's,
  /// the image takes the colour cast of a Planckian mismatch: channel c (B 460, G 540, R 610 nm,
  /// the peaks of a Bayer filter array) is scaled by B(lambda_c, T_light) / B(lambda_c, T_wb)
  /// (Planck's law), normalised so that the smallest gain is 1 (a clipped highlight stays
  /// white, as in cameras that white-balance after the sensor). Default 6500 (the D65 preset of
  /// a camera that was not re-balanced on the light: a 500 K mismatch, a faint warm cast).
  double white_balance_k = 6500.0;
};

struct SensorConfig {
  /// Standard deviation of the signal-independent (read) sensor noise, per channel. Unit: grey
  /// levels (0-255). Default 2.0.
  double noise_std = 2.0;
  /// Sigma of the Gaussian optical blur; 0 disables it. Unit: px. Default 0.5.
  double blur_sigma_px = 0.5;
  /// Photon shot noise (EMVA 1288 photon-transfer model): a pixel reading v grey levels has
  /// noise variance noise_std^2 + K v, K = exposure_gain * 255 / full_well_electrons grey levels
  /// per electron. So the relative noise grows as the light falls (SNR = sqrt(electrons)), and
  /// more so the more gain makes up for a dim light. 1/3-inch sensors with 3.75 um pixels (the
  /// class of HD endoscope cameras) hold of the order of 10^4 electrons (EMVA 1288 data of the
  /// Sony ICX445: about 9000). 0 disables shot noise. Unit: electrons. Default 9000.
  double full_well_electrons = 9000.0;
  /// Exposure time of each frame; the moving needle and instruments are integrated over it
  /// (motion blur). A video camera at 25 fps in dim light exposes for about half the frame
  /// period or more (the "180-degree shutter": 1/50 s at 25 fps; auto-exposure opens up to the
  /// full 1/25 s when the light is low). 0 disables motion blur. Unit: s. In [0, 0.1].
  /// Default 0.02.
  double exposure_time_s = 0.02;
  /// At most this many sub-frames are drawn per exposure (one per 2 px of the fastest
  /// projected motion, so a still scene costs nothing). In [1, 32]. Default 8.
  int max_motion_subframes = 8;
};

/// The capture path between the camera and our process: the frames reach us compressed.
struct CompressionConfig {
  /// JPEG round trip per eye (OpenCV imencode/imdecode, baseline, 4:2:0 chroma subsampling).
  /// Default true.
  bool jpeg = true;
  /// JPEG quality. The dVRK's video reaches ROS nodes through image_transport's compressed
  /// plugin, whose jpeg_quality default is 80 (compressed_image_transport). In [1, 100].
  /// Default 80.
  int jpeg_quality = 80;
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
  /// Specular reflectance of the needle's steel at normal incidence: iron's optical constants
  /// at 550 nm (n 2.9, k 3.1; Johnson and Christy, Phys. Rev. B 9, 5056, 1974) give a Fresnel
  /// reflectance ((n-1)^2 + k^2) / ((n+1)^2 + k^2) = 0.53; polished stainless steel measures
  /// 0.5-0.6 in the visible. In [0, 1]. Default 0.55.
  double steel_reflectance = 0.55;
  /// Blinn-Phong exponent of the needle's polished wire (energy-normalised: the highlight's peak
  /// is reflectance * (exponent + 8) / 8 times a white diffuser's brightness, Akenine-Moeller et
  /// al., Real-Time Rendering, 3rd ed., sec. 7.6), so a glint saturates the sensor. In [1, 1000].
  /// Default 60.
  double steel_shininess = 60.0;
  /// Gloss of the marker paint: the Fresnel reflectance of its binder at normal incidence,
  /// ((1.5 - 1) / (1.5 + 1))^2 = 0.04 for a refractive index of 1.5 (acrylic, alkyd), with
  /// the Blinn-Phong exponent `marker_gloss_shininess`. A glint over a band is white, not green.
  /// In [0, 1] and [1, 1000]. Defaults 0.04 and 80.
  double marker_gloss = 0.04;
  double marker_gloss_shininess = 80.0;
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

/// What the instruments do to the look of the markers around them, beyond hiding them (which
/// the depth-ordered drawing always does).
struct InstrumentEffectsConfig {
  /// Shadows: the light sits 2.75 mm from each lens, so an instrument between the light and a
  /// marker casts a shadow that the camera sees beside the instrument's own image. Points of the
  /// needle whose ray to the light passes through the instrument or the grasper get only the
  /// scattered (ambient) light. Default true.
  bool shadows = true;
};

struct RendererConfig {
  LightingConfig lighting;
  SensorConfig sensor;
  CompressionConfig compression;
  AppearanceConfig appearance;
  InstrumentEffectsConfig instrument_effects;
  QualityConfig quality;
};

/// Throws std::invalid_argument naming the field for an out-of-range value.
void validate(const RendererConfig& config);

/// Switches off every effect that makes the images harder than a clean rendering: JPEG,
/// shot noise, motion blur, white-balance mismatch, glints (steel and paint gloss) and instrument
/// shadows. Geometry (occlusion), the light's falloff, vignetting, optical blur and read noise
/// stay. For `--ideal` runs.
void make_ideal(RendererConfig& config);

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

}  // namespace needlepick::sim_world
