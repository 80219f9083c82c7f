#include "firmware_sim/world/render_config.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace needlepick::sim_world {
namespace {

void require(bool ok, const std::string& field, const std::string& problem) {
  if (!ok) throw std::invalid_argument(field + " " + problem);
}

bool is_albedo(const AlbedoBgr& a) {
  for (double v : a) {
    if (!(v >= 0.0 && v <= 1.0)) return false;
  }
  return true;
}

// Runs a validator and turns its complaint into a ConfigError naming `key` of `r`.
template <typename F>
void check(const ConfigReader& r, std::string_view key, const F& validator) {
  try {
    validator();
  } catch (const std::invalid_argument& e) {
    r.fail(key, e.what());
  }
}

AlbedoBgr albedo(ConfigReader& r, std::string_view key, const AlbedoBgr& fallback) {
  if (!r.has(key)) return fallback;
  const AlbedoBgr a = r.fixed_numbers<3>(key);
  if (!is_albedo(a)) r.fail(key, "must be three reflectances [b, g, r] in [0, 1]");
  return a;
}

LightingConfig parse_lighting(ConfigReader& r) {
  LightingConfig c;
  c.light_level_percent = r.number("light_level_percent", c.light_level_percent, 0.0, 100.0);
  c.exposure_gain = r.number("exposure_gain", c.exposure_gain, 0.0, 100.0);
  c.reference_distance_m = r.number("reference_distance_m", c.reference_distance_m, 1e-3, 10.0);
  c.vignetting = r.number("vignetting", c.vignetting, 0.0, 0.99);
  c.light_colour_temperature_k =
      r.number("light_colour_temperature_k", c.light_colour_temperature_k, 1500.0, 20000.0);
  c.white_balance_k = r.number("white_balance_k", c.white_balance_k, 1500.0, 20000.0);
  r.finish();
  return c;
}

SensorConfig parse_sensor(ConfigReader& r) {
  SensorConfig c;
  c.noise_std = r.number("noise_std", c.noise_std, 0.0, 50.0);
  c.blur_sigma_px = r.number("blur_sigma_px", c.blur_sigma_px, 0.0, 10.0);
  c.full_well_electrons = r.number("full_well_electrons", c.full_well_electrons, 0.0, 1e7);
  if (c.full_well_electrons > 0.0 && c.full_well_electrons < 100.0) {
    r.fail("full_well_electrons", "must be 0 (no shot noise) or in [100, 1e7]");
  }
  c.exposure_time_s = r.number("exposure_time_s", c.exposure_time_s, 0.0, 0.1);
  c.max_motion_subframes = r.integer("max_motion_subframes", c.max_motion_subframes, 1, 32);
  r.finish();
  return c;
}

CompressionConfig parse_compression(ConfigReader& r) {
  CompressionConfig c;
  c.jpeg = r.boolean("jpeg", c.jpeg);
  c.jpeg_quality = r.integer("jpeg_quality", c.jpeg_quality, 1, 100);
  r.finish();
  return c;
}

InstrumentEffectsConfig parse_instrument_effects(ConfigReader& r) {
  InstrumentEffectsConfig c;
  c.shadows = r.boolean("shadows", c.shadows);
  r.finish();
  return c;
}

AppearanceConfig parse_appearance(ConfigReader& r) {
  AppearanceConfig c;
  c.marker_albedo = albedo(r, "marker_albedo_bgr", c.marker_albedo);
  c.tool_marker_albedo = albedo(r, "tool_marker_albedo_bgr", c.tool_marker_albedo);
  c.steel_reflectance = r.number("steel_reflectance", c.steel_reflectance, 0.0, 1.0);
  c.steel_shininess = r.number("steel_shininess", c.steel_shininess, 1.0, 1000.0);
  c.marker_gloss = r.number("marker_gloss", c.marker_gloss, 0.0, 1.0);
  c.marker_gloss_shininess =
      r.number("marker_gloss_shininess", c.marker_gloss_shininess, 1.0, 1000.0);
  c.tool_marker = r.boolean("tool_marker", c.tool_marker);
  c.tool_marker_length_m = r.number("tool_marker_length_m", c.tool_marker_length_m, 1e-4, 0.05);
  c.wrist_radius_m = r.number("wrist_radius_m", c.wrist_radius_m, 1e-4, 0.02);
  c.jaw_thickness_m = r.number("jaw_thickness_m", c.jaw_thickness_m, 1e-4, 0.01);
  r.finish();
  return c;
}

QualityConfig parse_quality(ConfigReader& r) {
  QualityConfig c;
  c.supersampling = r.integer("supersampling", c.supersampling, 1, 8);
  c.needle_segments = r.integer("needle_segments", c.needle_segments, 8, 1024);
  r.finish();
  return c;
}

CameraFaultConfig parse_faults(ConfigReader& r) {
  CameraFaultConfig c;
  c.drop_probability = r.number("drop_probability", c.drop_probability, 0.0, 1.0);
  c.freeze_probability = r.number("freeze_probability", c.freeze_probability, 0.0, 1.0);
  c.freeze_frames = r.integer("freeze_frames", c.freeze_frames, 1, 100000);
  c.desync_probability = r.number("desync_probability", c.desync_probability, 0.0, 1.0);
  c.desync_lag_frames = r.integer("desync_lag_frames", c.desync_lag_frames, 1, 100);
  c.desync_frames = r.integer("desync_frames", c.desync_frames, 1, 100000);
  c.desync_silent = r.boolean("desync_silent", c.desync_silent);
  r.finish();
  return c;
}

}  // namespace

