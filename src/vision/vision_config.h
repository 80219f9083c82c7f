// The perception settings file, config/vision/*.json (schema config/schemas/vision.schema.json):
// needle model, detector, tracker, triangulator and estimator settings in one document. Every
// field is optional and defaults to the value documented in the stage's header; unknown fields
// and out-of-range values are errors naming the file and field.
#pragma once

#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "core/config.h"
#include "vision/frame_check.h"
#include "vision/marker_detector.h"
#include "vision/marker_tracker.h"
#include "vision/needle_estimator.h"
#include "vision/needle_model.h"
#include "vision/stereo_source.h"
#include "vision/triangulator.h"

namespace needlepick {

/// The "needle" section of vision.json (every field optional; unknown fields are errors);
/// finishes it. Throws ConfigError naming the field.
NeedleModelConfig parse_needle_config(ConfigReader section);

struct VisionConfig {
  NeedleModelConfig needle;
  MarkerDetectorConfig detector;
  MarkerTrackerConfig tracker;
  TriangulatorConfig triangulator;
  NeedleEstimatorConfig estimator;
  FrameCheckConfig frame_check;
};

/// The shipped perception settings: vision/vision.json of the configuration directory
/// `config_dir`.
std::filesystem::path default_vision_config_path(const std::filesystem::path& config_dir);
/// The nominal simulated endoscope: cameras/sim_endoscope.yaml of `config_dir`.
std::filesystem::path default_stereo_calibration_path(const std::filesystem::path& config_dir);

/// Reads and validates a vision settings file; throws ConfigError naming file and field.
VisionConfig load_vision_config(const std::filesystem::path& path);
/// Same, from a parsed document; `file` names it in errors.
VisionConfig parse_vision_config(const nlohmann::json& doc, const std::string& file);
/// The document that parse_vision_config reads back to `config` (with "$schema" and "version").
nlohmann::json to_json(const VisionConfig& config);

/// Reads a stereo source description: {"kind": "video"|"image_sequence"|…, "video": {…},
/// "image_sequence": {…}}. Sub-objects of other kinds are left for their owner to read.
/// Relative paths in image_sequence.directory are resolved against `base_dir`.
StereoSourceConfig parse_stereo_source_config(ConfigReader& node,
                                              const std::filesystem::path& base_dir);

}  // namespace needlepick