void validate(const RendererConfig& c) {
  const LightingConfig& l = c.lighting;
  require(l.light_level_percent >= 0.0 && l.light_level_percent <= 100.0,
          "lighting.light_level_percent", "must be in [0, 100]");
  require(l.exposure_gain >= 0.0 && std::isfinite(l.exposure_gain), "lighting.exposure_gain",
          "must be finite and >= 0");
  require(l.reference_distance_m > 0.0 && std::isfinite(l.reference_distance_m),
          "lighting.reference_distance_m", "must be > 0");
  require(l.vignetting >= 0.0 && l.vignetting < 1.0, "lighting.vignetting", "must be in [0, 1)");
  require(c.sensor.noise_std >= 0.0 && c.sensor.noise_std <= 50.0, "sensor.noise_std",
          "must be in [0, 50]");
  require(c.sensor.blur_sigma_px >= 0.0 && c.sensor.blur_sigma_px <= 10.0, "sensor.blur_sigma_px",
          "must be in [0, 10]");
  require(l.light_colour_temperature_k >= 1500.0 && l.light_colour_temperature_k <= 20000.0,
          "lighting.light_colour_temperature_k", "must be in [1500, 20000]");
  require(l.white_balance_k >= 1500.0 && l.white_balance_k <= 20000.0, "lighting.white_balance_k",
          "must be in [1500, 20000]");
  require(c.sensor.full_well_electrons == 0.0 ||
              (c.sensor.full_well_electrons >= 100.0 && c.sensor.full_well_electrons <= 1e7),
          "sensor.full_well_electrons", "must be 0 (no shot noise) or in [100, 1e7]");
  require(c.sensor.exposure_time_s >= 0.0 && c.sensor.exposure_time_s <= 0.1,
          "sensor.exposure_time_s", "must be in [0, 0.1]");
  require(c.sensor.max_motion_subframes >= 1 && c.sensor.max_motion_subframes <= 32,
          "sensor.max_motion_subframes", "must be in [1, 32]");
  require(c.compression.jpeg_quality >= 1 && c.compression.jpeg_quality <= 100,
          "compression.jpeg_quality", "must be in [1, 100]");
  const AppearanceConfig& a = c.appearance;
  require(is_albedo(a.marker_albedo), "appearance.marker_albedo_bgr", "must be in [0, 1]");
  require(is_albedo(a.tool_marker_albedo), "appearance.tool_marker_albedo_bgr",
          "must be in [0, 1]");
  require(a.steel_reflectance >= 0.0 && a.steel_reflectance <= 1.0, "appearance.steel_reflectance",
          "must be in [0, 1]");
  require(a.steel_shininess >= 1.0 && a.steel_shininess <= 1000.0, "appearance.steel_shininess",
          "must be in [1, 1000]");
  require(a.marker_gloss >= 0.0 && a.marker_gloss <= 1.0, "appearance.marker_gloss",
          "must be in [0, 1]");
  require(a.marker_gloss_shininess >= 1.0 && a.marker_gloss_shininess <= 1000.0,
          "appearance.marker_gloss_shininess", "must be in [1, 1000]");
  require(a.tool_marker_length_m > 0.0, "appearance.tool_marker_length_m", "must be > 0");
  require(a.wrist_radius_m > 0.0, "appearance.wrist_radius_m", "must be > 0");
  require(a.jaw_thickness_m > 0.0, "appearance.jaw_thickness_m", "must be > 0");
  require(c.quality.supersampling >= 1 && c.quality.supersampling <= 8, "quality.supersampling",
          "must be in [1, 8]");
  require(c.quality.needle_segments >= 8 && c.quality.needle_segments <= 1024,
          "quality.needle_segments", "must be in [8, 1024]");
}

void make_ideal(RendererConfig& c) {
  c.lighting.white_balance_k = c.lighting.light_colour_temperature_k;
  c.sensor.full_well_electrons = 0.0;
  c.sensor.exposure_time_s = 0.0;
  c.compression.jpeg = false;
  c.appearance.marker_gloss = 0.0;
  c.instrument_effects.shadows = false;
  // The needle's wire keeps the weak, broad highlight of the clean renderer: a specular
  // reflectance whose normalised peak is 0.6 times the diffuse white, no saturated glint.
  c.appearance.steel_shininess = 24.0;
  c.appearance.steel_reflectance = 0.6 * 8.0 / (24.0 + 8.0);
}

void validate(const SyntheticSourceConfig& c) {
  validate(c.renderer);
  require((c.width_px == 0 && c.height_px == 0) ||
              (c.width_px >= 16 && c.height_px >= 16 && c.width_px <= 8192 && c.height_px <= 8192),
          "resolution_px", "must be [0, 0] or within [16, 8192] on both sides");
  require(c.frame_rate_hz > 0.0 && c.frame_rate_hz <= 1000.0, "frame_rate_hz",
          "must be in (0, 1000]");
  const CameraFaultConfig& f = c.faults;
  require(f.drop_probability >= 0.0 && f.drop_probability <= 1.0, "faults.drop_probability",
          "must be in [0, 1]");
  require(f.freeze_probability >= 0.0 && f.freeze_probability <= 1.0, "faults.freeze_probability",
          "must be in [0, 1]");
  require(f.freeze_frames >= 1, "faults.freeze_frames", "must be >= 1");
  require(f.desync_probability >= 0.0 && f.desync_probability <= 1.0, "faults.desync_probability",
          "must be in [0, 1]");
  require(f.desync_lag_frames >= 1 && f.desync_lag_frames <= 100, "faults.desync_lag_frames",
          "must be in [1, 100]");
  require(f.desync_frames >= 1, "faults.desync_frames", "must be >= 1");
}

RendererConfig parse_renderer_config(ConfigReader& r) {
  RendererConfig c;
  ConfigReader lighting = r.optional_object("lighting");
  c.lighting = parse_lighting(lighting);
  ConfigReader sensor = r.optional_object("sensor");
  c.sensor = parse_sensor(sensor);
  ConfigReader compression = r.optional_object("compression");
  c.compression = parse_compression(compression);
  ConfigReader appearance = r.optional_object("appearance");
  c.appearance = parse_appearance(appearance);
  ConfigReader effects = r.optional_object("instrument_effects");
  c.instrument_effects = parse_instrument_effects(effects);
  ConfigReader quality = r.optional_object("quality");
  c.quality = parse_quality(quality);
  r.finish();
  return c;
}

SyntheticSourceConfig parse_synthetic_source_config(ConfigReader& r,
                                                    const std::filesystem::path& base_dir,
                                                    const std::filesystem::path& config_dir) {
  SyntheticSourceConfig c;
  ConfigReader renderer = r.optional_object("renderer");
  c.renderer = parse_renderer_config(renderer);
  if (r.has("camera_calibration")) {
    const std::filesystem::path p = r.string("camera_calibration");
    if (p.empty()) r.fail("camera_calibration", "must not be empty");
    c.camera_calibration = p.is_absolute() ? p : base_dir / p;
  } else {
    c.camera_calibration = default_camera_calibration_path(config_dir);
  }
  if (r.has("resolution_px")) {
    const auto res = r.fixed_numbers<2>("resolution_px");
    const bool whole = res[0] == std::floor(res[0]) && res[1] == std::floor(res[1]);
    const bool zero = res[0] == 0.0 && res[1] == 0.0;
    if (!whole ||
        !(zero || (res[0] >= 16.0 && res[1] >= 16.0 && res[0] <= 8192.0 && res[1] <= 8192.0))) {
      r.fail("resolution_px", "must be [0, 0] or whole numbers of pixels within [16, 8192]");
    }
    c.width_px = static_cast<int>(res[0]);
    c.height_px = static_cast<int>(res[1]);
  }
  c.frame_rate_hz = r.number("frame_rate_hz", c.frame_rate_hz, 0.1, 1000.0);
  ConfigReader faults = r.optional_object("faults");
  c.faults = parse_faults(faults);
  check(r, "faults", [&] { validate(c); });
  r.finish();
  return c;
}

SyntheticSourceConfig load_synthetic_source_config(const std::filesystem::path& path,
                                                   const std::filesystem::path& config_dir) {
  const nlohmann::json doc = load_json_file(path);
  ConfigReader root(doc, path.string());
  root.check_header("renderer.schema.json", 1);
  return parse_synthetic_source_config(root, path.parent_path(), config_dir);
}

std::filesystem::path default_renderer_config_path(const std::filesystem::path& config_dir) {
  return config_dir / "sim" / "renderer.json";
}

std::filesystem::path default_camera_calibration_path(const std::filesystem::path& config_dir) {
  return config_dir / "cameras" / "sim_endoscope.yaml";
}

}  // namespace needlepick::sim_world
